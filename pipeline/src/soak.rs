//! `pipeline soak`: a long run of the launcher at real time, with what a robot needs of it
//! measured from outside: nothing lost, each process's resident memory flat after the first
//! minute, and the latency of the last minutes as that of the first. The held-out synthetic
//! walks last 300 s, so the soak loops them (`--loop`: the same walks, fresh sensor noise on
//! each lap), and its report says so.
//!
//! It writes `soak.json` and `soak.md` beside the run's own report (in `OUT/run/`), and fails
//! unless every target was met.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::metrics::{LatencySummary, latency_histogram, markdown_table};
use common::run_report::RunReport;
use publisher::source::{SampleSource, SyntheticSelection, SyntheticSource};
use recorder::log::JsonLinesLog;
use serde::Serialize;

use crate::supervisor::describe_exit;
use crate::watched_run::{processes_of, start_run, started_pid};

/// Resident memory a process may gain after the first minute.
pub const RSS_GROWTH_LIMIT_BYTES: u64 = 1_000_000;
/// How far the last window's latency percentiles may drift from the first window's.
pub const LATENCY_DRIFT_LIMIT: f64 = 0.10;
/// Start-up and warm-up: the memory baseline is taken after it.
const SETTLE: Duration = Duration::from_secs(60);
/// How often the progress line is printed.
const PROGRESS_EVERY: Duration = Duration::from_secs(60);

#[derive(Debug, Clone)]
pub struct SoakSettings {
    /// Seconds of stream time.
    pub duration_s: f64,
    pub speed: f64,
    /// How often each process's resident memory is read.
    pub sample_every: Duration,
    /// The first and the last this many seconds of stream time are compared.
    pub window_s: f64,
    pub out: PathBuf,
}

/// The processes watched, the launcher first.
const PROCESSES: [&str; 4] = ["launcher", "publisher", "classifier", "recorder"];

/// Each process's resident memory at one moment, in KiB (`None` before it started or after
/// it ended).
#[derive(Debug, Clone, Serialize)]
pub struct MemorySample {
    /// Since the launcher started, in s.
    pub at_s: f64,
    pub rss_kib: [Option<u64>; PROCESSES.len()],
}

/// One process's memory over the soak.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessMemory {
    pub process: String,
    /// At the first sample after the first minute.
    pub baseline_kib: u64,
    pub max_after_baseline_kib: u64,
    pub last_kib: u64,
    /// The maximum after the baseline minus the baseline, in bytes.
    pub growth_bytes: i64,
}

/// A latency stage in the first and the last window of stream time.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyDrift {
    pub stage: String,
    pub first: LatencySummary,
    pub last: LatencySummary,
    /// Last / first, per percentile.
    pub p50_ratio: f64,
    pub p90_ratio: f64,
    pub p99_ratio: f64,
}

impl LatencyDrift {
    fn new(stage: &str, first: LatencySummary, last: LatencySummary) -> Self {
        let ratio = |l: f64, f: f64| if f > 0.0 { l / f } else { f64::NAN };
        Self {
            stage: stage.to_owned(),
            p50_ratio: ratio(last.p50, first.p50),
            p90_ratio: ratio(last.p90, first.p90),
            p99_ratio: ratio(last.p99, first.p99),
            first,
            last,
        }
    }

    fn within_limit(&self) -> bool {
        [self.p50_ratio, self.p90_ratio, self.p99_ratio]
            .iter()
            .all(|r| (r - 1.0).abs() <= LATENCY_DRIFT_LIMIT)
    }
}

/// A target of the soak and whether it was met.
#[derive(Debug, Clone, Serialize)]
pub struct Target {
    pub target: String,
    pub met: bool,
    pub measured: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    pub command: String,
    /// The publisher's stream, as it describes it (the walks and how many laps).
    pub source: String,
    pub duration_s: f64,
    pub speed: f64,
    pub wall_s: f64,
    pub launcher_exit: String,
    pub complete: bool,
    pub predictions_received: u64,
    pub lost: u64,
    pub samples_sent: u64,
    pub window_s: f64,
    pub latency: Vec<LatencyDrift>,
    pub memory: Vec<ProcessMemory>,
    pub memory_samples: Vec<MemorySample>,
    pub targets: Vec<Target>,
}

