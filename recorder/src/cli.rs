//! The `recorder` command line, apart from `main` so that the launcher can run the same
//! process from its own executable (`pipeline recorder ...`).

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use crate::run::{RecorderSettings, run};
use clap::Parser;
use common::transport;

/// Logs the classifier's predictions and writes the run's report at the end of the stream.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// The classifier's model file (names the classes; predictions must come from it).
    #[arg(long, default_value = "models/haptr2-light.onnx")]
    model: PathBuf,
    /// Output directory: predictions.jsonl, run.mcap, report.json, report.md.
    #[arg(long, default_value = "runs/latest")]
    out: PathBuf,
    /// Every sensor reading into run.mcap too, one channel per stream (the publisher must
    /// then wait for two readers: `publisher --readers 2`).
    #[arg(long)]
    record_samples: bool,
    /// iceoryx2 prefix of the run (default: $TERRAIN_IOX2_PREFIX, else iceoryx2's).
    #[arg(long)]
    prefix: Option<String>,
}

/// Parses `args` (the first is the program name) and runs the process.
pub fn main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    transport::handle_termination_requests();
    transport::quiet_iceoryx2_log();
    let args = Args::parse_from(args);
    let settings = RecorderSettings {
        prefix: transport::resolve_prefix(args.prefix.as_deref()),
        model: args.model,
        out: args.out,
        record_samples: args.record_samples,
    };
    let outcome = run(&settings);
    transport::leave_prefix("recorder", &settings.prefix);
    match outcome {
        Ok(report) => {
            common::status!(
                "recorder: {} predictions; report in {}",
                report.predictions_received,
                settings.out.join("report.md").display()
            );
            if report.complete {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(3)
            }
        }
        Err(e) => {
            common::status!("recorder: error: {e}");
            ExitCode::FAILURE
        }
    }
}
