//! `pipeline bench`: the pipeline's latency in real time, the bare iceoryx2 hop it is built
//! on, and the `--max` replay throughput next to the classifier's standalone inference rate,
//! all measured in one command so that the ratios compare like with like on a noisy machine
//! (`--load` runs [`crate::load`] instead).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use common::metrics::{LatencySummary, latency_histogram, markdown_table};
use common::run_report::LatencyReport;
use serde::{Deserialize, Serialize};
use terrain_inference::{EngineChoice, TerrainModel};

use crate::config::PipelineConfig;
use crate::supervisor::{LaunchError, RunOutcome, fresh_prefix, run_pipeline};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchReport {
    pub model: String,
    /// The engine of the live runs, from their report (the standalone one is loaded with the
    /// same choice).
    pub engine: String,
    pub realtime_seconds: f64,
    /// Per stage, from the real-time run's report.
    pub pipeline: LatencyReport,
    /// One reading, publish + notify -> WaitSet wake-up -> receive, between two processes.
    pub bare_iceoryx2: LatencySummary,
    /// end_to_end.p99 / (inference.p99 + 2 * bare.p99); target <= 1.
    pub end_to_end_p99_budget_ratio: f64,
    pub max_replay_windows: u64,
    pub max_replay_seconds: f64,
    pub max_replay_windows_per_second: f64,
    pub standalone_inference: LatencySummary,
    pub standalone_windows_per_second: f64,
    /// max replay rate / standalone rate; target >= 0.9.
    pub max_replay_ratio: f64,
    /// Live inference p50 / standalone p50; target <= 1.1.
    pub live_inference_ratio: f64,
    pub classifier_peak_resident_mib: Option<f64>,
}

/// Single-window inference in this process, one thread, through the classifier's own call
/// (kept buffers): the classifier's ceiling.
fn standalone_inference(
    model_path: &Path,
    engine: EngineChoice,
    count: usize,
) -> Result<LatencySummary, String> {
    let model = TerrainModel::load_with(model_path, 1, engine).map_err(|e| e.to_string())?;
    let mut buffers = model.buffers();
    let channels = model.metadata().channel_count();
    // A plausible stance: constant load on the normal axis, small shear and torques.
    let window: Vec<f32> = (0..model.input_len())
        .map(|i| {
            if i % channels == 2 {
                150.0
            } else {
                1.0 + (i % 7) as f32 * 0.1
            }
        })
        .collect();
    for _ in 0..50 {
        model
            .infer_into(&window, &mut buffers)
            .map_err(|e| e.to_string())?;
    }
    let mut histogram = latency_histogram();
    for _ in 0..count {
        let started = Instant::now();
        model
            .infer_into(&window, &mut buffers)
            .map_err(|e| e.to_string())?;
        histogram.saturating_record(started.elapsed().as_nanos() as u64);
    }
    Ok(LatencySummary::from_nanos(&histogram))
}

/// Runs the bare probe as two processes of this executable.
fn bare_iceoryx2(rate_hz: f64, count: u64) -> Result<LatencySummary, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let prefix = fresh_prefix();
    let receiver = Command::new(&exe)
        .args(["probe-receive", "--prefix", &prefix])
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| e.to_string())?;
    let mut sender = Command::new(&exe)
        .args([
            "probe-send",
            "--prefix",
            &prefix,
            "--rate",
            &rate_hz.to_string(),
            "--count",
            &count.to_string(),
        ])
        .stdout(Stdio::null())
        .spawn()
        .map_err(|e| e.to_string())?;
    let sent = sender.wait().map_err(|e| e.to_string())?;
    let output = receiver.wait_with_output().map_err(|e| e.to_string())?;
    let config = common::transport::config(&prefix).map_err(|e| e.to_string())?;
    let _ = common::transport::remove_run_files(&config);
    if !sent.success() || !output.status.success() {
        return Err(format!(
            "the iceoryx2 probe failed (sender {sent}, receiver {})",
            output.status
        ));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let json = text.lines().last().unwrap_or_default();
    serde_json::from_str(json).map_err(|e| format!("probe output {json:?}: {e}"))
}

fn run(config: &PipelineConfig) -> Result<RunOutcome, String> {
    let never = AtomicBool::new(false);
    run_pipeline(config, &never).map_err(|e: LaunchError| e.to_string())
}