impl SoakReport {
    pub fn targets_met(&self) -> bool {
        self.targets.iter().all(|t| t.met)
    }

    pub fn to_markdown(&self) -> String {
        let mut md = format!(
            "# Soak\n\n`{}`: {}; {:.0} s of stream at {}x real time in {:.0} s; launcher {}.\n\n",
            self.command, self.source, self.duration_s, self.speed, self.wall_s, self.launcher_exit
        );
        md += "## Targets\n\n";
        let rows: Vec<Vec<String>> = self
            .targets
            .iter()
            .map(|t| {
                vec![
                    t.target.clone(),
                    t.measured.clone(),
                    if t.met { "met" } else { "NOT MET" }.to_owned(),
                ]
            })
            .collect();
        md += &markdown_table(&["target", "measured", ""], &rows);
        md += &format!(
            "\n## Latency, first and last {:.0} s of stream\n\n",
            self.window_s
        );
        let named: Vec<(String, LatencySummary)> = self
            .latency
            .iter()
            .flat_map(|d| {
                [
                    (format!("{} (first)", d.stage), d.first),
                    (format!("{} (last)", d.stage), d.last),
                ]
            })
            .collect();
        let rows: Vec<(&str, LatencySummary)> = named.iter().map(|(n, s)| (n.as_str(), *s)).collect();
        md += &LatencySummary::markdown(&rows);
        md += "\nLast / first:\n\n";
        let ratios: Vec<Vec<String>> = self
            .latency
            .iter()
            .map(|d| {
                std::iter::once(d.stage.clone())
                    .chain([d.p50_ratio, d.p90_ratio, d.p99_ratio].map(|r| format!("{r:.3}")))
                    .collect()
            })
            .collect();
        md += &markdown_table(&["stage", "p50", "p90", "p99"], &ratios);
        md += "\n## Resident memory\n\n";
        let rows: Vec<Vec<String>> = self
            .memory
            .iter()
            .map(|m| {
                vec![
                    m.process.clone(),
                    format!("{:.2}", m.baseline_kib as f64 / 1024.0),
                    format!("{:.2}", m.max_after_baseline_kib as f64 / 1024.0),
                    format!("{:.2}", m.last_kib as f64 / 1024.0),
                    format!("{:+}", m.growth_bytes / 1024),
                ]
            })
            .collect();
        md += &markdown_table(
            &[
                "process",
                "after 1 min MiB",
                "max after MiB",
                "last MiB",
                "growth KiB",
            ],
            &rows,
        );
        md += "\nEvery five minutes, and the last sample (KiB):\n\n";
        let mut next_s = 0.0;
        let last = self.memory_samples.len().saturating_sub(1);
        let rows: Vec<Vec<String>> = self
            .memory_samples
            .iter()
            .enumerate()
            .filter(|&(i, s)| {
                let due = s.at_s >= next_s;
                if due {
                    next_s = (s.at_s / 300.0).floor() * 300.0 + 300.0;
                }
                due || i == last
            })
            .map(|(_, s)| s)
            .map(|s| {
                std::iter::once(format!("{:.0}", s.at_s))
                    .chain(s.rss_kib.iter().map(|r| r.map_or("-".into(), |k| k.to_string())))
                    .collect()
            })
            .collect();
        let header: Vec<String> = std::iter::once("s".to_owned())
            .chain(PROCESSES.iter().map(|p| (*p).to_owned()))
            .collect();
        md += &markdown_table(&header, &rows);
        md
    }
}

/// A process's resident set, in KiB, from `/proc/PID/status`.
fn rss_kib(pid: i32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line["VmRSS:".len()..]
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()
}

/// Each process's memory from the first sample after `SETTLE` on.
fn memory_account(samples: &[MemorySample]) -> Vec<ProcessMemory> {
    PROCESSES
        .iter()
        .enumerate()
        .filter_map(|(i, name)| {
            let after: Vec<u64> = samples
                .iter()
                .filter(|s| s.at_s >= SETTLE.as_secs_f64())
                .filter_map(|s| s.rss_kib[i])
                .collect();
            let (&baseline, &last) = (after.first()?, after.last()?);
            let max = after.iter().copied().max().unwrap_or(baseline);
            Some(ProcessMemory {
                process: (*name).to_owned(),
                baseline_kib: baseline,
                max_after_baseline_kib: max,
                last_kib: last,
                growth_bytes: (max as i64 - baseline as i64) * 1024,
            })
        })
        .collect()
}

