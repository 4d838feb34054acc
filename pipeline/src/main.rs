//! `pipeline`: see `pipeline --help`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use common::transport;
use pipeline::config::{PipelineConfig, RunArgs};
use pipeline::soak::SoakSettings;
use pipeline::stress::StressSettings;
use pipeline::supervisor::{RunOutcome, run_pipeline};
use pipeline::watch::{WatchSettings, watch};
use pipeline::{bench, load, probe};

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
        /// Seconds of the real-time run (of each load's, with --load).
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
        #[arg(long, default_value_os_t = bench::default_out())]
        out: PathBuf,
        /// Instead of the benchmark, one real-time run per load: STREAMS (whole robots of four
        /// feet, up to 64) x HZ, such as 16x400 (repeatable).
        #[arg(long, value_name = "STREAMSxHZ")]
        load: Vec<load::Load>,
    },
    /// A kill storm: runs with one process (or the launcher) SIGKILLed at a random moment
    /// each, and what each left checked; prints a table and `survived N/N`.
    Stress {
        #[arg(long, default_value_t = 10)]
        kills: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Seconds of replay per run.
        #[arg(long, default_value_t = 8.0)]
        duration: f64,
        /// Replay speed (times real time).
        #[arg(long, default_value_t = 4.0)]
        speed: f64,
        #[arg(long, default_value = "runs/stress")]
        out: PathBuf,
    },
    /// A long run at real time (the held-out walks looped, every reading recorded): nothing
    /// lost, each process's memory flat after the first minute, the last minutes' latency as
    /// the first's.
    Soak {
        /// Seconds of stream.
        #[arg(long, default_value_t = 3600.0)]
        duration: f64,
        /// Replay speed (times real time).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Seconds between two readings of each process's resident memory.
        #[arg(long, default_value_t = 5.0)]
        every: f64,
        /// Seconds of stream at the start and at the end whose latencies are compared.
        #[arg(long, default_value_t = 600.0)]
        window: f64,
        #[arg(long, default_value = "runs/soak")]
        out: PathBuf,
    },
    /// Prints a running pipeline's predictions as JSON lines, as an outside reader: from the
    /// lossy terrain/predictions/live, which never holds the classifier up (a paused watcher
    /// only misses predictions, and counts them), or with --declared as a declared reader of
    /// terrain/predictions (`pipeline run --prediction-readers 1`). Stops on Ctrl-C.
    Watch {
        /// iceoryx2 prefix of the run (default: $TERRAIN_IOX2_PREFIX, else iceoryx2's).
        #[arg(long)]
        prefix: Option<String>,
        /// The classifier's model file: names the classes.
        #[arg(long, default_value = "models/haptr2-light.onnx")]
        model: PathBuf,
        /// Read the lossless terrain/predictions as a reader the run declared and waits for.
        #[arg(long)]
        declared: bool,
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

fn print_outcome(outcome: &RunOutcome) {
    let markdown = std::fs::read_to_string(outcome.out.join("report.md")).unwrap_or_default();
    println!("{markdown}");
    let files = if outcome.clients_attached.is_empty() {
        format!("removed {} shared-memory files", outcome.files_removed)
    } else {
        format!(
            "kept the shared-memory files for the outside clients still attached ({})",
            transport::describe_peers(&outcome.clients_attached)
        )
    };
    eprintln!(
        "pipeline: {}{} predictions in {:.1} s; {files} of prefix {:?}; report: {}",
        if outcome.interrupted {
            "stopped early; "
        } else {
            ""
        },
        outcome.report.predictions_received,
        outcome.streaming.as_secs_f64(),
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
    // A run the user stopped reports what came; any other incomplete run failed.
    if !outcome.report.complete && !outcome.interrupted {
        return Err(format!(
            "the report is incomplete: {}",
            outcome.report.incomplete.join("; ")
        ));
    }
    Ok(())
}

/// The storm fails (exit status 1) unless every round survived.
fn stress(settings: &StressSettings) -> Result<(), String> {
    let rounds = pipeline::stress::stress(settings)?;
    let failed = rounds.iter().filter(|r| !r.survived()).count();
    if failed > 0 {
        return Err(format!("{failed} of {} rounds did not survive", rounds.len()));
    }
    Ok(())
}

/// The soak fails (exit status 1) unless every target was met.
fn soak(settings: &SoakSettings) -> Result<(), String> {
    let report = pipeline::soak::soak(settings)?;
    println!("{}", report.to_markdown());
    if !report.targets_met() {
        return Err(format!(
            "a target was not met (see {})",
            settings.out.join("soak.md").display()
        ));
    }
    Ok(())
}

fn main() -> ExitCode {
    common::panic::abort_on_panic();
    let mut args = std::env::args_os();
    let role = args.nth(1);
    match role.as_ref().and_then(|r| r.to_str()) {
        Some("publisher") => return publisher::cli::main(std::iter::once("publisher".into()).chain(args)),
        Some("classifier") => return classifier::cli::main(std::iter::once("classifier".into()).chain(args)),
        Some("recorder") => return recorder::cli::main(std::iter::once("recorder".into()).chain(args)),
        _ => {}
    }
    transport::quiet_iceoryx2_log();
    let matches = Cli::command().get_matches();
    let command = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli.command,
        Err(e) => e.exit(),
    };
    // The subcommand's matches tell which options were given on the command line.
    let given = |name| matches.subcommand_matches(name).cloned().unwrap_or_default();
    let result = match command {
        Commands::Run(args) => args
            .into_config(PipelineConfig::default(), &given("run"))
            .and_then(launch),
        Commands::Demo(args) => args
            .into_config(PipelineConfig::demo(), &given("demo"))
            .and_then(launch),
        Commands::Bench {
            model,
            engine,
            seconds,
            out,
            load,
        } if !load.is_empty() => load::load_test(&model, engine, &load, seconds, &out).map(|report| {
            println!("{}", report.to_markdown());
        }),
        Commands::Bench {
            model,
            engine,
            seconds,
            out,
            ..
        } => bench::bench(&model, engine, seconds, &out).map(|report| {
            println!("{}", report.to_markdown());
        }),
        Commands::Stress {
            kills,
            seed,
            duration,
            speed,
            out,
        } => stress(&StressSettings {
            kills,
            seed,
            duration_s: duration,
            speed,
            out,
        }),
        Commands::Soak {
            duration,
            speed,
            every,
            window,
            out,
        } => Duration::try_from_secs_f64(every)
            .ok()
            .filter(|e| !e.is_zero())
            .ok_or_else(|| format!("--every {every}: expected a positive number of seconds"))
            .and_then(|sample_every| {
                soak(&SoakSettings {
                    duration_s: duration,
                    speed,
                    sample_every,
                    window_s: window,
                    out,
                })
            }),
        Commands::Watch {
            prefix,
            model,
            declared,
        } => {
            transport::handle_termination_requests();
            let settings = WatchSettings {
                prefix: transport::resolve_prefix(prefix.as_deref()),
                model,
                declared,
            };
            let watched = watch(&settings, &mut std::io::stdout().lock());
            transport::leave_prefix("watch", &settings.prefix);
            watched.map(|summary| {
                eprintln!(
                    "watch: {} predictions taken, {} missed, {} ends of stream",
                    summary.taken, summary.missed, summary.ends
                );
            })
        }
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
