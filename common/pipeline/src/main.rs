//! `pipeline`: see `pipeline --help`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Args, Parser, Subcommand};
use common::transport;
use pipeline::config::PipelineConfig;
use pipeline::supervisor::{RunOutcome, run_pipeline};
use pipeline::{bench, probe};

/// Runs the terrain perception pipeline: publisher -> classifier -> recorder, over iceoryx2.
///
/// `pipeline publisher|classifier|recorder ARGS...` runs one process of the pipeline, exactly as
/// the binary of that name does: the launcher starts its processes that way.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Commands,
}

#[derive(Debug, Subcommand)]
enum Commands {
    /// A run from a TOML file and/or the options below.
    Run(RunArgs),
    /// The held-out synthetic walks in real time for 20 s with the shipped model.
    Demo(RunArgs),
    /// Latency and throughput of the pipeline against a bare iceoryx2 hop.
    Bench {
        #[arg(long, default_value = "models/haptr2-light.onnx")]
        model: PathBuf,
        /// The classifier's engine: auto, native or tract.
        #[arg(long, default_value_t)]
        engine: terrain_inference::EngineChoice,
        /// Seconds of the real-time run.
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
        #[arg(long, default_value_os_t = bench::default_out())]
        out: PathBuf,
    },
    /// One side of the bare iceoryx2 probe (used by `bench`).
    #[command(hide = true)]
    ProbeSend {
        #[arg(long)]
        prefix: String,
        #[arg(long)]
        rate: f64,
        #[arg(long)]
        count: u64,
    },
    #[command(hide = true)]
    ProbeReceive {
        #[arg(long)]
        prefix: String,
    },
}

/// Overrides on top of the TOML file (or the defaults).
#[derive(Debug, Args)]
struct RunArgs {
    /// A TOML file with `out`, `prefix`, and `[publisher]`, `[classifier]`, `[recorder]` tables.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    model: Option<PathBuf>,
    /// The classifier's engine: auto, native or tract.
    #[arg(long)]
    engine: Option<terrain_inference::EngineChoice>,
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    prefix: Option<String>,
    #[arg(long)]
    data: Option<PathBuf>,
    /// A BorealTC directory, replayed run by run (with --runs or --fold).
    #[arg(long)]
    borealtc: Option<PathBuf>,
    /// BorealTC runs by name (SNOW/03,ICE/10).
    #[arg(long, value_delimiter = ',')]
    runs: Vec<String>,
    /// BorealTC: the test runs of this fold of `terrain cv`'s recording-disjoint protocol.
    #[arg(long)]
    fold: Option<usize>,
    /// BorealTC: the folds of that protocol (default 5).
    #[arg(long)]
    folds: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    /// train, validation, test, or all.
    #[arg(long)]
    split: Option<String>,
    /// Seconds of stream time.
    #[arg(long)]
    duration: Option<f64>,
    /// Synthetic: at most this many walks per terrain.
    #[arg(long)]
    walks_per_terrain: Option<usize>,
    /// Synthetic: each walk cut to at most this many seconds.
    #[arg(long)]
    walk_seconds: Option<f64>,
    #[arg(long)]
    speed: Option<f64>,
    #[arg(long)]
    max: bool,
    #[arg(long, value_name = "MODALITY=VALUE")]
    bias: Vec<String>,
    #[arg(long, value_name = "MODALITY=VALUE")]
    load: Vec<String>,
    #[arg(long, value_name = "MODALITY=RANGE")]
    noise: Vec<String>,
    #[arg(long)]
    spin: bool,
}

impl RunArgs {
    fn into_config(self, base: PipelineConfig) -> Result<PipelineConfig, String> {
        let mut config = match &self.config {
            Some(path) => PipelineConfig::from_file(path)?,
            None => base,
        };
        let p = &mut config.publisher;
        if let Some(model) = self.model {
            config.classifier.model = model;
        }
        if let Some(engine) = self.engine {
            config.classifier.engine = engine;
        }
        if let Some(out) = self.out {
            config.out = out;
        }
        config.prefix = self.prefix.or(config.prefix);
        p.data = self.data.or(p.data.take());
        p.borealtc = self.borealtc.or(p.borealtc.take());
        if !self.runs.is_empty() {
            p.runs = self.runs;
        }
        p.fold = self.fold.or(p.fold);
        p.folds = self.folds.or(p.folds);
        p.seed = self.seed.unwrap_or(p.seed);
        match self.split.as_deref() {
            Some("all") => p.split = None,
            Some(split) => p.split = Some(split.to_owned()),
            None => {}
        }
        p.duration = self.duration.or(p.duration);
        p.walks_per_terrain = self.walks_per_terrain.or(p.walks_per_terrain);
        p.walk_seconds = self.walk_seconds.or(p.walk_seconds);
        p.speed = self.speed.unwrap_or(p.speed);
        p.max |= self.max;
        p.bias.extend(self.bias);
        p.load.extend(self.load);
        p.noise.extend(self.noise);
        config.classifier.spin |= self.spin;
        if !config.classifier.model.is_file() {
            return Err(format!(
                "model {}: no such file (run from the repository root, or give --model)",
                config.classifier.model.display()
            ));
        }
        Ok(config)
    }
}

fn print_outcome(outcome: &RunOutcome) {
    let markdown = std::fs::read_to_string(outcome.out.join("report.md")).unwrap_or_default();
    println!("{markdown}");
    eprintln!(
        "pipeline: {}{} predictions in {:.1} s; removed {} shared-memory files of prefix {:?}; report: {}",
        if outcome.interrupted {
            "stopped early; "
        } else {
            ""
        },
        outcome.report.predictions_received,
        outcome.streaming.as_secs_f64(),
        outcome.files_removed,
        outcome.prefix,
        outcome.out.join("report.md").display()
    );
}

fn launch(config: PipelineConfig) -> Result<(), String> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .map_err(|e| format!("cannot handle Ctrl-C: {e}"))?;
    let outcome = run_pipeline(&config, &stop).map_err(|e| e.to_string())?;
    print_outcome(&outcome);
    Ok(())
}

fn main() -> ExitCode {
    let mut args = std::env::args_os();
    let role = args.nth(1);
    match role.as_ref().and_then(|r| r.to_str()) {
        Some("publisher") => return publisher::cli::main(std::iter::once("publisher".into()).chain(args)),
        Some("classifier") => return classifier::cli::main(std::iter::once("classifier".into()).chain(args)),
        Some("recorder") => return recorder::cli::main(std::iter::once("recorder".into()).chain(args)),
        _ => {}
    }
    transport::quiet_iceoryx2_log();
    let result = match Cli::parse().command {
        Commands::Run(args) => args.into_config(PipelineConfig::default()).and_then(launch),
        Commands::Demo(args) => args.into_config(PipelineConfig::demo()).and_then(launch),
        Commands::Bench {
            model,
            engine,
            seconds,
            out,
        } => bench::bench(&model, engine, seconds, &out).map(|report| {
            println!("{}", report.to_markdown());
        }),
        Commands::ProbeSend { prefix, rate, count } => probe::send(&prefix, rate, count),
        Commands::ProbeReceive { prefix } => probe::receive(&prefix).map(|summary| {
            println!("{}", serde_json::to_string(&summary).expect("plain numbers"));
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("pipeline: error: {message}");
            ExitCode::FAILURE
        }
    }
}
