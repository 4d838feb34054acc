//! Training: AdamW with a cosine learning-rate schedule, class-weighted cross-entropy, model
//! selection and early stopping on the validation split only, resumable checkpoints.
//!
//! Reproducible for a given thread count: the initial weights come from burn's generator seeded
//! with the run's seed, the dropout masks and the perturbations from that seed and the optimiser
//! step, the batch order from a seeded ChaCha stream. Nothing depends on what other threads
//! train at the same time, and a resumed run draws the batches, perturbations and masks the
//! uninterrupted one would have.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};
use std::time::Instant;

use burn::module::Module;
use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::store::ModuleRecord;
use common::dataset::{ChannelStats, WindowSet};
use common::metrics::ConfusionMatrix;
use indicatif::{ProgressBar, ProgressStyle};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::augment::Augmentation;
use crate::dropout::seed_dropout_step;
use crate::network::{Network, NetworkConfig};
use terrain_data::dataset_files::LoadedDataset;

/// How to train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub epochs: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub weight_decay: f32,
    /// Stop after this many epochs without a better validation accuracy.
    pub patience: usize,
    pub seed: u64,
    /// The perturbations of the training batches (none for checkpoints written before it).
    #[serde(default)]
    pub augmentation: Augmentation,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 40,
            batch_size: 64,
            learning_rate: 1e-3,
            weight_decay: 1e-2,
            patience: 10,
            seed: 0,
            augmentation: Augmentation::default(),
        }
    }
}

/// One epoch's record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    pub epoch: usize,
    pub train_loss: f64,
    pub validation_accuracy: f64,
    pub validation_acc_min: f64,
    pub learning_rate: f64,
    pub seconds: f64,
}

/// What a training run leaves.
#[derive(Debug)]
pub struct TrainOutcome {
    /// The model of the best validation epoch, in eval mode.
    pub model: Network,
    pub best_epoch: usize,
    pub history: Vec<EpochRecord>,
    pub steps: usize,
    pub seconds: f64,
}

/// Why training stopped early or could not run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    #[error("the data set's {what} ({found}) does not match the model's ({expected})")]
    Shape {
        what: &'static str,
        found: usize,
        expected: usize,
    },
    #[error("the training split is empty")]
    NoData,
}

/// The resumable state written after every epoch.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointState {
    config: NetworkConfig,
    train: TrainConfig,
    next_epoch: usize,
    best_epoch: usize,
    best_accuracy: f64,
    history: Vec<EpochRecord>,
    steps: usize,
}

/// Windows z-scored once, flattened, for fast batch assembly.
struct Prepared {
    values: Vec<f32>,
    labels: Vec<u16>,
    per_window: usize,
    channels: usize,
    /// Training mean over training standard deviation, per channel (for [`Augmentation`]).
    z_mean: Vec<f32>,
}

/// How the training batches are perturbed: the recipe, the data set's modalities and the run's
/// seed; the optimiser step picks the draws.
struct Perturb<'a> {
    recipe: &'a Augmentation,
    modalities: &'a [common::dataset::Modality],
    seed: u64,
    step: usize,
}

impl Prepared {
    fn new(set: &WindowSet, stats: &ChannelStats) -> Self {
        let mut set = set.clone();
        stats.normalise(&mut set);
        let per_window = set.window_length() * set.channel_count();
        Self {
            values: set.windows.iter().copied().collect(),
            labels: set.labels,
            per_window,
            channels: stats.mean.len(),
            z_mean: stats.mean.iter().zip(&stats.std).map(|(m, s)| m / s).collect(),
        }
    }

