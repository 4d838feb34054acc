//! What each `terrain` subcommand does; `main.rs` only parses the arguments.

use std::error::Error;
use std::path::{Path, PathBuf};

use burn::prelude::Device;
use common::dataset::{DatasetInfo, WindowSet};
use common::metrics::{ClassificationReport, ConfusionMatrix, markdown_table};
use common::model::ModelMetadata;
use common::synthetic::{SyntheticConfig, synthetic_dataset};
use serde::Serialize;
use terrain_inference::TerrainModel;

use crate::haptr2::{Haptr2Config, Variant};
use crate::onnx_export::{export_haptr2, haptr2_metadata};
use crate::train::{EpochRecord, TrainConfig, train_haptr2};
use common::dataset_files::{LoadedDataset, load_dataset, write_dataset};

type CommandResult = Result<(), Box<dyn Error>>;

/// The architectures the tool trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelKind {
    Haptr2,
}

/// Reference data shapes for `terrain params`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Shape {
    /// 160 x 6 (force 0-2, torque 3-5), 8 classes.
    Putany,
    /// 662 x 22 (forces 0-11, IMU 12-21), 6 classes.
    Qcat,
}

pub fn synth(seed: u64, out: &Path) -> CommandResult {
    let windows = synthetic_dataset(&SyntheticConfig::with_seed(seed))?;
    let data = LoadedDataset::from_dataset(windows.dataset);
    write_dataset(&data, out)?;
    let d = &data.dataset;
    println!(
        "wrote {}: {} walks, windows train / validation / test = {} / {} / {} of {} x {}",
        out.display(),
        windows.walks.len(),
        d.train.len(),
        d.validation.len(),
        d.test.len(),
        d.info.window_length,
        d.info.channel_count()
    );
    Ok(())
}

pub fn params(model: ModelKind, variant: Variant, modality_attention: bool, shape: Shape) -> CommandResult {
    let ModelKind::Haptr2 = model;
    let (window_length, channels, modalities, classes) = match shape {
        Shape::Putany => (160, 6, vec![0..3, 3..6], 8),
        Shape::Qcat => (662, 22, vec![0..12, 12..22], 6),
    };
    let config = Haptr2Config {
        variant,
        modality_attention,
        window_length,
        channels,
        modalities,
        classes,
    };
    let count = config.init(&Device::flex()).parameter_count();
    println!(
        "haptr2 {} {} MAL, {window_length} x {channels} input, {classes} classes",
        variant.name(),
        if modality_attention { "with" } else { "without" }
    );
    println!("{count}");
    Ok(())
}

/// Everything `terrain train` is asked.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    #[arg(long, value_enum, default_value_t = ModelKind::Haptr2)]
    pub model: ModelKind,
    #[arg(long, value_enum, default_value_t = Variant::Light)]
    pub variant: Variant,
    /// Without the Modality Attention Layer.
    #[arg(long)]
    pub no_mal: bool,
    /// A directory written by `terrain synth`, or synthetic:SEED.
    #[arg(long)]
    pub data: String,
    /// The ONNX file to write.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 40)]
    pub epochs: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub learning_rate: f64,
    /// Stop after this many epochs without a better validation accuracy.
    #[arg(long, default_value_t = 10)]
    pub patience: usize,
    /// Where checkpoints go (default: OUT with the extension .checkpoint).
    #[arg(long)]
    pub checkpoint_dir: Option<PathBuf>,
    /// Continue from the checkpoint in the checkpoint directory.
    #[arg(long)]
    pub resume: bool,
    /// The command line, for the model card (set by the binary, not an option).
    #[arg(skip)]
    pub command_line: String,
}

