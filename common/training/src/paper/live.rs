//! Live runs: the real pipeline (`pipeline run`) on the test split, one per method and sweep
//! point, and what each one measured.

use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::metrics::LatencySummary;
use common::run_report::{ModalityWeight, RunReport};
use serde::Serialize;

/// What the pipeline measured in one run.
#[derive(Debug, Clone, Serialize)]
pub(super) struct LiveResult {
    /// The run's directory (its report.json, report.md, predictions.jsonl and log).
    pub(super) run: PathBuf,
    pub(super) predictions: u64,
    pub(super) lost: u64,
    pub(super) accuracy: Option<f64>,
    pub(super) acc_min: Option<f64>,
    pub(super) acc_min_class: Option<String>,
    /// The classifier's single-window inference, microseconds.
    pub(super) inference_us: LatencySummary,
    /// Last reading published to prediction received, microseconds (queueing included: the
    /// runs replay as fast as the classifier takes the readings).
    pub(super) end_to_end_us: LatencySummary,
    pub(super) modality_weights: Vec<ModalityWeight>,
}

impl LiveResult {
    pub(super) fn new(run: PathBuf, report: &RunReport) -> Self {
        let c = &report.classification;
        Self {
            run,
            predictions: report.predictions_received,
            lost: report.lost,
            accuracy: c.accuracy,
            acc_min: c.acc_min,
            acc_min_class: c.acc_min_class.clone(),
            inference_us: report.latency_us.inference,
            end_to_end_us: report.latency_us.end_to_end,
            modality_weights: report.modality_weights.clone(),
        }
    }
}

/// What the live runs replay, in the launcher's options, and in words: the whole test split,
/// or in quick mode a tour of every terrain (the first 2.5 s of one walk on each; 20 s of a
/// data set directory's stitched windows).
pub(super) fn replay_args(data: &str, quick: bool) -> (Vec<String>, String) {
    let owned = |args: &[&str]| args.iter().map(|a| (*a).to_owned()).collect::<Vec<_>>();
    let mut args = owned(&["--max", "--split", "test"]);
    let words = match (data.strip_prefix("synthetic:"), quick) {
        (Some(seed), quick) => {
            args.extend(owned(&["--seed", seed]));
            if quick {
                args.extend(owned(&["--walks-per-terrain", "1", "--walk-seconds", "2.5"]));
                "the first 2.5 s of one test walk on each terrain"
            } else {
                "the whole test split"
            }
        }
        (None, quick) => {
            args.extend(owned(&["--data", data]));
            if quick {
                args.extend(owned(&["--duration", "20"]));
                "20 s of the test split's stitched windows"
            } else {
                "the whole test split"
            }
        }
    };
    (args, words.to_owned())
}

pub(super) fn pipeline_launcher(given: Option<&Path>) -> Result<PathBuf, String> {
    let path = match given {
        Some(path) => path.to_owned(),
        None => std::env::current_exe()
            .map_err(|e| format!("cannot find this executable: {e}"))?
            .with_file_name("pipeline"),
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(format!(
            "the pipeline launcher {} is missing: build it (cargo build --release -p pipeline) or give --pipeline",
            path.display()
        ))
    }
}

/// A run of the real pipeline on the test split, as fast as the classifier takes readings.
pub(super) struct LiveRunner {
    pub(super) launcher: PathBuf,
    pub(super) replay: Vec<String>,
    pub(super) dir: PathBuf,
}

impl LiveRunner {
    pub(super) fn run(
        &self,
        name: &str,
        model: &Path,
        perturbation: &[String],
    ) -> Result<LiveResult, Box<dyn Error>> {
        let out = self.dir.join(name);
        let log_path = self.dir.join(format!("{name}.log"));
        let log = std::fs::File::create(&log_path)
            .map_err(|e| format!("cannot create {}: {e}", log_path.display()))?;
        let mut command = Command::new(&self.launcher);
        command
            .arg("run")
            .arg("--model")
            .arg(model)
            .arg("--out")
            .arg(&out)
            .args(&self.replay)
            .args(perturbation);
        let status = command
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .status()
            .map_err(|e| format!("cannot start {}: {e}", self.launcher.display()))?;
        if !status.success() {
            let text = std::fs::read_to_string(&log_path).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(5).collect();
            return Err(format!(
                "live run {name} failed ({status}); the end of {}:\n{}",
                log_path.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join("\n")
            )
            .into());
        }
        let report_path = out.join("report.json");
        let text =
            std::fs::read_to_string(&report_path).map_err(|e| format!("{}: {e}", report_path.display()))?;
        let report: RunReport =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", report_path.display()))?;
        if report.lost > 0 || !report.complete {
            return Err(format!(
                "live run {name}: {} predictions lost, complete: {} (see {})",
                report.lost,
                report.complete,
                log_path.display()
            )
            .into());
        }
        Ok(LiveResult::new(out, &report))
    }
}
