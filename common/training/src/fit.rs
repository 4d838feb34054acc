//! `terrain train`: a network trained or a classical model fitted on a data set, its model file
//! written with its card and record, and the test split evaluated once through the file.

use std::error::Error;
use std::path::{Path, PathBuf};

use common::metrics::{ClassificationReport, ConfusionMatrix, markdown_table};
use common::model::ModelMetadata;
use serde::Serialize;
use terrain_data::dataset_files::{LoadedDataset, load_dataset};
use terrain_inference::TerrainModel;

use crate::classical::{ClassicalFit, ClassicalSpec, classical_metadata, fit_classical};
use crate::data_digest::data_digest;
use crate::evaluation::evaluate;
use crate::model_args::ModelArgs;
use crate::network::{Architecture, NetworkConfig};
use crate::onnx_export::{export_network, network_metadata};
use crate::train::{EpochRecord, Progress, TrainConfig, train_network};

type CommandResult = Result<(), Box<dyn Error>>;

/// Everything `terrain train` is asked.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub spec: ModelArgs,
    /// A directory written by `terrain synth`, or synthetic:SEED.
    #[arg(long)]
    pub data: String,
    /// The model file to write (ONNX for networks, safetensors for classical models).
    #[arg(long)]
    pub out: PathBuf,
    /// Where checkpoints go (default: OUT with the extension .checkpoint).
    #[arg(long)]
    pub checkpoint_dir: Option<PathBuf>,
    /// Continue from the checkpoint in the checkpoint directory.
    #[arg(long)]
    pub resume: bool,
    /// The command line, for the model card (set by the binary, not an option).
    #[arg(skip)]
    pub command_line: String,
    /// Runs side by side (`terrain cv --jobs`): a line per epoch starting with this label,
    /// instead of a progress bar (not an option).
    #[arg(skip)]
    pub progress_label: Option<String>,
}

/// The training record written next to the model (`.json`).
#[derive(Debug, Serialize)]
struct TrainingRecord<'a> {
    command: &'a str,
    data: &'a str,
    /// What `data` gave ([`data_digest`]).
    data_digest: String,
    train: &'a TrainConfig,
    metadata: &'a ModelMetadata,
    best_epoch: usize,
    epochs_run: usize,
    steps: usize,
    training_seconds: f64,
    history: &'a [EpochRecord],
    test: &'a ClassificationReport,
}

pub fn train(args: &TrainArgs) -> CommandResult {
    let data = load_dataset(&args.data)?;
    fit_and_test(args, &data).map(|_| ())
}

/// What [`fit_and_test`] gives: the test split's confusion matrix, and for a network its
/// per-epoch history (empty for a classical model, which has no epochs).
#[derive(Debug)]
pub struct Fitted {
    pub test: ConfusionMatrix,
    pub history: Vec<EpochRecord>,
}

/// Trains or fits `args.spec` on `data` (chosen on its validation split), writes the model file,
/// its record and card to `args.out`, and returns the test split's confusion matrix, evaluated
/// once through the written file.
pub fn fit_and_test(args: &TrainArgs, data: &LoadedDataset) -> Result<Fitted, Box<dyn Error>> {
    args.spec.augmentation.validate()?;
    match (args.spec.architecture(), args.spec.classical_spec()) {
        (Some(architecture), _) => train_network_model(args, data, architecture),
        (None, Some(_)) if args.spec.augmentation.is_active() => Err(format!(
            "--aug-* options perturb a network's training batches; {:?} is fitted once on the \
             training windows as they are",
            args.spec.kind
        )
        .into()),
        (None, Some(spec)) => fit_classical_model(args, data, spec),
        (None, None) => unreachable!("every model kind is a network or a classical model"),
    }
}

/// The JSON record written next to a classical model.
#[derive(Debug, Serialize)]
struct FitRecord<'a> {
    command: &'a str,
    data: &'a str,
    /// What `data` gave ([`data_digest`]).
    data_digest: String,
    fit: &'a ClassicalFit,
    metadata: &'a ModelMetadata,
    test: &'a ClassificationReport,
}