/// End-to-end and inference latency of the predictions whose window ended in the first and in
/// the last `window_s` of stream time.
fn latency_drift(
    log: &Path,
    sample_rate_hz: f64,
    duration_s: f64,
    window_s: f64,
) -> Result<Vec<LatencyDrift>, String> {
    let predictions = JsonLinesLog::read(log)?;
    let mut histograms: [_; 4] = std::array::from_fn(|_| latency_histogram());
    for p in &predictions {
        let at_s = p.last_sample as f64 / sample_rate_hz;
        let window = if at_s < window_s {
            0
        } else if at_s >= duration_s - window_s {
            2
        } else {
            continue;
        };
        for (h, us) in histograms[window..window + 2]
            .iter_mut()
            .zip([p.end_to_end_us, p.inference_us])
        {
            h.saturating_record((us * 1e3).max(1.0) as u64);
        }
    }
    let s = LatencySummary::from_nanos;
    Ok(vec![
        LatencyDrift::new("end to end", s(&histograms[0]), s(&histograms[2])),
        LatencyDrift::new("inference", s(&histograms[1]), s(&histograms[3])),
    ])
}

fn targets(report: &SoakReport) -> Vec<Target> {
    let mut targets = vec![
        Target {
            target: format!("{:.0} s of stream replayed", report.duration_s),
            met: report.launcher_exit == "exited with status 0",
            measured: format!("launcher {} after {:.0} s", report.launcher_exit, report.wall_s),
        },
        Target {
            target: "0 lost, the report complete".into(),
            met: report.lost == 0 && report.complete,
            measured: format!(
                "{} lost of {} predictions, complete: {}",
                report.lost, report.predictions_received, report.complete
            ),
        },
    ];
    for m in &report.memory {
        targets.push(Target {
            target: format!(
                "{}: resident memory grows at most {} bytes after the first minute",
                m.process, RSS_GROWTH_LIMIT_BYTES
            ),
            met: m.growth_bytes <= RSS_GROWTH_LIMIT_BYTES as i64,
            measured: format!("{:+} bytes", m.growth_bytes),
        });
    }
    if report.memory.len() < PROCESSES.len() {
        targets.push(Target {
            target: "every process's memory sampled after the first minute".into(),
            met: false,
            measured: format!("{} of {}", report.memory.len(), PROCESSES.len()),
        });
    }
    for d in &report.latency {
        targets.push(Target {
            target: format!(
                "{}: last {:.0} s's p50, p90, p99 within {:.0} % of the first's",
                d.stage,
                report.window_s,
                LATENCY_DRIFT_LIMIT * 100.0
            ),
            met: d.within_limit() && d.first.count > 0 && d.last.count > 0,
            measured: format!(
                "x{:.3}, x{:.3}, x{:.3} ({} and {} windows)",
                d.p50_ratio, d.p90_ratio, d.p99_ratio, d.first.count, d.last.count
            ),
        });
    }
    targets
}

