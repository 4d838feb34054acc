//! The `bridge` command line.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args as ClapArgs, Parser, Subcommand};
use common::error::positive_seconds;
use common::transport;

use crate::forward::{ForwardSettings, forward};
use crate::receive::{ReceiveSettings, receive};
use crate::republish::{RepublishSettings, republish};
use crate::session::ZenohOptions;

/// The robot's predictions over Zenoh: `forward` on the robot; `receive` or `republish` on
/// another machine.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

/// This machine's side of the pipeline's shared memory.
#[derive(Debug, ClapArgs)]
struct SharedMemoryOptions {
    /// The classifier's model file (names the classes).
    #[arg(long, default_value = "models/haptr2-light.onnx")]
    model: PathBuf,
    /// iceoryx2 prefix of the run (default: $TERRAIN_IOX2_PREFIX, else iceoryx2's).
    #[arg(long)]
    prefix: Option<String>,
}

/// How the far side waits for the robot.
#[derive(Debug, ClapArgs)]
struct SilenceOptions {
    /// Seconds without a message from the robot after which it is given up on.
    #[arg(long, default_value_t = 10.0)]
    silence_timeout: f64,
}

impl SilenceOptions {
    fn timeout(&self) -> Result<std::time::Duration, String> {
        positive_seconds("silence-timeout", self.silence_timeout)
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// On the robot: the classifier's predictions, their ends of stream and this bridge's
    /// health, from shared memory to `terrain/<robot>/predictions`, `.../predictions/end` and
    /// `.../health`, until SIGINT or SIGTERM.
    Forward {
        #[command(flatten)]
        zenoh: ZenohOptions,
        #[command(flatten)]
        shared_memory: SharedMemoryOptions,
        /// Predictions held for Zenoh; beyond, the next one is dropped and counted.
        #[arg(long, default_value_t = 1024)]
        queue: usize,
        /// Predictions of each stream kept for a subscriber that joins late and asks
        /// `terrain/<robot>/predictions/latest`.
        #[arg(long, default_value_t = 16)]
        latest: usize,
        /// Seconds between health messages.
        #[arg(long, default_value_t = 1.0)]
        health_every: f64,
        /// The niceness of the bridge's threads and Zenoh's: 10 by default, so that the
        /// classifier (at 0) wins the robot's cores when both are ready; 0 for the same
        /// priority, below 0 (with CAP_SYS_NICE) for a higher one.
        #[arg(long, default_value_t = 10, allow_hyphen_values = true)]
        nice: i32,
    },
    /// On another machine: the robot's predictions into OUT/predictions.jsonl (as its recorder
    /// logs them), until its bridge stops; then OUT/receive.json and receive.md.
    Receive {
        #[command(flatten)]
        zenoh: ZenohOptions,
        #[arg(long, default_value = "runs/received")]
        out: PathBuf,
        #[command(flatten)]
        silence: SilenceOptions,
    },
    /// On another machine: the robot's predictions and their ends of stream into this
    /// machine's `terrain/predictions`, as its classifier sent them, for a `recorder` (or any
    /// reader) here; until its bridge stops.
    Republish {
        #[command(flatten)]
        zenoh: ZenohOptions,
        /// The robot's model file: a copy of the one its classifier runs.
        #[command(flatten)]
        shared_memory: SharedMemoryOptions,
        /// Readers of `terrain/predictions` (recorders) to wait for before listening to the
        /// robot: what comes before they attach would be lost.
        #[arg(long, default_value_t = 1)]
        readers: usize,
        #[command(flatten)]
        silence: SilenceOptions,
    },
}

/// The most predictions `--queue` may hold: the queue is allocated whole at start-up.
const MAX_QUEUE: usize = 1 << 20;

fn run(args: Args) -> Result<(), String> {
    match args.command {
        Command::Forward {
            zenoh,
            shared_memory,
            queue,
            latest,
            health_every,
            nice,
        } => {
            if !(1..=MAX_QUEUE).contains(&queue) {
                return Err(format!(
                    "--queue {queue}: expected 1 to {MAX_QUEUE} predictions held for Zenoh"
                ));
            }
            let settings = ForwardSettings {
                prefix: transport::resolve_prefix(shared_memory.prefix.as_deref()),
                model: shared_memory.model,
                zenoh,
                queue,
                latest,
                health_every: positive_seconds("health-every", health_every)?,
                nice,
            };
            let outcome = forward(&settings);
            transport::leave_prefix("bridge", &settings.prefix);
            let health = outcome.map_err(|e| e.to_string())?;
            common::status!(
                "bridge: forwarded {} of {} predictions ({} dropped: Zenoh could not keep up); {} of {} monitor readings ({} dropped, {} overwritten before the bridge took them); {} links closed for a stalled subscriber",
                health.forwarded,
                health.received,
                health.dropped,
                health.samples_forwarded,
                health.samples_received + health.samples_overwritten,
                health.samples_dropped,
                health.samples_overwritten,
                crate::stalls::closed()
            );
            Ok(())
        }
        Command::Receive { zenoh, out, silence } => {
            let settings = ReceiveSettings {
                zenoh,
                out,
                silence_timeout: silence.timeout()?,
            };
            receive(&settings).map(|_| ()).map_err(|e| e.to_string())
        }
        Command::Republish {
            zenoh,
            shared_memory,
            readers,
            silence,
        } => {
            transport::PREDICTION_TOPIC.check_readers(readers)?;
            let settings = RepublishSettings {
                prefix: transport::resolve_prefix(shared_memory.prefix.as_deref()),
                model: shared_memory.model,
                zenoh,
                readers,
                silence_timeout: silence.timeout()?,
            };
            let outcome = republish(&settings);
            transport::leave_prefix("bridge", &settings.prefix);
            common::status!("bridge: {}", outcome.map_err(|e| e.to_string())?.line());
            Ok(())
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