fn fit_classical_model(
    args: &TrainArgs,
    data: &LoadedDataset,
    spec: ClassicalSpec,
) -> Result<Fitted, Box<dyn Error>> {
    let info = &data.dataset.info;
    let (model, fit) = fit_classical(spec, data, true)?;
    let metadata = classical_metadata(&model, spec, info, data);
    write_model_file(&args.out, &terrain_classical::write_model(&model, &metadata))?;
    let model = TerrainModel::load(&args.out, 1)?;
    let matrix = evaluate(&model, &data.dataset.test)?;
    let test = ClassificationReport::new(&info.class_names, &matrix);
    println!(
        "\nfitted {} in {:.0} s{}; test split:\n",
        metadata.display_name(),
        fit.seconds,
        fit.penalty
            .map(|p| format!(" (ridge penalty {p:.3e} chosen by leave-one-out)"))
            .unwrap_or_default()
    );
    print!("{}", test.to_markdown());
    let record = FitRecord {
        command: &args.command_line,
        data: &args.data,
        data_digest: data_digest(data),
        fit: &fit,
        metadata: &metadata,
        test: &test,
    };
    let mut card = format!(
        "# {name}\n\n`{file}`: {model} ({variant}), {values} stored values, fitted on {dataset} in {seconds:.0} s.\n\n\
         ## How it was made\n\n```sh\n{command}\n```\n\n",
        name = metadata.display_name(),
        file = args
            .out
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default(),
        model = metadata.model,
        variant = metadata.variant,
        values = metadata.parameters,
        dataset = metadata.dataset,
        seconds = fit.seconds,
        command = args.command_line,
    );
    if let Some(penalty) = fit.penalty {
        card.push_str(&format!(
            "{} features; ridge penalty {penalty:.3e}, chosen on the training split by leave-one-out \
             over logspace(-3, 3, 10).\n\n",
            fit.features.unwrap_or(0)
        ));
    }
    card.push_str("## Test split (evaluated once, through the classifier's runtime)\n\n");
    card.push_str(&test.to_markdown());
    write_record_and_card(&args.out, &record, &card)?;
    Ok(Fitted {
        test: matrix,
        history: Vec::new(),
    })
}

/// Writes the record (`.json`) and the model card (`.md`) beside the model file.
fn write_record_and_card(model: &Path, record: &impl Serialize, card: &str) -> CommandResult {
    let json_path = model.with_extension("json");
    std::fs::write(&json_path, serde_json::to_string_pretty(record)?)?;
    let card_path = model.with_extension("md");
    std::fs::write(&card_path, card)?;
    println!(
        "\nwrote {}, {} and {}",
        model.display(),
        card_path.display(),
        json_path.display()
    );
    Ok(())
}