    fn batch(
        &self,
        indices: &[usize],
        shape: [usize; 2],
        device: &Device,
        perturb: Option<&Perturb<'_>>,
    ) -> (Tensor<3>, Tensor<1, Int>) {
        let mut values = Vec::with_capacity(indices.len() * self.per_window);
        for (k, &i) in indices.iter().enumerate() {
            values.extend_from_slice(&self.values[i * self.per_window..(i + 1) * self.per_window]);
            if let Some(p) = perturb {
                let start = values.len() - self.per_window;
                // Draws keyed by (seed, step) and the place in the batch: every window its own.
                let seed = p
                    .seed
                    .wrapping_add((p.step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                p.recipe.apply(
                    &mut values[start..],
                    self.channels,
                    p.modalities,
                    &self.z_mean,
                    seed,
                    k as u64,
                );
            }
        }
        let labels: Vec<i64> = indices.iter().map(|&i| i64::from(self.labels[i])).collect();
        (
            Tensor::from_data(
                TensorData::new(values, [indices.len(), shape[0], shape[1]]),
                device,
            ),
            Tensor::from_data(TensorData::new(labels, [indices.len()]), device),
        )
    }
}

/// Inverse-frequency class weights, `n / (classes * n_c)` (1 for a balanced set); a class with
/// no training windows gets 1 (it is never a target, and burn requires positive weights).
pub fn class_weights(labels: &[u16], classes: usize) -> Vec<f32> {
    let mut counts = vec![0usize; classes];
    for &l in labels {
        counts[usize::from(l)] += 1;
    }
    counts
        .iter()
        .map(|&c| {
            if c == 0 {
                1.0
            } else {
                labels.len() as f32 / (classes as f32 * c as f32)
            }
        })
        .collect()
}

/// Classifies a whole set in eval mode, in batches.
pub fn confusion(
    model: &Network,
    set: &WindowSet,
    stats: &ChannelStats,
    classes: usize,
    device: &Device,
) -> ConfusionMatrix {
    let prepared = Prepared::new(set, stats);
    let shape = [set.window_length(), set.channel_count()];
    let mut matrix = ConfusionMatrix::new(classes);
    let indices: Vec<usize> = (0..set.len()).collect();
    for chunk in indices.chunks(256) {
        let (x, _) = prepared.batch(chunk, shape, device, None);
        let predicted: Vec<i64> = model
            .forward(x)
            .logits
            .argmax(1)
            .into_data()
            .convert::<i64>()
            .try_to_vec()
            .expect("int predictions");
        for (&i, &p) in chunk.iter().zip(&predicted) {
            matrix
                .record(usize::from(set.labels[i]), p as usize)
                .expect("classes of the set");
        }
    }
    matrix
}

/// How a training run shows its progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress<'a> {
    /// Nothing (tests, benchmarks).
    Hidden,
    /// A progress bar on a terminal, else a line per epoch.
    Bar,
    /// A line per epoch starting with this label, and no bar: runs side by side share the
    /// terminal.
    Lines(&'a str),
}

/// Trains `config` on `data`; writes a checkpoint after every epoch into `checkpoint_dir` and,
/// with `resume`, continues from the checkpoint found there.
pub fn train_network(
    config: &NetworkConfig,
    data: &LoadedDataset,
    train: &TrainConfig,
    checkpoint_dir: Option<&Path>,
    resume: bool,
    progress: Progress<'_>,
) -> Result<TrainOutcome, TrainError> {
    let d = &data.dataset;
    let (window_length, channels, classes) = config.shape();
    for (what, found, expected) in [
        ("window length", d.info.window_length, window_length),
        ("channel count", d.info.channel_count(), channels),
        ("class count", d.info.class_count(), classes),
    ] {
        if found != expected {
            return Err(TrainError::Shape {
                what,
                found,
                expected,
            });
        }
    }
    if d.train.is_empty() {
        return Err(TrainError::NoData);
    }
    let device = Device::flex().autodiff();
    let mut model = seeded_init(config, &device, train.seed);
    let mut optimizer = AdamWConfig::new().with_weight_decay(train.weight_decay).init();
    let loss_fn = CrossEntropyLossConfig::new()
        .with_weights(Some(class_weights(&d.train.labels, classes)))
        .init(&device);

    let train_set = Prepared::new(&d.train, &data.normalisation);
    let shape = [window_length, channels];
    let steps_per_epoch = d.train.len().div_ceil(train.batch_size);
    let total_steps = steps_per_epoch * train.epochs;

    let mut state = CheckpointState {
        config: config.clone(),
        train: train.clone(),
        next_epoch: 0,
        best_epoch: 0,
        best_accuracy: f64::NEG_INFINITY,
        history: Vec::new(),
        steps: 0,
    };
    let mut best = model.valid();
    if resume && let Some(dir) = checkpoint_dir {
        (model, optimizer, best, state) = load_checkpoint(dir, model, optimizer, config, train, &device)?;
    }

    let bar = if progress == Progress::Bar {
        ProgressBar::new(total_steps as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(state.steps as u64);
    let started = Instant::now();
    let mut order: Vec<usize> = (0..d.train.len()).collect();
    for epoch in state.next_epoch..train.epochs {
        if epoch - state.best_epoch > train.patience && epoch > 0 {
            break;
        }
        let epoch_started = Instant::now();
        // A fresh, seeded permutation per epoch: resuming at an epoch replays its order.
        shuffle(
            &mut order,
            train.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let mut loss_sum = 0.0;
        let mut lr = 0.0;
        for batch in order.chunks(train.batch_size) {
            lr = cosine_lr(train.learning_rate, state.steps, total_steps);
            let perturb = Perturb {
                recipe: &train.augmentation,
                modalities: &d.info.modalities,
                seed: train.seed,
                step: state.steps,
            };
            seed_dropout_step(train.seed, state.steps as u64);
            let loss;
            (model, loss) = train_step(
                model,
                &mut optimizer,
                &loss_fn,
                &train_set,
                batch,
                shape,
                lr,
                &device,
                train.augmentation.is_active().then_some(&perturb),
            );
            loss_sum += loss * batch.len() as f64;
            state.steps += 1;
            bar.inc(1);
        }
        let eval_model = model.valid();
        let matrix = confusion(
            &eval_model,
            &d.validation,
            &data.normalisation,
            classes,
            &Device::flex(),
        );
        let accuracy = matrix.accuracy().unwrap_or(0.0);
        let record = EpochRecord {
            epoch,
            train_loss: loss_sum / d.train.len() as f64,
            validation_accuracy: accuracy,
            validation_acc_min: matrix.acc_min().map_or(0.0, |(_, r)| r),
            learning_rate: lr,
            seconds: epoch_started.elapsed().as_secs_f64(),
        };
        if accuracy > state.best_accuracy {
            state.best_accuracy = accuracy;
            state.best_epoch = epoch;
            best = eval_model;
        }
        // Early stopping ends the run by epoch best + patience at the latest.
        let last = (train.epochs - 1).min(state.best_epoch + train.patience);
        let mean_seconds = (state.history.iter().map(|e| e.seconds).sum::<f64>() + record.seconds)
            / (state.history.len() + 1) as f64;
        let status = format!(
            "epoch {epoch}: loss {:.3}, val acc {:.1} % (best {:.1} % at {}), {:.0} s; at most {} more ({:.0} min)",
            record.train_loss,
            100.0 * accuracy,
            100.0 * state.best_accuracy,
            state.best_epoch,
            record.seconds,
            last.saturating_sub(epoch),
            mean_seconds * last.saturating_sub(epoch) as f64 / 60.0
        );
        match progress {
            // Without a terminal the bar draws nothing; a line per epoch keeps logs informative.
            Progress::Bar if !std::io::stderr().is_terminal() => eprintln!("{status}"),
            Progress::Lines(label) => eprintln!("{label} {status}"),
            _ => {}
        }
        bar.set_message(status);
        state.history.push(record);
        state.next_epoch = epoch + 1;
        if let Some(dir) = checkpoint_dir {
            save_checkpoint(dir, &model, &optimizer, &best, &state)?;
        }
    }
    bar.finish();
    Ok(TrainOutcome {
        model: best,
        best_epoch: state.best_epoch,
        history: state.history,
        steps: state.steps,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// `config`'s initial weights for `seed`. burn's generator is one for the whole process, so
/// seeding it and drawing the weights hold a lock: networks set up at once on several threads
/// (folds trained in parallel) each get their own seed's weights. burn draws a parameter when
/// it is first read, so every one is read under the lock.
fn seeded_init(config: &NetworkConfig, device: &Device, seed: u64) -> Network {
    static GENERATOR: Mutex<()> = Mutex::new(());
    let _held = GENERATOR.lock().unwrap_or_else(PoisonError::into_inner);
    device.seed(seed);
    let model = config.init(device);
    model.visit(&mut DrawWeights);
    model
}

/// Reads every float parameter, which draws the ones still lazy.
struct DrawWeights;

impl burn::module::ModuleVisitor for DrawWeights {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// One optimiser step on the windows `batch` of `set`; returns the updated model and the loss.
#[allow(clippy::too_many_arguments)]
fn train_step(
    model: Network,
    optimizer: &mut burn::optim::ModuleOptimizer,
    loss_fn: &burn::nn::loss::CrossEntropyLoss,
    set: &Prepared,
    batch: &[usize],
    shape: [usize; 2],
    lr: f64,
    device: &Device,
    perturb: Option<&Perturb<'_>>,
) -> (Network, f64) {
    let (x, y) = set.batch(batch, shape, device, perturb);
    let loss = loss_fn.forward(model.forward(x).logits, y);
    let value = f64::from(loss.clone().into_scalar::<f32>());
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    (optimizer.step(lr, model, grads), value)
}

/// A network training step by step on the training split of a data set, each step timed
/// (benchmarks): the same step as [`train_network`] (AdamW at a fixed learning rate of 1e-3), batches
/// taken in order. The device is seeded, so the steps are the same from run to run.
pub struct TimedSteps {
    model: Option<Network>,
    optimizer: burn::optim::ModuleOptimizer,
    loss_fn: burn::nn::loss::CrossEntropyLoss,
    set: Prepared,
    shape: [usize; 2],
    batch_size: usize,
    windows: usize,
    step: usize,
    device: Device,
}

impl TimedSteps {
    pub fn new(config: &NetworkConfig, data: &LoadedDataset, batch_size: usize) -> Self {
        let device = Device::flex().autodiff();
        let (window_length, channels, _) = config.shape();
        Self {
            model: Some(seeded_init(config, &device, 0)),
            optimizer: AdamWConfig::new().init(),
            loss_fn: CrossEntropyLossConfig::new().init(&device),
            set: Prepared::new(&data.dataset.train, &data.normalisation),
            shape: [window_length, channels],
            batch_size,
            windows: data.dataset.train.len(),
            step: 0,
            device,
        }
    }

    /// Runs `n` steps on the calling thread (and the rayon pool it is in); nanoseconds of each.
    pub fn run(&mut self, n: usize) -> Vec<u64> {
        (0..n)
            .map(|_| {
                let batch: Vec<usize> = (0..self.batch_size)
                    .map(|i| (self.step * self.batch_size + i) % self.windows)
                    .collect();
                seed_dropout_step(0, self.step as u64);
                self.step += 1;
                let model = self.model.take().expect("a model between steps");
                let started = Instant::now();
                let (model, _) = train_step(
                    model,
                    &mut self.optimizer,
                    &self.loss_fn,
                    &self.set,
                    &batch,
                    self.shape,
                    1e-3,
                    &self.device,
                    None,
                );
                let elapsed = started.elapsed().as_nanos() as u64;
                self.model = Some(model);
                elapsed
            })
            .collect()
    }
}

/// Cosine annealing from `initial` to 0 over `total` steps (PyTorch's `CosineAnnealingLR`),
/// as a closed form of the step index so that a resumed run continues on the same curve.
pub fn cosine_lr(initial: f64, step: usize, total: usize) -> f64 {
    let progress = step as f64 / total.max(1) as f64;
    initial * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
}

fn shuffle(items: &mut [usize], seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for i in (1..items.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        items.swap(i, j);
    }
}

const MODEL_FILE: &str = "model.bpk";
const OPTIMIZER_FILE: &str = "optimizer.bpk";
const BEST_FILE: &str = "best.bpk";
const STATE_FILE: &str = "state.json";

fn save_checkpoint(
    dir: &Path,
    model: &Network,
    optimizer: &burn::optim::ModuleOptimizer,
    best: &Network,
    state: &CheckpointState,
) -> Result<(), TrainError> {
    let fail = |path: &Path, e: &dyn std::fmt::Display| TrainError::Checkpoint {
        path: path.to_owned(),
        reason: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(dir, &e))?;
    let path = dir.join(MODEL_FILE);
    model
        .clone()
        .into_record()
        .save(&path)
        .map_err(|e| fail(&path, &e))?;
    let path = dir.join(BEST_FILE);
    best.clone()
        .into_record()
        .save(&path)
        .map_err(|e| fail(&path, &e))?;
    let path = dir.join(OPTIMIZER_FILE);
    optimizer.save(&path).map_err(|e| fail(&path, &e))?;
    // The state last: it names an epoch only once that epoch's files are complete.
    let path = dir.join(STATE_FILE);
    std::fs::write(
        &path,
        serde_json::to_string_pretty(state).expect("state serialises"),
    )
    .map_err(|e| fail(&path, &e))
}

type Resumed = (Network, burn::optim::ModuleOptimizer, Network, CheckpointState);

fn load_checkpoint(
    dir: &Path,
    model: Network,
    optimizer: burn::optim::ModuleOptimizer,
    config: &NetworkConfig,
    train: &TrainConfig,
    device: &Device,
) -> Result<Resumed, TrainError> {
    let fail = |path: &Path, reason: String| TrainError::Checkpoint {
        path: path.to_owned(),
        reason,
    };
    let path = dir.join(STATE_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| fail(&path, format!("{e} (nothing to resume)")))?;
    let state: CheckpointState = serde_json::from_str(&text).map_err(|e| fail(&path, e.to_string()))?;
    if &state.config != config || &state.train != train {
        return Err(fail(
            &path,
            format!(
                "written for {:?} / {:?}, resumed with other settings {:?} / {:?}",
                state.config, state.train, config, train
            ),
        ));
    }
    let record = |name: &str| {
        let path = dir.join(name);
        ModuleRecord::load(&path).map_err(|e| fail(&path, e.to_string()))
    };
    let model = model.load_record(record(MODEL_FILE)?);
    let best = config.init(device).load_record(record(BEST_FILE)?).valid();
    let path = dir.join(OPTIMIZER_FILE);
    let optimizer = optimizer.load(&path).map_err(|e| fail(&path, e.to_string()))?;
    Ok((model, optimizer, best, state))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_weights_balance_the_classes() {
        assert_eq!(class_weights(&[0, 0, 0, 1], 2), vec![4.0 / 6.0, 2.0]);
        assert_eq!(class_weights(&[0, 1], 3), vec![2.0 / 3.0, 2.0 / 3.0, 1.0]);
    }

    #[test]
    fn cosine_schedule_runs_from_initial_to_zero() {
        assert_eq!(cosine_lr(1e-3, 0, 100), 1e-3);
        assert!((cosine_lr(1e-3, 50, 100) - 5e-4).abs() < 1e-12);
        assert!(cosine_lr(1e-3, 100, 100).abs() < 1e-12);
    }
}
