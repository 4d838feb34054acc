//! The `recorder` command line, apart from `main` so that the launcher can run the same
//! process from its own executable (`pipeline recorder ...`).

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use crate::mcap_recording::Split;
use crate::run::{RecorderSettings, run};
use clap::Parser;
use common::error::positive_seconds;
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
    /// Go on in a new MCAP file (run_1.mcap, run_2.mcap, ...) after this many seconds of the
    /// run in one file (0: never). A file's summary indexes its every chunk, so the writer's
    /// memory grows with the file until it is finished.
    #[arg(long, default_value_t = 300.0)]
    split_seconds: f64,
    /// Go on in a new MCAP file once one holds this many MiB (0: never).
    #[arg(long, default_value_t = 1024)]
    split_mib: u64,
}

/// Parses `args` (the first is the program name) and runs the process.
pub fn main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    transport::handle_termination_requests();
    transport::quiet_iceoryx2_log();
    let args = Args::parse_from(args);
    let every = if args.split_seconds == 0.0 {
        None
    } else {
        match positive_seconds("split-seconds", args.split_seconds) {
            Ok(every) => Some(every),
            Err(message) => {
                common::status!("recorder: error: {message}");
                return ExitCode::FAILURE;
            }
        }
    };
    let settings = RecorderSettings {
        prefix: transport::resolve_prefix(args.prefix.as_deref()),
        model: args.model,
        out: args.out,
        record_samples: args.record_samples,
        split: Split {
            every,
            bytes: (args.split_mib > 0).then(|| args.split_mib.saturating_mul(1 << 20)),
        },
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
