//! `terrain`: the offline tool. Parses arguments and hands over to the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use terrain_training::fit::{self, TrainArgs};
use terrain_training::haptr2::Variant;
use terrain_training::model_args::ModelKind;
use terrain_training::{evaluation, params, synth};

#[derive(Parser)]
#[command(
    name = "terrain",
    version,
    about = "Synthetic data sets, training of HAPTR2 and its baselines, ONNX and classical model files, offline evaluation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Write the synthetic data set of a seed (npz windows, labels, groups, and a JSON manifest).
    Synth {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Print a model's trainable parameter count (the last line of the output).
    Params {
        #[arg(long, value_enum, default_value_t = ModelKind::Haptr2)]
        model: ModelKind,
        #[arg(long, value_enum, default_value_t = Variant::Light)]
        variant: Variant,
        /// Without the Modality Attention Layer.
        #[arg(long)]
        no_mal: bool,
        /// Data shape: PUTany (160 x 6, 8 classes) or QCAT (662 x 22, 6 classes).
        #[arg(long, value_enum, default_value_t = params::Shape::Putany)]
        shape: params::Shape,
    },
    /// Train a model, choose it on validation, export it to ONNX with a model card beside it.
    Train(TrainArgs),
    /// Benchmark a model file: single-window latency on native, tract and onnxruntime (one
    /// thread each, interleaved rounds), and the burn training step of its architecture.
    Bench(terrain_training::bench::BenchArgs),
    /// Evaluate several model files on a data set's test split and time them on single
    /// windows; a JSON and Markdown table beside the paper's figures.
    Table {
        /// Model files (ONNX or classical), in the order of the table's rows.
        #[arg(required = true)]
        models: Vec<PathBuf>,
        /// A directory written by `terrain synth`, or synthetic:SEED.
        #[arg(long)]
        data: String,
        /// Single-window inferences to time per model.
        #[arg(long, default_value_t = 1000)]
        inferences: usize,
        /// Where table.json and table.md go.
        #[arg(long)]
        out: PathBuf,
    },
    /// Cross-validate a model on a published data set (BorealTC): trained and chosen per fold,
    /// tested once, pooled; report.json and report.md beside the published results.
    Cv(terrain_training::cv::CvArgs),
    /// The HAPTR2 paper's tables and figures on one data set: every method trained (or reused),
    /// tested, run live through the pipeline, HAPTR2 with and without MAL swept through the
    /// paper's perturbations; report.json, report.md and PNG figures.
    Paper(terrain_training::paper::PaperArgs),
    /// Turn an ONNX network exported elsewhere (the HAPTR2 authors' `HAPTR_ModAtt` through
    /// torch.onnx.export) into a model file the classifier runs: a TOML mapping file names its
    /// inputs' channels, the normalisation, its outputs, classes, window and windowing.
    Import {
        /// The exported ONNX file.
        #[arg(long)]
        onnx: PathBuf,
        /// The mapping file (TOML; see docs/terrain-tool.md).
        #[arg(long)]
        mapping: PathBuf,
        /// The model file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Evaluate a model file (ONNX or classical) on a data set's test split.
    Eval {
        #[arg(long)]
        model: PathBuf,
        /// Engine for a network file: auto, native or tract.
        #[arg(long, default_value_t)]
        engine: terrain_inference::EngineChoice,
        /// A directory written by `terrain synth`, or synthetic:SEED.
        #[arg(long)]
        data: String,
        /// Also write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// The command as the user would type it, whatever path the binary was started from.
fn command_line() -> String {
    std::iter::once("terrain".to_owned())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ")
}

fn main() -> ExitCode {
    common::panic::abort_on_panic();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Synth { seed, out } => synth::synth(seed, &out),
        Command::Params {
            model,
            variant,
            no_mal,
            shape,
        } => params::params(model, variant, !no_mal, shape),
        Command::Train(mut args) => {
            args.command_line = command_line();
            fit::train(&args)
        }
        Command::Cv(mut args) => {
            args.command_line = command_line();
            terrain_training::cv::cv(&args)
        }
        Command::Paper(mut args) => {
            args.command_line = command_line();
            terrain_training::paper::paper(&args)
        }
        Command::Table {
            models,
            data,
            inferences,
            out,
        } => terrain_training::table::table(&models, &data, inferences, &out),
        Command::Eval {
            model,
            engine,
            data,
            json,
        } => evaluation::eval(&model, engine, &data, json.as_deref()),
        Command::Bench(args) => terrain_training::bench::bench(&args),
        Command::Import { onnx, mapping, out } => {
            terrain_training::onnx_import::import(&onnx, &mapping, &out)
                .map(|model| {
                    let fallback = model
                        .fallback()
                        .map(|why| format!(" (not native: {why})"))
                        .unwrap_or_default();
                    println!(
                        "wrote {}: {}, {} classes, [batch, {}, {}] windows, {} engine{fallback}",
                        out.display(),
                        model.metadata().display_name(),
                        model.metadata().class_count(),
                        model.metadata().window_length,
                        model.metadata().channel_count(),
                        model.engine()
                    );
                })
                .map_err(Into::into)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err}");
            ExitCode::FAILURE
        }
    }
}