fn write_model_file(path: &Path, bytes: &[u8]) -> CommandResult {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    std::fs::write(path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

fn train_network_model(
    args: &TrainArgs,
    data: &LoadedDataset,
    architecture: Architecture,
) -> Result<Fitted, Box<dyn Error>> {
    let info = &data.dataset.info;
    let spec = &args.spec;
    let config = NetworkConfig::for_data(architecture, spec.variant, !spec.no_mal, info);
    let train_config = TrainConfig {
        epochs: spec.epochs,
        batch_size: spec.batch_size,
        learning_rate: spec.learning_rate,
        patience: spec.patience,
        seed: spec.seed,
        augmentation: spec.augmentation.clone(),
        ..TrainConfig::default()
    };
    let checkpoints = args
        .checkpoint_dir
        .clone()
        .unwrap_or_else(|| args.out.with_extension("checkpoint"));
    let progress = match &args.progress_label {
        Some(label) => Progress::Lines(label),
        None => Progress::Bar,
    };
    let outcome = train_network(
        &config,
        data,
        &train_config,
        Some(&checkpoints),
        args.resume,
        progress,
    )?;
    let metadata = network_metadata(&config, &outcome.model, info, &data.normalisation);
    write_model_file(&args.out, &export_network(&outcome.model, &metadata))?;

    // The test split, once, for the model chosen on validation, through the exported file.
    let model = TerrainModel::load(&args.out, 1)?;
    let matrix = evaluate(&model, &data.dataset.test)?;
    let test = ClassificationReport::new(&info.class_names, &matrix);
    let best = &outcome.history[outcome.best_epoch.min(outcome.history.len() - 1)];
    println!(
        "\n{}chosen epoch {} of {} (validation Acc {:.1} %), {:.0} s of training; test split:\n",
        args.progress_label
            .as_ref()
            .map(|l| format!("{l}: "))
            .unwrap_or_default(),
        outcome.best_epoch,
        outcome.history.len(),
        100.0 * best.validation_accuracy,
        outcome.seconds
    );
    print!("{}", test.to_markdown());

    let record = TrainingRecord {
        command: &args.command_line,
        data: &args.data,
        data_digest: data_digest(data),
        train: &train_config,
        metadata: &metadata,
        best_epoch: outcome.best_epoch,
        epochs_run: outcome.history.len(),
        steps: outcome.steps,
        training_seconds: outcome.seconds,
        history: &outcome.history,
        test: &test,
    };
    write_record_and_card(&args.out, &record, &model_card(&record, &args.out))?;
    Ok(Fitted {
        test: matrix,
        history: outcome.history,
    })
}

fn model_card(record: &TrainingRecord<'_>, onnx: &Path) -> String {
    let m = record.metadata;
    let file = onnx
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut card = format!(
        "# {name}\n\n`{file}`: {model} ({variant}, {mal} the Modality Attention Layer), {params} trainable \
         parameters, trained on {dataset}.\n\n",
        name = m.display_name(),
        model = m.model,
        variant = m.variant,
        mal = if m.modality_attention { "with" } else { "without" },
        params = m.parameters,
        dataset = m.dataset,
    );
    card.push_str(&format!(
        "## How it was made\n\n```sh\n{}\n```\n\n{} epochs run ({} optimiser steps at batch {}), \
         the model of epoch {} chosen on the validation split; {:.0} s of training on one thread \
         (AdamW, lr {} with cosine annealing, weight decay {}, class-weighted cross-entropy, seed {}; \
         training batches perturbed: {}).\n\n",
        record.command,
        record.epochs_run,
        record.steps,
        record.train.batch_size,
        record.best_epoch,
        record.training_seconds,
        record.train.learning_rate,
        record.train.weight_decay,
        record.train.seed,
        record.train.augmentation.describe()
    ));
    card.push_str("## Test split (evaluated once, through tract)\n\n");
    card.push_str(&record.test.to_markdown());
    card.push_str(
        "\n## Interface\n\nInput `windows`: float32 `[batch, length, channels]`, raw sensor values (the graph \
         applies the training normalisation). Outputs `probabilities` and `logits` `[batch, classes]`, and \
         with the MAL `modality_weights` `[batch, length, modalities]`. The file's metadata \
         (`terrain.model_metadata`) lists the classes, channels, modalities, window and normalisation.\n\n",
    );
    let rows: Vec<Vec<String>> = record
        .history
        .iter()
        .map(|e| {
            vec![
                e.epoch.to_string(),
                format!("{:.4}", e.train_loss),
                format!("{:.1} %", 100.0 * e.validation_accuracy),
                format!("{:.1} %", 100.0 * e.validation_acc_min),
                format!("{:.2e}", e.learning_rate),
                format!("{:.0}", e.seconds),
            ]
        })
        .collect();
    card.push_str("## Training history\n\n");
    card.push_str(&markdown_table(
        &["epoch", "train loss", "val Acc", "val Acc_min", "lr", "s"],
        &rows,
    ));
    card
}
