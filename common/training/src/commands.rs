//! What each `terrain` subcommand does; `main.rs` only parses the arguments.

use std::error::Error;
use std::path::{Path, PathBuf};

use burn::prelude::Device;
use common::dataset::{DatasetInfo, WindowSet};
use common::metrics::{ClassificationReport, ConfusionMatrix, markdown_table};
use common::model::ModelMetadata;
use common::synthetic::{SyntheticConfig, synthetic_dataset};
use serde::Serialize;
use terrain_inference::{EngineChoice, TerrainModel};

use rayon::prelude::*;
use terrain_classical::Band;

use crate::augment::Augmentation;
use crate::classical::{ClassicalFit, ClassicalSpec, classical_metadata, fit_classical};
use crate::data_digest::data_digest;
use crate::haptr2::{Haptr2Config, Variant};
use crate::network::{Architecture, NetworkConfig};
use crate::onnx_export::{export_network, network_metadata};
use crate::train::{EpochRecord, TrainConfig, train_network};
use common::dataset_files::{LoadedDataset, load_dataset, write_dataset};

type CommandResult = Result<(), Box<dyn Error>>;

/// The architectures the tool trains or fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelKind {
    Haptr2,
    /// HAPTR (v1): learned positional embedding, no MAL, no BatchNorm head.
    Haptr,
    /// Temporal convolutional network (Light / Base / Large as in SPEC 4.3).
    Tcn,
    /// Convolutional residual blocks and two bidirectional GRU layers (one size).
    CnnRnn,
    /// k-nearest neighbours under multivariate DTW (a classical model file).
    DtwKnn,
    /// ROCKET, every kernel on every channel, with a ridge head (a classical model file).
    Rocket,
    /// MiniRocket, multivariate, with a ridge head (a classical model file).
    Minirocket,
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
    if model != ModelKind::Haptr2 {
        return Err(format!(
            "{model:?} has no fixed parameter count: its size depends on the training data (fit one and read `parameters` in its metadata)"
        )
        .into());
    }
    let (window_length, channels, modalities, classes) = match shape {
        Shape::Putany => (160, 6, vec![0..3, 3..6], 8),
        Shape::Qcat => (662, 22, vec![0..12, 12..22], 6),
    };
    let config = Haptr2Config {
        version: crate::haptr2::HaptrVersion::V2,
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

/// Which model to make and how: what `terrain train` and `terrain cv` share.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    #[arg(long = "model", value_enum, default_value_t = ModelKind::Haptr2)]
    pub kind: ModelKind,
    #[arg(long, value_enum, default_value_t = Variant::Light)]
    pub variant: Variant,
    /// Without the Modality Attention Layer.
    #[arg(long)]
    pub no_mal: bool,
    /// DTW-KNN: neighbours that vote.
    #[arg(long, default_value_t = 3)]
    pub k: usize,
    /// DTW-KNN: Sakoe-Chiba band radius in samples (default: the full window, as the paper).
    #[arg(long)]
    pub band: Option<usize>,
    /// ROCKET: random kernels, each applied to every channel.
    #[arg(long, default_value_t = 10_000)]
    pub kernels: usize,
    /// MiniRocket: features (rounded down to a multiple of 84).
    #[arg(long, default_value_t = 10_000)]
    pub features: usize,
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
    /// How the networks' training batches are perturbed.
    #[command(flatten)]
    pub augmentation: Augmentation,
}

impl Default for ModelArgs {
    /// The command line's defaults, from the one place that declares them.
    fn default() -> Self {
        #[derive(clap::Parser)]
        struct Defaults {
            #[command(flatten)]
            spec: ModelArgs,
        }
        <Defaults as clap::Parser>::parse_from(["terrain"]).spec
    }
}

