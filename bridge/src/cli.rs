//! The `bridge` command line.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use common::error::positive_seconds;
use common::transport;

use crate::forward::{ForwardSettings, forward};
use crate::receive::{ReceiveSettings, receive};
use crate::session::ZenohOptions;

/// The robot's predictions over Zenoh: `forward` on the robot, `receive` on another machine.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// On the robot: the classifier's predictions and this bridge's health, from shared memory
    /// to `terrain/<robot>/predictions` and `terrain/<robot>/health`, until SIGINT or SIGTERM.
    Forward {
        #[command(flatten)]
        zenoh: ZenohOptions,
        /// The classifier's model file (names the classes).
        #[arg(long, default_value = "models/haptr2-light.onnx")]
        model: PathBuf,
        /// iceoryx2 prefix of the run (default: $TERRAIN_IOX2_PREFIX, else iceoryx2's).
        #[arg(long)]
        prefix: Option<String>,
        /// Predictions held for Zenoh; beyond, the next one is dropped and counted.
        #[arg(long, default_value_t = 1024)]
        queue: usize,
        /// Seconds between health messages.
        #[arg(long, default_value_t = 1.0)]
        health_every: f64,
    },
    /// On another machine: the robot's predictions into OUT/predictions.jsonl (as its recorder
    /// logs them), until its bridge stops; then OUT/receive.json and receive.md.
    Receive {
        #[command(flatten)]
        zenoh: ZenohOptions,
        #[arg(long, default_value = "runs/received")]
        out: PathBuf,
        /// Seconds without a message from the robot after which it is given up on.
        #[arg(long, default_value_t = 10.0)]
        silence_timeout: f64,
    },
}

fn run(args: Args) -> Result<(), String> {
    match args.command {
        Command::Forward {
            zenoh,
            model,
            prefix,
            queue,
            health_every,
        } => {
            let settings = ForwardSettings {
                prefix: transport::resolve_prefix(prefix.as_deref()),
                model,
                zenoh,
                queue,
                health_every: positive_seconds("health-every", health_every)?,
            };
            let outcome = forward(&settings);
            transport::leave_prefix("bridge", &settings.prefix);
            let health = outcome.map_err(|e| e.to_string())?;
            common::status!(
                "bridge: forwarded {} of {} predictions ({} dropped: Zenoh could not keep up)",
                health.forwarded,
                health.received,
                health.dropped
            );
            Ok(())
        }
        Command::Receive {
            zenoh,
            out,
            silence_timeout,
        } => {
            let settings = ReceiveSettings {
                zenoh,
                out,
                silence_timeout: positive_seconds("silence-timeout", silence_timeout)?,
            };
            receive(&settings).map(|_| ()).map_err(|e| e.to_string())
        }
    }
}

/// Parses `args` (the first is the program name) and runs the process.
pub fn main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    transport::handle_termination_requests();
    transport::quiet_iceoryx2_log();
    match run(Args::parse_from(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            common::status!("bridge: error: {message}");
            ExitCode::FAILURE
        }
    }
}