/// The training record written next to the model (`.json`).
#[derive(Debug, Serialize)]
struct TrainingRecord<'a> {
    command: &'a str,
    data: &'a str,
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
    let ModelKind::Haptr2 = args.model;
    let data = load_dataset(&args.data)?;
    let info = &data.dataset.info;
    let config = Haptr2Config::for_data(args.variant, !args.no_mal, info);
    let train_config = TrainConfig {
        epochs: args.epochs,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        patience: args.patience,
        seed: args.seed,
        ..TrainConfig::default()
    };
    let checkpoints = args
        .checkpoint_dir
        .clone()
        .unwrap_or_else(|| args.out.with_extension("checkpoint"));
    let outcome = train_haptr2(
        &config,
        &data,
        &train_config,
        Some(&checkpoints),
        args.resume,
        true,
    )?;
    let metadata = haptr2_metadata(&config, &outcome.model, info, &data.normalisation);
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    std::fs::write(&args.out, export_haptr2(&outcome.model, &metadata))
        .map_err(|e| format!("cannot write {}: {e}", args.out.display()))?;

    // The test split, once, for the model chosen on validation, through the exported file.
    let model = TerrainModel::load(&args.out, 1)?;
    let test = ClassificationReport::new(&info.class_names, &evaluate(&model, &data.dataset.test)?);
    let best = &outcome.history[outcome.best_epoch.min(outcome.history.len() - 1)];
    println!(
        "\nchosen epoch {} of {} (validation Acc {:.1} %), {:.0} s of training; test split:\n",
        outcome.best_epoch,
        outcome.history.len(),
        100.0 * best.validation_accuracy,
        outcome.seconds
    );
    print!("{}", test.to_markdown());

    let record = TrainingRecord {
        command: &args.command_line,
        data: &args.data,
        train: &train_config,
        metadata: &metadata,
        best_epoch: outcome.best_epoch,
        epochs_run: outcome.history.len(),
        steps: outcome.steps,
        training_seconds: outcome.seconds,
        history: &outcome.history,
        test: &test,
    };
    let json_path = args.out.with_extension("json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&record)?)?;
    let card_path = args.out.with_extension("md");
    std::fs::write(&card_path, model_card(&record, &args.out))?;
    println!(
        "\nwrote {}, {} and {}",
        args.out.display(),
        card_path.display(),
        json_path.display()
    );
    Ok(())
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
         (AdamW, lr {} with cosine annealing, weight decay {}, class-weighted cross-entropy, seed {}).\n\n",
        record.command,
        record.epochs_run,
        record.steps,
        record.train.batch_size,
        record.best_epoch,
        record.training_seconds,
        record.train.learning_rate,
        record.train.weight_decay,
        record.train.seed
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

/// Classifies every window of `set` through the model file, one window at a time.
pub fn evaluate(model: &TerrainModel, set: &WindowSet) -> Result<ConfusionMatrix, Box<dyn Error>> {
    let mut matrix = ConfusionMatrix::new(model.metadata().class_count());
    for (i, &label) in set.labels.iter().enumerate() {
        let window = set.window(i);
        let inference = model.infer(window.as_slice().expect("contiguous windows"))?;
        let predicted = argmax(&inference.probabilities);
        matrix.record(usize::from(label), predicted)?;
    }
    Ok(matrix)
}

fn argmax(values: &[f32]) -> usize {
    values
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i)
}

/// Checks that a model takes the data set's windows and names its classes.
pub fn check_fit(model: &TerrainModel, info: &DatasetInfo, data: &str) -> Result<(), String> {
    let m = model.metadata();
    let path = model.path().display();
    if m.window_length != info.window_length || m.channel_count() != info.channel_count() {
        return Err(format!(
            "{path} takes windows of {} x {}, the data set {data} has {} x {}",
            m.window_length,
            m.channel_count(),
            info.window_length,
            info.channel_count()
        ));
    }
    if m.class_names != info.class_names {
        return Err(format!(
            "{path} names the classes {:?}, the data set {data} has {:?}",
            m.class_names, info.class_names
        ));
    }
    Ok(())
}

pub fn eval(model_path: &Path, data: &str, json: Option<&Path>) -> CommandResult {
    let model = TerrainModel::load(model_path, 1)?;
    let loaded = load_dataset(data)?;
    check_fit(&model, &loaded.dataset.info, data)?;
    let report = ClassificationReport::new(
        &loaded.dataset.info.class_names,
        &evaluate(&model, &loaded.dataset.test)?,
    );
    println!(
        "{} on the test split of {}:\n",
        model.metadata().display_name(),
        loaded.dataset.info.name
    );
    print!("{}", report.to_markdown());
    if let Some(path) = json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}

/// `terrain bench`: tract single-window latency of a model file and the burn training step of
/// its architecture, measured in this one process on windows of a small synthetic campaign.
pub fn bench(model_path: &Path, inferences: usize, train_steps: usize, batch_size: usize) -> CommandResult {
    let model = TerrainModel::load(model_path, 1)?;
    let meta = model.metadata().clone();
    let mut config = SyntheticConfig::with_seed(99);
    config.walks_per_terrain = [3; 8];
    config.walk_duration_s = (8.0, 10.0);
    let data = LoadedDataset::from_dataset(synthetic_dataset(&config)?.dataset);
    check_fit(&model, &data.dataset.info, "synthetic (seed 99)")?;
    let windows = &data.dataset.train;

    let mut latency = common::metrics::latency_histogram();
    for i in 0..inferences + 100 {
        let window = windows.window(i % windows.len());
        let input = window.as_slice().expect("contiguous windows");
        let started = std::time::Instant::now();
        let inference = model.infer(input)?;
        let elapsed = started.elapsed();
        std::hint::black_box(inference);
        // The first 100 calls warm caches and tract's scratch buffers.
        if i >= 100 {
            latency.saturating_record(elapsed.as_nanos() as u64);
        }
    }
    let haptr2 = Haptr2Config::from_metadata(&meta).map_err(|e| format!("{}: {e}", model_path.display()))?;
    let steps = crate::train::time_training_steps(&haptr2, &data, batch_size, train_steps);
    let inference = common::metrics::LatencySummary::from_nanos(&latency);
    let training = common::metrics::LatencySummary::from_nanos(&steps);
    println!(
        "{} ({}), one thread:\n",
        meta.display_name(),
        model_path.display()
    );
    print!(
        "{}",
        common::metrics::LatencySummary::markdown(&[
            ("tract inference, 1 window", inference),
            (&format!("burn training step, batch {batch_size}"), training),
        ])
    );
    println!(
        "\ninference p50 {:.3} ms, p99 {:.3} ms; training step median {:.3} s",
        inference.p50 / 1e3,
        inference.p99 / 1e3,
        training.p50 / 1e6
    );
    Ok(())
}