impl ModelArgs {
    /// The model file's extension: ONNX for networks, safetensors for classical models.
    pub fn file_extension(&self) -> &'static str {
        match self.classical_spec() {
            Some(_) => "safetensors",
            None => "onnx",
        }
    }

    pub fn classical_spec(&self) -> Option<ClassicalSpec> {
        match self.kind {
            ModelKind::Haptr2 | ModelKind::Haptr | ModelKind::Tcn | ModelKind::CnnRnn => None,
            ModelKind::DtwKnn => Some(ClassicalSpec::DtwKnn {
                k: self.k,
                band: self.band.map_or(Band::Full, |radius| Band::SakoeChiba { radius }),
            }),
            ModelKind::Rocket => Some(ClassicalSpec::Rocket {
                kernels: self.kernels,
                seed: self.seed,
            }),
            ModelKind::Minirocket => Some(ClassicalSpec::MiniRocket {
                features: self.features,
                seed: self.seed,
            }),
        }
    }

    fn architecture(&self) -> Option<Architecture> {
        match self.kind {
            ModelKind::Haptr2 => Some(Architecture::Haptr2),
            ModelKind::Haptr => Some(Architecture::HaptrV1),
            ModelKind::Tcn => Some(Architecture::Tcn),
            ModelKind::CnnRnn => Some(Architecture::CnnRnn),
            ModelKind::DtwKnn | ModelKind::Rocket | ModelKind::Minirocket => None,
        }
    }
}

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
    let outcome = train_network(
        &config,
        data,
        &train_config,
        Some(&checkpoints),
        args.resume,
        true,
    )?;
    let metadata = network_metadata(&config, &outcome.model, info, &data.normalisation);
    write_model_file(&args.out, &export_network(&outcome.model, &metadata))?;

    // The test split, once, for the model chosen on validation, through the exported file.
    let model = TerrainModel::load(&args.out, 1)?;
    let matrix = evaluate(&model, &data.dataset.test)?;
    let test = ClassificationReport::new(&info.class_names, &matrix);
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

/// Classifies every window of `set` through the model file, one window per call (the
/// windows shared out over rayon's threads).
pub fn evaluate(model: &TerrainModel, set: &WindowSet) -> Result<ConfusionMatrix, Box<dyn Error>> {
    let predicted: Vec<usize> = (0..set.len())
        .into_par_iter()
        .map(|i| {
            let window = set.window(i);
            model
                .infer(window.as_slice().expect("contiguous windows"))
                .map(|inference| inference.classes[0])
        })
        .collect::<Result<_, _>>()?;
    let mut matrix = ConfusionMatrix::new(model.metadata().class_count());
    for (&label, &class) in set.labels.iter().zip(&predicted) {
        matrix.record(usize::from(label), class)?;
    }
    Ok(matrix)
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

pub fn eval(model_path: &Path, engine: EngineChoice, data: &str, json: Option<&Path>) -> CommandResult {
    let model = TerrainModel::load_with(model_path, 1, engine)?;
    if let Some(reason) = model.fallback() {
        eprintln!("running tract, not the native engine: {reason}");
    }
    let loaded = load_dataset(data)?;
    check_fit(&model, &loaded.dataset.info, data)?;
    let report = ClassificationReport::new(
        &loaded.dataset.info.class_names,
        &evaluate(&model, &loaded.dataset.test)?,
    );
    println!(
        "{} ({} engine) on the test split of {}:\n",
        model.metadata().display_name(),
        model.engine(),
        loaded.dataset.info.name
    );
    print!("{}", report.to_markdown());
    if let Some(path) = json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}

/// Single-window inference latency on this thread, in nanoseconds: `inferences` calls on the
/// windows of `set` in turn, after 100 untimed calls that warm caches and scratch buffers.
pub fn time_inference(
    model: &TerrainModel,
    set: &WindowSet,
    inferences: usize,
) -> Result<hdrhistogram::Histogram<u64>, Box<dyn Error>> {
    let mut latency = common::metrics::latency_histogram();
    for i in 0..inferences + 100 {
        let window = set.window(i % set.len());
        let input = window.as_slice().expect("contiguous windows");
        let started = std::time::Instant::now();
        let inference = model.infer(input)?;
        let elapsed = started.elapsed();
        std::hint::black_box(inference);
        if i >= 100 {
            latency.saturating_record(elapsed.as_nanos() as u64);
        }
    }
    Ok(latency)
}

/// Windows of a synthetic campaign no model was trained on (seed 99), for benchmarks.
pub fn benchmark_windows() -> Result<LoadedDataset, Box<dyn Error>> {
    let mut config = SyntheticConfig::with_seed(99);
    config.walks_per_terrain = [3; 8];
    config.walk_duration_s = (8.0, 10.0);
    Ok(LoadedDataset::from_dataset(synthetic_dataset(&config)?.dataset))
}
