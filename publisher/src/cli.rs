//! The `publisher` command line, apart from `main` so that the launcher can run the same
//! process from its own executable (`pipeline publisher ...`).

use std::ffi::OsString;
use std::process::ExitCode;
use std::time::Duration;

use crate::options::ReplayOptions;
use crate::perturbation::{Perturbation, PerturbationSpecs};
use crate::replay::{Pacing, ReplaySettings, replay};
use crate::source::{
    BorealTcRuns, McapReadings, NetFtSensor, NetFtSettings, QcatTrials, RunSelection, SampleSource,
    SourceError, StitchedWindows, SyntheticSelection, SyntheticSource,
};
use clap::Parser;
use common::error::positive_seconds;
use common::messages::EndReason;
use common::transport;
use terrain_data::published::putany::read_putany;

/// Replays a four-foot F/T stream into iceoryx2 shared memory for the classifier.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    replay: ReplayOptions,
    /// iceoryx2 prefix of the run (default: $TERRAIN_IOX2_PREFIX, else iceoryx2's).
    #[arg(long)]
    prefix: Option<String>,
    /// Also every Nth reading of each stream to "terrain/samples/monitor", a lossy service
    /// that a monitor (the bridge) reads without ever holding up the replay.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    monitor_every: Option<u64>,
    /// Readers to wait for before streaming.
    #[arg(long, default_value_t = 1)]
    readers: usize,
    /// Give up if no reader came within this many seconds (default: wait until stopped).
    #[arg(long)]
    reader_timeout: Option<f64>,
    /// Give up when a reader has taken nothing for this many seconds.
    #[arg(long, default_value_t = 2.0)]
    stalled_reader_timeout: f64,
    /// Show a progress bar (default: when stderr is a terminal).
    #[arg(long)]
    progress: bool,
}

/// The one source `options` name (`validate` refused several, and --split all with a data set).
fn open_source(options: &ReplayOptions) -> Result<Box<dyn SampleSource>, SourceError> {
    let split = || {
        options
            .split
            .split()
            .ok_or_else(|| SourceError::Empty("--split all: a data set replays one split".into()))
    };
    let (streams, gap) = (options.streams, options.gap);
    Ok(if let Some(address) = &options.netft {
        let silence = positive_seconds("netft-silence", options.netft_silence).map_err(SourceError::Empty)?;
        Box::new(NetFtSensor::connect(&NetFtSettings {
            address: address.clone(),
            counts_per_force: options.netft_counts_per_force,
            counts_per_torque: options.netft_counts_per_torque,
            rate_hz: options.netft_rate,
            silence,
        })?)
    } else if let Some(path) = &options.mcap {
        Box::new(McapReadings::open(path, options.allow_truncated)?)
    } else if let Some(dir) = &options.data {
        Box::new(StitchedWindows::open(dir, split()?, streams, gap)?)
    } else if let Some(path) = &options.putany {
        Box::new(StitchedWindows::new(
            path,
            read_putany(path)?,
            split()?,
            streams,
            gap,
        )?)
    } else if let Some(dir) = &options.borealtc {
        // `validate` asked for one of --fold and --runs.
        let selection = match options.fold {
            Some(fold) => RunSelection::Fold {
                fold,
                folds: options.folds,
            },
            None => RunSelection::Named(options.runs.clone()),
        };
        Box::new(BorealTcRuns::open(dir, &selection)?)
    } else if let Some(dir) = &options.qcat {
        Box::new(QcatTrials::open(dir, &options.runs)?)
    } else {
        let selection = SyntheticSelection {
            split: options.split.split(),
            walks_per_terrain: options.walks_per_terrain,
            walk_seconds: options.walk_seconds,
            duration_s: options.duration,
            looped: options.r#loop,
            robots: options.robots,
            sample_rate_hz: options.rate,
        };
        Box::new(SyntheticSource::new(options.seed, selection)?)
    })
}

fn run(args: Args) -> Result<(), String> {
    transport::quiet_iceoryx2_log();
    let options = &args.replay;
    options.validate()?;
    let mut source = open_source(options).map_err(|e| e.to_string())?;
    let specs = PerturbationSpecs {
        bias: options.bias.clone(),
        load: options.load.clone(),
        noise: options.noise.clone(),
    };
    let perturbation = if specs.is_empty() {
        None
    } else {
        let stats = source.training_stats().map_err(|e| e.to_string())?;
        Some(Perturbation::new(
            &specs,
            &source.modalities(),
            stats,
            options.seed,
        )?)
    };
    let settings = ReplaySettings {
        prefix: transport::resolve_prefix(args.prefix.as_deref()),
        pacing: if options.max {
            Pacing::Max
        } else {
            Pacing::Speed(options.speed)
        },
        readers: args.readers,
        reader_timeout: args
            .reader_timeout
            .map(|t| positive_seconds("reader-timeout", t))
            .transpose()?,
        stalled_reader_timeout: positive_seconds("stalled-reader-timeout", args.stalled_reader_timeout)?,
        duration_s: options.duration,
        monitor_every: args.monitor_every,
        progress: args.progress || std::io::IsTerminal::is_terminal(&std::io::stderr()),
    };
    let summary = replay(source.as_mut(), perturbation, &settings).map_err(|e| e.to_string());
    transport::leave_prefix("publisher", &settings.prefix);
    let summary = summary?;
    let seconds = summary.elapsed.as_secs_f64();
    // A tenth of a second behind is scheduling noise; more is a reader that cannot keep up.
    if summary.max_behind > Duration::from_millis(100) {
        common::status!(
            "publisher: fell up to {:.2} s behind its pace: the classifier could not keep up, and back-pressure slowed the replay (nothing was dropped)",
            summary.max_behind.as_secs_f64()
        );
    }
    if summary.samples_unheard > 0 {
        common::status!(
            "publisher: warning: {} of the readings were sent while no classifier was connected",
            summary.samples_unheard
        );
    }
    let ended = match summary.end_reason {
        EndReason::SourceEnd | EndReason::Duration => "",
        EndReason::Stopped => "stopped by a termination request; ",
        EndReason::CutShort => "the source was cut short (--allow-truncated): the report is incomplete; ",
        EndReason::SourceFailed => "the source failed; ",
    };
    common::status!(
        "publisher: {ended}sent {} readings ({} ticks) and {} contacts in {seconds:.2} s ({:.0} readings/s)",
        summary.samples_sent,
        summary.ticks,
        summary.contacts_announced,
        summary.samples_sent as f64 / seconds.max(1e-9)
    );
    Ok(())
}

/// Parses `args` (the first is the program name) and runs the process.
pub fn main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    transport::handle_termination_requests();
    match run(Args::parse_from(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            common::status!("publisher: error: {message}");
            ExitCode::FAILURE
        }
    }
}
