//! `pipeline bench --load STREAMSxHZ ...`: how the pipeline's cost grows with the work. One
//! real-time run per load, synthetic robots of four feet each (`publisher --robots --rate`),
//! and per load the end-to-end latency, the classifier's share of a core and its cost per
//! reading, what was lost, and whether the run kept real time.

use std::path::Path;
use std::str::FromStr;
use std::sync::atomic::AtomicBool;

use common::metrics::markdown_table;
use publisher::source::STREAMS_PER_ROBOT as FEET;
use serde::{Deserialize, Serialize};
use terrain_inference::EngineChoice;

use crate::config::PipelineConfig;
use crate::supervisor::run_pipeline;

/// A replay that ends this much later than its stream time fell behind its pace.
const REAL_TIME_SLACK: f64 = 1.05;

/// One load: streams (a multiple of four: whole robots) at a sample rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Load {
    pub streams: usize,
    pub rate_hz: f64,
}

impl Load {
    pub fn readings_per_second(&self) -> f64 {
        self.streams as f64 * self.rate_hz
    }
}

impl FromStr for Load {
    type Err = String;

    /// `16x400`: sixteen streams (four robots) at 400 Hz.
    fn from_str(text: &str) -> Result<Self, String> {
        let expected = || format!("--load {text}: expected STREAMSxHZ, such as 16x400");
        let (streams, rate) = text.split_once('x').ok_or_else(expected)?;
        let streams: usize = streams.trim().parse().map_err(|_| expected())?;
        let rate_hz: f64 = rate.trim().parse().map_err(|_| expected())?;
        if streams == 0 || !streams.is_multiple_of(FEET) {
            return Err(format!(
                "--load {text}: expected a multiple of {FEET} streams (whole robots of {FEET} feet)"
            ));
        }
        // The publisher checks the robots and the rate against their bounds.
        Ok(Self { streams, rate_hz })
    }
}

/// What one load's run measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LoadResult {
    pub load: Load,
    pub readings_received: u64,
    pub windows: u64,
    pub predictions_lost: u64,
    pub readings_missing: u64,
    pub complete: bool,
    pub end_to_end_p50_us: f64,
    pub end_to_end_p99_us: f64,
    pub inference_p50_us: f64,
    pub inference_p99_us: f64,
    /// A window's last reading, published to received (p99): the hop, and the wait behind
    /// windows of other streams that closed just before.
    pub last_reading_p99_us: f64,
    /// The classifier's CPU time over the run's streaming time.
    pub classifier_core_share: Option<f64>,
    /// The classifier's CPU time per reading received (inference included).
    pub classifier_us_per_reading: Option<f64>,
    /// Streaming time over the stream's duration: above `REAL_TIME_SLACK` (1.05) the replay fell
    /// behind its pace.
    pub time_ratio: f64,
    /// Nothing lost, nothing missing, the report complete, and the pace kept.
    pub real_time: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LoadReport {
    pub model: String,
    pub engine: String,
    pub seconds: f64,
    pub loads: Vec<LoadResult>,
}

/// Runs each load in real time for `seconds`; writes `load.json` and `load.md` into `out`.
pub fn load_test(
    model: &Path,
    engine: EngineChoice,
    loads: &[Load],
    seconds: f64,
    out: &Path,
) -> Result<LoadReport, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut results = Vec::new();
    let (mut model_name, mut engine_name) = (String::new(), String::new());
    for (i, load) in loads.iter().enumerate() {
        eprintln!(
            "pipeline bench: load {}/{}: {} streams at {} Hz ({:.0} readings/s) for {seconds} s",
            i + 1,
            loads.len(),
            load.streams,
            load.rate_hz,
            load.readings_per_second()
        );
        let mut config = PipelineConfig {
            out: out.join(format!("{}x{}", load.streams, load.rate_hz)),
            ..PipelineConfig::default()
        };
        config.classifier.model = model.to_owned();
        config.classifier.engine = engine;
        config.publisher.replay.duration = Some(seconds);
        config.publisher.replay.robots = load.streams / FEET;
        config.publisher.replay.rate = Some(load.rate_hz);
        config.publisher.replay.validate()?;
        let never = AtomicBool::new(false);
        let run = run_pipeline(&config, &never).map_err(|e| e.to_string())?;
        let report = &run.report;
        let streaming = run.streaming.as_secs_f64();
        let received = report.samples_received_by_classifier;
        let time_ratio = streaming / seconds;
        let result = LoadResult {
            load: *load,
            readings_received: received,
            windows: report.predictions_received,
            predictions_lost: report.lost,
            readings_missing: report.samples_missing,
            complete: report.complete,
            end_to_end_p50_us: report.latency_us.end_to_end.p50,
            end_to_end_p99_us: report.latency_us.end_to_end.p99,
            inference_p50_us: report.latency_us.inference.p50,
            inference_p99_us: report.latency_us.inference.p99,
            last_reading_p99_us: report.latency_us.transport.p99,
            classifier_core_share: run.classifier_cpu_seconds.map(|cpu| cpu / streaming),
            classifier_us_per_reading: run
                .classifier_cpu_seconds
                .filter(|_| received > 0)
                .map(|cpu| cpu * 1e6 / received as f64),
            time_ratio,
            real_time: report.complete
                && report.lost == 0
                && report.samples_missing == 0
                && time_ratio <= REAL_TIME_SLACK,
        };
        model_name.clone_from(&report.model);
        engine_name.clone_from(&report.engine);
        results.push(result);
    }
    let report = LoadReport {
        model: model_name,
        engine: engine_name,
        seconds,
        loads: results,
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    std::fs::write(out.join("load.json"), json).map_err(|e| e.to_string())?;
    std::fs::write(out.join("load.md"), report.to_markdown()).map_err(|e| e.to_string())?;
    Ok(report)
}