/// The whole benchmark; writes `bench.json` and `bench.md` into `out`.
pub fn bench(model: &Path, engine: EngineChoice, seconds: f64, out: &Path) -> Result<BenchReport, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;

    eprintln!("pipeline bench: 1/4 real time, four feet at 400 Hz, {seconds} s");
    let mut realtime = PipelineConfig {
        out: out.join("realtime"),
        ..PipelineConfig::default()
    };
    realtime.classifier.model = model.to_owned();
    realtime.classifier.engine = engine;
    realtime.publisher.replay.duration = Some(seconds);
    let realtime = run(&realtime)?;

    eprintln!("pipeline bench: 2/4 bare iceoryx2 publish + notify, 1600 readings/s for 10 s");
    let bare = bare_iceoryx2(1600.0, 16_000)?;

    eprintln!("pipeline bench: 3/4 --max replay of the test walks");
    let mut max = PipelineConfig {
        out: out.join("max"),
        ..PipelineConfig::default()
    };
    max.classifier.model = model.to_owned();
    max.classifier.engine = engine;
    max.publisher.replay.max = true;
    let max = run(&max)?;

    eprintln!("pipeline bench: 4/4 standalone single-window inference, 2000 windows");
    let standalone = standalone_inference(model, engine, 2000)?;

    let l = &realtime.report.latency_us;
    let max_rate = max.report.predictions_received as f64 / max.streaming.as_secs_f64();
    let standalone_rate = 1e6 / standalone.p50;
    let report = BenchReport {
        model: realtime.report.model.clone(),
        engine: realtime.report.engine.clone(),
        realtime_seconds: seconds,
        pipeline: l.clone(),
        bare_iceoryx2: bare,
        end_to_end_p99_budget_ratio: l.end_to_end.p99 / (l.inference.p99 + 2.0 * bare.p99),
        max_replay_windows: max.report.predictions_received,
        max_replay_seconds: max.streaming.as_secs_f64(),
        max_replay_windows_per_second: max_rate,
        standalone_inference: standalone,
        standalone_windows_per_second: standalone_rate,
        max_replay_ratio: max_rate / standalone_rate,
        live_inference_ratio: l.inference.p50 / standalone.p50,
        classifier_peak_resident_mib: realtime.classifier_peak_resident_kib.map(|k| k as f64 / 1024.0),
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    std::fs::write(out.join("bench.json"), json).map_err(|e| e.to_string())?;
    std::fs::write(out.join("bench.md"), report.to_markdown()).map_err(|e| e.to_string())?;
    Ok(report)
}

impl BenchReport {
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "# Pipeline benchmark: {} ({} engine), real time for {} s\n\n",
            self.model, self.engine, self.realtime_seconds
        );
        let mut rows = self.pipeline.rows();
        rows.push(("bare iceoryx2 hop", self.bare_iceoryx2));
        rows.push(("standalone inference", self.standalone_inference));
        out.push_str(&LatencySummary::markdown(&rows));
        let memory = self
            .classifier_peak_resident_mib
            .map_or("unknown".to_owned(), |m| format!("{m:.1} MiB"));
        out.push('\n');
        out.push_str(&markdown_table(
            &["measure", "value", "target"],
            &[
                vec![
                    "end-to-end p99 / (inference p99 + 2 x bare p99)".into(),
                    format!("{:.2}", self.end_to_end_p99_budget_ratio),
                    "<= 1".into(),
                ],
                vec![
                    "end-to-end p99".into(),
                    format!("{:.1} us", self.pipeline.end_to_end.p99),
                    "<= 500 us".into(),
                ],
                vec![
                    "live inference p50 / standalone p50".into(),
                    format!("{:.2}", self.live_inference_ratio),
                    "<= 1.1".into(),
                ],
                vec![
                    "--max replay windows/s".into(),
                    format!(
                        "{:.0} ({} windows in {:.1} s)",
                        self.max_replay_windows_per_second, self.max_replay_windows, self.max_replay_seconds
                    ),
                    String::new(),
                ],
                vec![
                    "standalone windows/s (1 / inference p50)".into(),
                    format!("{:.0}", self.standalone_windows_per_second),
                    String::new(),
                ],
                vec![
                    "--max replay / standalone".into(),
                    format!("{:.2}", self.max_replay_ratio),
                    ">= 0.9".into(),
                ],
                vec![
                    "classifier peak resident memory".into(),
                    memory,
                    "<= 32 MiB".into(),
                ],
            ],
        ));
        out
    }
}

/// Default output directory of the benchmark.
pub fn default_out() -> PathBuf {
    PathBuf::from("runs/bench")
}
