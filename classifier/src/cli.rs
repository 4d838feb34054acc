//! The `classifier` command line, apart from `main` so that the launcher can run the same
//! process from its own executable (`pipeline classifier ...`).

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::run::{ClassifierSettings, run};
use crate::windower::ContactThresholds;
use clap::Parser;
use common::placement::Placement;
use common::transport;

/// Names the terrain under each foot contact of the shared-memory stream with a model file.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// The model file (ONNX with terrain metadata, as `terrain train` writes).
    #[arg(long, default_value = "models/haptr2-light.onnx")]
    model: PathBuf,
    /// Engine for a network file: auto (native for HAPTR2 / HAPTR when it agrees with tract at
    /// load, else tract), native, or tract.
    #[arg(long, default_value_t)]
    engine: terrain_inference::EngineChoice,
    /// iceoryx2 prefix of the run (default: $TERRAIN_IOX2_PREFIX, else iceoryx2's).
    #[arg(long)]
    prefix: Option<String>,
    /// Normal force to enter stance, in the stream's units (N).
    #[arg(long, default_value_t = ContactThresholds::default().enter_threshold)]
    enter: f32,
    /// Normal force below which stance ends.
    #[arg(long, default_value_t = ContactThresholds::default().exit_threshold)]
    exit: f32,
    /// Normal force at which a touchdown begins (the window's first reading), just above the
    /// swing noise; at most --exit.
    #[arg(long, default_value_t = ContactThresholds::default().onset_threshold)]
    onset: f32,
    /// Readings the force must stay above / below a threshold to change state.
    #[arg(long, default_value_t = ContactThresholds::default().enter_dwell)]
    dwell: usize,
    /// Channel of the normal force (default: the model's channel named fz).
    #[arg(long)]
    normal_channel: Option<usize>,
    /// Poll instead of sleeping: lowest latency, one core fully busy.
    #[arg(long)]
    spin: bool,
    /// Seconds to poll for a window's last reading instead of sleeping until it comes: the
    /// inference then starts on a core that stayed awake (0: always sleep).
    #[arg(long, default_value_t = 0.005)]
    poll_before_close: f64,
    /// Readers of terrain/predictions to wait for before taking readings: the recorder and
    /// any declared reader (0: classify without one). Other readers take the lossy
    /// terrain/predictions/live, which is never waited for.
    #[arg(long, default_value_t = 1)]
    readers: usize,
    /// Give up on a reader of terrain/predictions that has taken nothing for this many seconds
    /// (then a dead one is removed and the classifier goes on; a live one is named and the
    /// classifier stops). Keep it below the publisher's (2 s), so that the
    /// publisher does not give up on the classifier meanwhile.
    #[arg(long, default_value_t = 0.5)]
    stalled_reader_timeout: f64,
    /// Run only on these CPUs (a list, `--cpu 1` or `--cpu 2,3`): an isolated core keeps
    /// other tasks, and their cache footprint, off the inference.
    #[arg(long, value_delimiter = ',', value_name = "CPU")]
    cpu: Vec<usize>,
    /// Schedule the classifier SCHED_FIFO at this priority (1 to 99), above every
    /// time-shared task: needs root, CAP_SYS_NICE or an rtprio limit (docs/latency.md).
    #[arg(long, value_name = "PRIORITY", value_parser = clap::value_parser!(u8).range(1..=common::placement::MAX_FIFO_PRIORITY as i64))]
    fifo_priority: Option<u8>,
    /// Lock every page of the process in RAM (mlockall): no page fault, no page-out, on a
    /// window's path. Needs CAP_IPC_LOCK or a memlock limit above the process's size.
    #[arg(long)]
    lock_memory: bool,
    /// Seconds between status lines (0: none).
    #[arg(long, default_value_t = 1.0)]
    status_every: f64,
}

/// Parses `args` (the first is the program name) and runs the process.
pub fn main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    transport::handle_termination_requests();
    transport::quiet_iceoryx2_log();
    let args = Args::parse_from(args);
    let seconds = |name: &str, s: f64| {
        Duration::try_from_secs_f64(s).map_err(|_| format!("--{name} {s}: expected a number of seconds >= 0"))
    };
    let settings = (|| -> Result<ClassifierSettings, String> {
        let status_every = seconds("status-every", args.status_every)?;
        transport::PREDICTION_TOPIC.check_readers(args.readers)?;
        Ok(ClassifierSettings {
            prefix: transport::resolve_prefix(args.prefix.as_deref()),
            model: args.model.clone(),
            engine: args.engine,
            thresholds: ContactThresholds {
                normal_channel: args.normal_channel,
                enter_threshold: args.enter,
                exit_threshold: args.exit,
                onset_threshold: args.onset,
                enter_dwell: args.dwell,
                exit_dwell: args.dwell,
            },
            spin: args.spin,
            poll_before_close: seconds("poll-before-close", args.poll_before_close)?,
            readers: args.readers,
            stalled_reader_timeout: seconds("stalled-reader-timeout", args.stalled_reader_timeout)?,
            status_every: (!status_every.is_zero()).then_some(status_every),
            placement: Placement {
                cpus: args.cpu.clone(),
                fifo_priority: args.fifo_priority,
                lock_memory: args.lock_memory,
            },
        })
    })();
    let result = settings.and_then(|s| {
        let outcome = run(&s).map_err(|e| e.to_string());
        transport::leave_prefix("classifier", &s.prefix);
        outcome
    });
    match result {
        Ok(summary) => {
            common::status!("{}", summary.to_markdown());
            // For the launcher: one machine-readable line on stdout.
            common::output!("summary {}", summary.to_json());
            ExitCode::SUCCESS
        }
        Err(message) => {
            common::status!("classifier: error: {message}");
            ExitCode::FAILURE
        }
    }
}
