//! The `publisher` command line, apart from `main` so that the launcher can run the same
//! process from its own executable (`pipeline publisher ...`).

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::perturbation::{Perturbation, PerturbationSpec, PerturbationSpecs};
use crate::replay::{Pacing, ReplaySettings, replay};
use crate::source::{
    BorealTcRuns, RunSelection, SampleSource, StitchedWindows, SyntheticSelection, SyntheticSource,
};
use clap::Parser;
use common::dataset::Split;
use common::transport;

/// Replays a four-foot F/T stream into iceoryx2 shared memory for the classifier.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// A data set directory written by `terrain synth` (its windows are stitched into streams
    /// with swing gaps); the built-in synthetic stream when absent.
    #[arg(long, conflicts_with = "borealtc")]
    data: Option<PathBuf>,
    /// A BorealTC directory: its runs replayed as 100 Hz IMU + wheel streams, one per run.
    #[arg(long)]
    borealtc: Option<PathBuf>,
    /// BorealTC: the runs to replay, by name (SNOW/03,ICE/10).
    #[arg(long, value_delimiter = ',', requires = "borealtc", conflicts_with = "fold")]
    runs: Vec<String>,
    /// BorealTC: replay the test runs of this fold of `terrain cv`'s recording-disjoint protocol.
    #[arg(long, requires = "borealtc")]
    fold: Option<usize>,
    /// BorealTC: the folds of that protocol.
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Seed of the synthetic stream.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Replay only the walks (synthetic) or windows (data set) of this split: train,
    /// validation or test. Synthetic default: every walk; data set default: test.
    #[arg(long, value_parser = parse_split)]
    split: Option<Split>,
    /// Stop after this many seconds of stream time.
    #[arg(long)]
    duration: Option<f64>,
    /// Synthetic: at most this many walks per terrain.
    #[arg(long)]
    walks_per_terrain: Option<usize>,
    /// Synthetic: cut each walk to at most this many seconds (a quick tour of the terrains).
    #[arg(long)]
    walk_seconds: Option<f64>,
    /// Replay speed relative to real time.
    #[arg(long, default_value_t = 1.0, conflicts_with = "max")]
    speed: f64,
    /// As fast as the readers take it, without losing a reading.
    #[arg(long)]
    max: bool,
    /// Add a constant bias to a modality, in training standard deviations (repeatable).
    #[arg(long, value_name = "MODALITY=VALUE")]
    bias: Vec<PerturbationSpec>,
    /// Add a load to a modality while the foot is truly in stance, in training standard
    /// deviations (repeatable): the paper's payload, which a sensor offset (`--bias`) is not.
    #[arg(long, value_name = "MODALITY=VALUE")]
    load: Vec<PerturbationSpec>,
    /// Add uniform noise in [-RANGE, RANGE] training standard deviations (repeatable).
    #[arg(long, value_name = "MODALITY=RANGE")]
    noise: Vec<PerturbationSpec>,
    /// Streams a data set's windows are dealt to.
    #[arg(long, default_value_t = 4)]
    streams: usize,
    /// Swing gap between stitched windows, in samples.
    #[arg(long, default_value_t = 80)]
    gap: usize,
    /// iceoryx2 prefix of the run (default: $TERRAIN_IOX2_PREFIX, else iceoryx2's).
    #[arg(long)]
    prefix: Option<String>,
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

fn parse_split(s: &str) -> Result<Split, String> {
    [Split::Train, Split::Validation, Split::Test]
        .into_iter()
        .find(|split| split.name() == s)
        .ok_or_else(|| format!("{s:?}: expected train, validation or test"))
}

fn positive_seconds(name: &str, value: f64) -> Result<Duration, String> {
    Duration::try_from_secs_f64(value)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| format!("--{name} {value}: expected a positive number of seconds"))
}

fn run(args: Args) -> Result<(), String> {
    transport::quiet_iceoryx2_log();
    if !(args.speed.is_finite() && args.speed > 0.0) {
        return Err(format!("--speed {}: expected a positive factor", args.speed));
    }
    if args.streams == 0 {
        return Err("--streams 0: expected at least one stream".into());
    }
    if let Some(d) = args.duration {
        positive_seconds("duration", d)?;
    }
    let mut source: Box<dyn SampleSource> = match (&args.data, &args.borealtc) {
        (Some(dir), _) => Box::new(
            StitchedWindows::open(dir, args.split.unwrap_or(Split::Test), args.streams, args.gap)
                .map_err(|e| e.to_string())?,
        ),
        (None, Some(dir)) => {
            let selection = match args.fold {
                Some(fold) => RunSelection::Fold {
                    fold,
                    folds: args.folds,
                },
                None if !args.runs.is_empty() => RunSelection::Named(args.runs.clone()),
                None => return Err("--borealtc needs --runs NAMES or --fold K: which runs to replay".into()),
            };
            Box::new(BorealTcRuns::open(dir, &selection).map_err(|e| e.to_string())?)
        }
        (None, None) => {
            let selection = SyntheticSelection {
                split: args.split,
                walks_per_terrain: args.walks_per_terrain,
                walk_seconds: args.walk_seconds,
                duration_s: args.duration,
            };
            Box::new(SyntheticSource::new(args.seed, selection).map_err(|e| e.to_string())?)
        }
    };
    let specs = PerturbationSpecs {
        bias: args.bias.clone(),
        load: args.load.clone(),
        noise: args.noise.clone(),
    };
    let perturbation = if specs.is_empty() {
        None
    } else {
        let stats = source.training_stats().map_err(|e| e.to_string())?;
        Some(Perturbation::new(&specs, &source.modalities(), stats, args.seed)?)
    };
    let settings = ReplaySettings {
        prefix: transport::resolve_prefix(args.prefix.as_deref()),
        pacing: if args.max {
            Pacing::Max
        } else {
            Pacing::Speed(args.speed)
        },
        readers: args.readers,
        reader_timeout: args
            .reader_timeout
            .map(|t| positive_seconds("reader-timeout", t))
            .transpose()?,
        stalled_reader_timeout: positive_seconds("stalled-reader-timeout", args.stalled_reader_timeout)?,
        progress: args.progress || std::io::IsTerminal::is_terminal(&std::io::stderr()),
    };
    let summary = replay(source.as_mut(), perturbation, &settings).map_err(|e| e.to_string())?;
    let seconds = summary.elapsed.as_secs_f64();
    eprintln!(
        "publisher: {}sent {} readings ({} ticks) and {} contacts in {seconds:.2} s ({:.0} readings/s)",
        if summary.interrupted { "interrupted; " } else { "" },
        summary.samples_sent,
        summary.ticks,
        summary.contacts_announced,
        summary.samples_sent as f64 / seconds.max(1e-9)
    );
    Ok(())
}

/// Parses `args` (the first is the program name) and runs the process.
pub fn main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    match run(Args::parse_from(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("publisher: error: {message}");
            ExitCode::FAILURE
        }
    }
}