/// Runs the soak and writes its report; `Err` when it could not run, a report whose targets
/// say what was missed otherwise.
pub fn soak(settings: &SoakSettings) -> Result<SoakReport, String> {
    if !(settings.duration_s.is_finite()
        && settings.duration_s >= 2.0 * settings.window_s
        && settings.window_s > 0.0)
    {
        return Err(format!(
            "--duration {} and --window {}: expected a duration of at least two windows",
            settings.duration_s, settings.window_s
        ));
    }
    // The publisher's own source, for its description and sample rate.
    let source = SyntheticSource::new(
        0,
        SyntheticSelection {
            split: Some(common::dataset::Split::Test),
            duration_s: Some(settings.duration_s),
            looped: true,
            ..SyntheticSelection::default()
        },
    )
    .map_err(|e| e.to_string())?;
    let run_out = settings.out.join("run");
    std::fs::create_dir_all(&settings.out).map_err(|e| format!("{}: {e}", settings.out.display()))?;
    let args = vec![
        "--split=test".to_owned(),
        "--loop".to_owned(),
        format!("--duration={}", settings.duration_s),
        format!("--speed={}", settings.speed),
        format!("--out={}", run_out.display()),
        // Every reading into run.mcap too: the recorder's heaviest work, and the memory the
        // MCAP writer's summary takes until it goes on in a new file.
        "--record-samples".to_owned(),
    ];
    let command = format!("pipeline run {}", args.join(" "));
    let prefix = format!("trnsoak{}_", std::process::id());
    let started = Instant::now();
    let (mut launcher, lines) = start_run(&prefix, &args)?;
    let expected = Duration::from_secs_f64(settings.duration_s / settings.speed);
    let mut samples = Vec::new();
    let mut next_sample = started;
    let mut next_progress = started + PROGRESS_EVERY;
    let status = loop {
        if let Some(status) = launcher.try_wait().map_err(|e| e.to_string())? {
            break status;
        }
        let now = Instant::now();
        if now >= next_sample {
            let pids = PROCESSES.map(|name| match name {
                "launcher" => Some(launcher.id() as i32),
                name => started_pid(&lines, name),
            });
            samples.push(MemorySample {
                at_s: started.elapsed().as_secs_f64(),
                rss_kib: pids.map(|pid| pid.and_then(rss_kib)),
            });
            next_sample += settings.sample_every;
        }
        if now >= next_progress {
            let elapsed = started.elapsed();
            let rss = samples.last().map_or(String::new(), |s: &MemorySample| {
                PROCESSES
                    .iter()
                    .zip(s.rss_kib)
                    .map(|(p, r)| {
                        format!(
                            "{p} {}",
                            r.map_or("-".into(), |k| format!("{:.1}", k as f64 / 1024.0))
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            });
            eprintln!(
                "soak: {:.0} of {:.0} s, ETA {:.0} min; resident MiB: {rss}",
                elapsed.as_secs_f64(),
                expected.as_secs_f64(),
                expected.saturating_sub(elapsed).as_secs_f64() / 60.0
            );
            next_progress += PROGRESS_EVERY;
        }
        std::thread::sleep(Duration::from_millis(100).min(settings.sample_every));
    };
    let wall_s = started.elapsed().as_secs_f64();
    // Keep the launcher's lines (the processes' messages and status) for a reader.
    let text: String = lines
        .lock()
        .map(|lines| lines.iter().map(|(_, l)| format!("{l}\n")).collect())
        .unwrap_or_default();
    let launcher_log = settings.out.join("launcher.log");
    std::fs::write(&launcher_log, text).map_err(|e| format!("{}: {e}", launcher_log.display()))?;
    let left = processes_of(&prefix);
    if !left.is_empty() {
        return Err(format!("the run left processes {left:?} behind"));
    }
    let report_path = run_out.join("report.json");
    let run_report: RunReport = std::fs::read_to_string(&report_path)
        .map_err(|e| e.to_string())
        .and_then(|text| serde_json::from_str(&text).map_err(|e| e.to_string()))
        .map_err(|e| {
            format!(
                "{}: {e} (the launcher {}; see {})",
                report_path.display(),
                describe_exit(status),
                launcher_log.display()
            )
        })?;
    let latency = latency_drift(
        &run_out.join("predictions.jsonl"),
        source.sample_rate_hz(),
        settings.duration_s,
        settings.window_s,
    )?;
    let mut report = SoakReport {
        command,
        source: source.describe(),
        duration_s: settings.duration_s,
        speed: settings.speed,
        wall_s,
        launcher_exit: describe_exit(status),
        complete: run_report.complete,
        predictions_received: run_report.predictions_received,
        lost: run_report.lost,
        samples_sent: run_report.samples_sent,
        window_s: settings.window_s,
        latency,
        memory: memory_account(&samples),
        memory_samples: samples,
        targets: Vec::new(),
    };
    report.targets = targets(&report);
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    for (name, text) in [("soak.json", json), ("soak.md", report.to_markdown())] {
        let path = settings.out.join(name);
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(at_s: f64, rss: u64) -> MemorySample {
        MemorySample {
            at_s,
            rss_kib: [Some(rss), Some(rss + 1), None, Some(rss)],
        }
    }

    #[test]
    fn memory_growth_is_measured_from_the_first_sample_after_the_first_minute() {
        // Start-up growth before 60 s does not count; a peak after it does.
        let samples = [
            sample(0.0, 1000),
            sample(30.0, 9000),
            sample(61.0, 10_000),
            sample(600.0, 12_000),
            sample(3600.0, 10_500),
        ];
        let memory = memory_account(&samples);
        // The classifier was never sampled: no account for it (and a target says so).
        assert_eq!(
            memory.iter().map(|m| m.process.as_str()).collect::<Vec<_>>(),
            ["launcher", "publisher", "recorder"]
        );
        let launcher = &memory[0];
        assert_eq!(
            (
                launcher.baseline_kib,
                launcher.max_after_baseline_kib,
                launcher.last_kib
            ),
            (10_000, 12_000, 10_500)
        );
        assert_eq!(launcher.growth_bytes, 2000 * 1024);
    }

    #[test]
    fn latency_is_compared_in_the_first_and_last_windows_only() {
        let dir = std::env::temp_dir().join(format!("soak-latency-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let line = |last_sample: u64, e2e: f64| {
            format!(
                "{{\"publisher_run\":1,\"classifier_run\":2,\"stream\":0,\"window\":0,\"first_sample\":0,\"last_sample\":{last_sample},\"class\":\"a\",\"true_class\":null,\"true_contact\":null,\"probabilities\":[1.0],\"end_to_end_us\":{e2e},\"inference_us\":100.0}}\n"
            )
        };
        // 400 Hz, 30 s, 10 s windows: 500 us in the first, 9000 us in the middle (left out),
        // 550 us in the last.
        let text: String = [
            line(100, 500.0),
            line(3999, 500.0),
            line(6000, 9000.0),
            line(8500, 550.0),
            line(11_999, 550.0),
        ]
        .concat();
        let log = dir.join("predictions.jsonl");
        std::fs::write(&log, text).unwrap();
        let drift = latency_drift(&log, 400.0, 30.0, 10.0).unwrap();
        let e2e = &drift[0];
        assert_eq!((e2e.first.count, e2e.last.count), (2, 2));
        assert!((e2e.p50_ratio - 1.1).abs() < 0.01, "{e2e:?}");
        // The inference did not change.
        assert!(drift[1].within_limit());
        assert!((drift[1].p99_ratio - 1.0).abs() < 1e-9);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_target_missed_is_named() {
        let mut report = SoakReport {
            command: "pipeline run".into(),
            source: "synthetic".into(),
            duration_s: 3600.0,
            speed: 1.0,
            wall_s: 3601.0,
            launcher_exit: "exited with status 0".into(),
            complete: true,
            predictions_received: 100,
            lost: 0,
            samples_sent: 1000,
            window_s: 600.0,
            latency: vec![LatencyDrift::new(
                "end to end",
                LatencySummary {
                    p50: 100.0,
                    p90: 200.0,
                    p99: 300.0,
                    count: 10,
                    ..LatencySummary::default()
                },
                LatencySummary {
                    p50: 105.0,
                    p90: 200.0,
                    p99: 340.0,
                    count: 10,
                    ..LatencySummary::default()
                },
            )],
            memory: memory_account(&[sample(61.0, 10_000), sample(3600.0, 10_500)]),
            memory_samples: Vec::new(),
            targets: Vec::new(),
        };
        report.targets = targets(&report);
        let missed: Vec<&str> = report
            .targets
            .iter()
            .filter(|t| !t.met)
            .map(|t| t.target.as_str())
            .collect();
        // p99 340 / 300 = 1.13; the classifier's memory was never read.
        assert_eq!(missed.len(), 2, "{missed:?}");
        assert!(missed[0].contains("every process's memory"), "{missed:?}");
        assert!(missed[1].starts_with("end to end"), "{missed:?}");
        assert!(report.to_markdown().contains("NOT MET"));
        report.lost = 1;
        assert!(!targets(&report)[1].met);
    }
}