impl LoadReport {
    /// The load that kept real time with the most readings per second.
    pub fn largest_real_time(&self) -> Option<&LoadResult> {
        self.loads.iter().filter(|r| r.real_time).max_by(|a, b| {
            a.load
                .readings_per_second()
                .total_cmp(&b.load.readings_per_second())
        })
    }

    pub fn to_markdown(&self) -> String {
        let optional =
            |value: Option<f64>, format: fn(f64) -> String| value.map_or("unknown".to_owned(), format);
        let rows: Vec<Vec<String>> = self
            .loads
            .iter()
            .map(|r| {
                vec![
                    format!("{} x {} Hz", r.load.streams, r.load.rate_hz),
                    format!("{:.0}", r.load.readings_per_second()),
                    r.windows.to_string(),
                    format!("{:.1} / {:.1}", r.end_to_end_p50_us, r.end_to_end_p99_us),
                    format!("{:.1} / {:.1}", r.inference_p50_us, r.inference_p99_us),
                    format!("{:.1}", r.last_reading_p99_us),
                    optional(r.classifier_core_share, |s| format!("{:.1} %", 100.0 * s)),
                    optional(r.classifier_us_per_reading, |us| format!("{us:.2}")),
                    format!("{} / {}", r.predictions_lost, r.readings_missing),
                    format!("{:.3}", r.time_ratio),
                    if r.real_time { "yes" } else { "no" }.to_owned(),
                ]
            })
            .collect();
        let mut out = format!(
            "# Pipeline load: {} ({} engine), {} s of real time per load\n\n",
            self.model, self.engine, self.seconds
        );
        out.push_str(&markdown_table(
            &[
                "load",
                "readings/s",
                "windows",
                "end to end p50 / p99 us",
                "inference p50 / p99 us",
                "last reading's hop p99 us",
                "classifier CPU",
                "classifier us / reading",
                "lost predictions / readings",
                "run / stream time",
                "real time",
            ],
            &rows,
        ));
        out.push('\n');
        out.push_str(&match self.largest_real_time() {
            Some(r) => format!(
                "Largest load kept in real time with nothing lost: {} streams at {} Hz ({:.0} readings/s).\n",
                r.load.streams,
                r.load.rate_hz,
                r.load.readings_per_second()
            ),
            None => "No load was kept in real time with nothing lost.\n".to_owned(),
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_load_is_whole_robots_at_a_rate() {
        assert_eq!(
            "16x400".parse::<Load>().unwrap(),
            Load {
                streams: 16,
                rate_hz: 400.0
            }
        );
        assert_eq!(
            "64x2000".parse::<Load>().unwrap().readings_per_second(),
            128_000.0
        );
        for bad in ["16", "x400", "16xfast"] {
            let err = bad.parse::<Load>().unwrap_err();
            assert!(err.contains("expected STREAMSxHZ"), "{bad}: {err}");
        }
        for bad in ["6x400", "0x400"] {
            let err = bad.parse::<Load>().unwrap_err();
            assert!(err.contains("multiple of 4 streams"), "{bad}: {err}");
        }
    }
}
