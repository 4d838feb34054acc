//! A terrain model file, loaded and run: the one facade the classifier and the offline
//! evaluation share, whatever the model is.
//!
//! A model file is either ONNX whose `metadata_props` carry a [`ModelMetadata`] (classes,
//! channels, window, normalisation), a network, or a classical model file
//! (`terrain_classical::file`, safetensors with the same metadata: DTW-KNN, ROCKET,
//! MiniRocket). The file's first bytes say which. Loading checks that the model takes what the
//! metadata declares, so a file that does not fit fails here, with its name, rather than at the
//! first window.
//!
//! A network runs on one of two engines ([`EngineChoice`]): tract, for every architecture, or
//! the [`native`] engine for HAPTR2 and HAPTR, several times faster and allocation-free per
//! call. The native engine is only used after the graph was recognised node by node and a few
//! windows gave tract's answers at load; otherwise `auto` falls back to tract and says why
//! ([`TerrainModel::fallback`]).
//!
//! ```
//! use std::path::Path;
//! use terrain_inference::TerrainModel;
//!
//! let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/haptr2-light.onnx");
//! // One window per call.
//! let model = TerrainModel::load(&shipped, 1)?;
//! let metadata = model.metadata();
//! assert_eq!((metadata.window_length, metadata.channel_count()), (160, 6));
//! // A raw window, row-major `length x channels` (the model file carries its normalisation).
//! let window: Vec<f32> = (0..model.input_len()).map(|i| (i % 7) as f32).collect();
//! let inference = model.infer(&window)?;
//! assert_eq!(inference.probabilities.len(), metadata.class_count());
//! println!("{}", metadata.class_names[inference.classes[0]]);
//! // The Modality Attention Layer's weight of force and torque at each reading.
//! assert_eq!(inference.modality_weights.map(|w| w.len()), Some(160 * 2));
//! // A window of the wrong size is refused, naming the file and the shape expected.
//! assert!(model.infer(&window[1..]).is_err());
//! # Ok::<(), terrain_inference::ModelError>(())
//! ```

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod engine;
pub mod native;
mod tract_network;

use std::path::{Path, PathBuf};

use common::messages::ModelId;
use common::model::ModelMetadata;
use sha2::{Digest, Sha256};
use terrain_classical::ClassicalModel;
use terrain_classical::file::looks_like_safetensors;
use tract_onnx::prelude::Framework;

pub use common::engine::Engine;
pub use engine::EngineChoice;
use native::{NativeNetwork, Scratch};
use tract_network::TractNetwork;

/// Names of the graph's input and outputs (see the training tool's exporter).
pub const INPUT: &str = "windows";
pub const PROBABILITIES: &str = "probabilities";
pub const MODALITY_WEIGHTS: &str = "modality_weights";

/// Why a model file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("cannot read model file {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path} is not an ONNX model: {reason}")]
    NotOnnx { path: PathBuf, reason: String },
    #[error(
        "{path} carries no terrain metadata (no metadata_props entry {key:?}); export models with `terrain train`"
    )]
    MissingMetadata { path: PathBuf, key: &'static str },
    #[error("{path}: invalid terrain metadata: {reason}")]
    BadMetadata { path: PathBuf, reason: String },
    #[error("{path}: the graph does not fit its metadata: {reason}")]
    GraphMismatch { path: PathBuf, reason: String },
    #[error("{path}: not a usable classical model file: {source}")]
    Classical {
        path: PathBuf,
        source: terrain_classical::ClassicalError,
    },
    #[error("{path}: tract cannot run this model: {reason}")]
    Tract { path: PathBuf, reason: String },
    #[error("{path}: the native engine cannot run this file: {reason}")]
    NativeUnsupported { path: PathBuf, reason: String },
    #[error("{path}: tract runs this file faster than the native engine: {reason}")]
    NativeSlower { path: PathBuf, reason: String },
    #[error(
        "{path}: the native engine differs from tract by {difference:e} on the load-time check windows (allowed {PARITY_TOLERANCE:e}); not using it"
    )]
    NativeDisagrees { path: PathBuf, difference: f32 },
    #[error(
        "{path}: --engine tract runs networks; this is a classical model file, which runs in its own code"
    )]
    ClassicalNotTract { path: PathBuf },
    #[error("{path}: initializer {name} holds a non-finite value ({value}) at index {index}")]
    NonFiniteWeight {
        path: PathBuf,
        name: String,
        index: usize,
        value: f32,
    },
    #[error("{path}: input value {index} is {value}, not a finite number")]
    NonFiniteInput { path: PathBuf, index: usize, value: f32 },
    #[error(
        "{path}: the model gave a non-finite probability for window {window} (inputs far outside its training range?)"
    )]
    NonFiniteOutput { path: PathBuf, window: usize },
    #[error(
        "{path}: given {given} input values, expected {expected} ({batch} windows of {length} x {channels})"
    )]
    WrongInput {
        path: PathBuf,
        given: usize,
        expected: usize,
        batch: usize,
        length: usize,
        channels: usize,
    },
}

/// The largest difference from tract, on probabilities and modality weights, with which the
/// native engine is used.
pub const PARITY_TOLERANCE: f32 = 1e-4;

/// One inference's results, row-major.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Inference {
    /// The class each window is given: the most probable, or for DTW-KNN the vote's winner
    /// (whose ties go to the nearest neighbour).
    pub classes: Vec<usize>,
    /// `batch x classes`.
    pub probabilities: Vec<f32>,
    /// `batch x length x modalities`, for models with a Modality Attention Layer.
    pub modality_weights: Option<Vec<f32>>,
}

/// What one caller keeps between calls so that [`TerrainModel::infer_into`] allocates nothing
/// (on the native engine): the results and the intermediate values of the forward pass.
#[derive(Debug, Clone, Default)]
pub struct InferenceBuffers {
    inference: Inference,
    scratch: Option<Scratch>,
}

/// A loaded model, prepared for a fixed batch size.
pub struct TerrainModel {
    path: PathBuf,
    metadata: ModelMetadata,
    id: ModelId,
    batch: usize,
    runtime: Runtime,
    fallback: Option<String>,
}

enum Runtime {
    Tract(TractNetwork),
    Native(NativeNetwork),
    Classical(ClassicalModel),
}

impl std::fmt::Debug for TerrainModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TerrainModel")
            .field("path", &self.path)
            .field("model", &self.metadata.display_name())
            .field("engine", &self.engine())
            .field("batch", &self.batch)
            .finish()
    }
}

/// Reads just the metadata of a model file.
pub fn read_metadata(path: &Path) -> Result<ModelMetadata, ModelError> {
    Ok(read_metadata_and_id(path)?.0)
}

/// A model file's metadata and the id its predictions carry, without building the model (the
/// recorder names the classes and checks that predictions come from this file).
pub fn read_metadata_and_id(path: &Path) -> Result<(ModelMetadata, ModelId), ModelError> {
    let bytes = read(path)?;
    let metadata = if looks_like_safetensors(&bytes) {
        terrain_classical::file::read_metadata(&bytes).map_err(|source| ModelError::Classical {
            path: path.to_owned(),
            source,
        })?
    } else {
        parse(path, &bytes)?.1
    };
    let id = model_id(&metadata, &bytes);
    Ok((metadata, id))
}

/// The model's name and the first 8 bytes of the file's SHA-256.
fn model_id(metadata: &ModelMetadata, bytes: &[u8]) -> ModelId {
    let digest = Sha256::digest(bytes);
    ModelId::new(
        &metadata.display_name(),
        u64::from_le_bytes(std::array::from_fn(|i| digest[i])),
    )
}

fn read(path: &Path) -> Result<Vec<u8>, ModelError> {
    std::fs::read(path).map_err(|source| ModelError::Read {
        path: path.to_owned(),
        source,
    })
}

fn parse(path: &Path, bytes: &[u8]) -> Result<(tract_onnx::pb::ModelProto, ModelMetadata), ModelError> {
    let proto = tract_onnx::onnx()
        .proto_model_for_read(&mut &bytes[..])
        .map_err(|e| ModelError::NotOnnx {
            path: path.to_owned(),
            reason: format!("{e:#}"),
        })?;
    if proto.graph.is_none() {
        return Err(ModelError::NotOnnx {
            path: path.to_owned(),
            reason: "no graph".into(),
        });
    }
    let entry = proto
        .metadata_props
        .iter()
        .find(|p| p.key == ModelMetadata::KEY)
        .ok_or_else(|| ModelError::MissingMetadata {
            path: path.to_owned(),
            key: ModelMetadata::KEY,
        })?;
    let bad = |reason: String| ModelError::BadMetadata {
        path: path.to_owned(),
        reason,
    };
    let metadata: ModelMetadata = serde_json::from_str(&entry.value).map_err(|e| bad(e.to_string()))?;
    metadata.validate().map_err(bad)?;
    Ok((proto, metadata))
}

impl TerrainModel {
    /// Loads `path` and prepares it to classify `batch` windows per call, on the engine `auto`
    /// picks.
    pub fn load(path: &Path, batch: usize) -> Result<Self, ModelError> {
        Self::load_with(path, batch, EngineChoice::Auto)
    }

    /// Loads `path` for `batch` windows per call on the engine `choice` asks for.
    #[expect(clippy::expect_used, reason = "`parse` refuses a model without a graph")]
    pub fn load_with(path: &Path, batch: usize, choice: EngineChoice) -> Result<Self, ModelError> {
        let bytes = read(path)?;
        if looks_like_safetensors(&bytes) {
            if choice == EngineChoice::Tract {
                return Err(ModelError::ClassicalNotTract {
                    path: path.to_owned(),
                });
            }
            let (metadata, model) =
                terrain_classical::read_model(&bytes).map_err(|source| ModelError::Classical {
                    path: path.to_owned(),
                    source,
                })?;
            return Ok(Self {
                path: path.to_owned(),
                id: model_id(&metadata, &bytes),
                metadata,
                batch,
                runtime: Runtime::Classical(model),
                fallback: None,
            });
        }
        let (proto, metadata) = parse(path, &bytes)?;
        check_weights_finite(path, &proto)?;
        let id = model_id(&metadata, &bytes);
        let tract = TractNetwork::build(path, &proto, &metadata, batch)?;
        let mut model = Self {
            path: path.to_owned(),
            metadata,
            id,
            batch,
            runtime: Runtime::Tract(tract),
            fallback: None,
        };
        if choice == EngineChoice::Tract {
            return Ok(model);
        }
        let graph = proto.graph.as_ref().expect("parse checked the graph");
        let native = NativeNetwork::from_graph(graph, &model.metadata)
            .map_err(|reason| ModelError::NativeUnsupported {
                path: path.to_owned(),
                reason,
            })
            .and_then(|native| model.check_native(native))
            .and_then(|native| match (choice, native.slower_than_tract()) {
                (EngineChoice::Auto, Some(reason)) => Err(ModelError::NativeSlower {
                    path: path.to_owned(),
                    reason,
                }),
                _ => Ok(native),
            });
        match (native, choice) {
            (Ok(native), _) => model.runtime = Runtime::Native(native),
            (Err(err), EngineChoice::Auto) => model.fallback = Some(err.to_string()),
            (Err(err), _) => return Err(err),
        }
        Ok(model)
    }

    /// Runs a few windows through `native` and through tract (the runtime `self` was built
    /// with) and keeps `native` only if they agree within [`PARITY_TOLERANCE`].
    fn check_native(&self, native: NativeNetwork) -> Result<NativeNetwork, ModelError> {
        let windows = check_windows(&self.metadata, self.batch);
        let (mut tract_out, mut native_out) = (self.buffers(), Inference::default());
        let mut scratch = native.scratch();
        let mut difference = 0f32;
        for batch in windows.chunks_exact(self.input_len()) {
            let want = self.infer_into(batch, &mut tract_out)?;
            self.run_native(&native, batch, &mut native_out, &mut scratch);
            let got = &native_out;
            let shapes_agree = want.probabilities.len() == got.probabilities.len()
                && want.modality_weights.as_ref().map(Vec::len)
                    == got.modality_weights.as_ref().map(Vec::len);
            let pairs = want.probabilities.iter().zip(&got.probabilities).chain(
                want.modality_weights
                    .iter()
                    .flatten()
                    .zip(got.modality_weights.iter().flatten()),
            );
            for (a, b) in pairs {
                // A NaN on either side counts as the largest difference.
                let d = (a - b).abs();
                difference = if d.is_nan() {
                    f32::INFINITY
                } else {
                    difference.max(d)
                };
            }
            if !shapes_agree {
                difference = f32::INFINITY;
            }
        }
        if difference > PARITY_TOLERANCE {
            return Err(ModelError::NativeDisagrees {
                path: self.path.clone(),
                difference,
            });
        }
        Ok(native)
    }

    /// `native` on `windows` (the model's batch) into `out`'s probabilities and modality
    /// weights; allocates nothing once `out` has held this model's results.
    fn run_native(
        &self,
        native: &NativeNetwork,
        windows: &[f32],
        out: &mut Inference,
        scratch: &mut Scratch,
    ) {
        let classes = self.metadata.class_count();
        let step = self.metadata.window_length * native.modalities();
        out.probabilities.resize(self.batch * classes, 0.0);
        let mut weights = out.modality_weights.take().unwrap_or_default();
        weights.resize(self.batch * step, 0.0);
        let per_window = windows.len() / self.batch;
        for (b, (window, probabilities)) in windows
            .chunks_exact(per_window)
            .zip(out.probabilities.chunks_exact_mut(classes))
            .enumerate()
        {
            native.run(
                window,
                scratch,
                probabilities,
                &mut weights[b * step..(b + 1) * step],
            );
        }
        out.modality_weights = (step > 0).then_some(weights);
    }

    pub fn metadata(&self) -> &ModelMetadata {
        &self.metadata
    }

    /// The engine this model runs on.
    pub fn engine(&self) -> Engine {
        match self.runtime {
            Runtime::Tract(_) => Engine::Tract,
            Runtime::Native(_) => Engine::Native,
            Runtime::Classical(_) => Engine::Classical,
        }
    }

    /// With `auto`, why the native engine was not used (when it was not).
    pub fn fallback(&self) -> Option<&str> {
        self.fallback.as_deref()
    }

    /// The native network, when that is the engine (for benchmarks of its instruction sets).
    pub fn native(&self) -> Option<&NativeNetwork> {
        match &self.runtime {
            Runtime::Native(native) => Some(native),
            _ => None,
        }
    }

    /// The same model with its native kernels on instruction set `isa` (benchmarks and tests
    /// of the paths a CPU without AVX-512 or AVX2 takes); other engines are unchanged.
    pub fn with_native_isa(mut self, isa: native::Isa) -> Self {
        if let Runtime::Native(native) = self.runtime {
            self.runtime = Runtime::Native(native.with_isa(isa));
        }
        self
    }

    /// The classical model behind this file, if it is one (for benchmarks of its parts).
    pub fn classical(&self) -> Option<&ClassicalModel> {
        match &self.runtime {
            Runtime::Classical(model) => Some(model),
            _ => None,
        }
    }

    pub fn id(&self) -> ModelId {
        self.id
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Values one call takes: `batch x length x channels`.
    pub fn input_len(&self) -> usize {
        self.batch * self.metadata.window_length * self.metadata.channel_count()
    }

    /// Buffers sized for this model, for [`TerrainModel::infer_into`].
    pub fn buffers(&self) -> InferenceBuffers {
        let classes = self.metadata.class_count();
        let weights = self.batch * self.metadata.window_length * self.metadata.modalities.len();
        let has_weights = match &self.runtime {
            Runtime::Tract(tract) => tract.has_modality_weights(),
            Runtime::Native(native) => native.modalities() > 0,
            Runtime::Classical(_) => false,
        };
        InferenceBuffers {
            inference: Inference {
                classes: vec![0; self.batch],
                probabilities: vec![0.0; self.batch * classes],
                modality_weights: has_weights.then(|| vec![0.0; weights]),
            },
            scratch: self.native().map(NativeNetwork::scratch),
        }
    }

    /// Classifies `batch` raw (not normalised) windows, row-major `batch x length x channels`.
    pub fn infer(&self, windows: &[f32]) -> Result<Inference, ModelError> {
        let mut buffers = self.buffers();
        self.infer_into(windows, &mut buffers)?;
        Ok(buffers.inference)
    }

    /// As [`TerrainModel::infer`], into `buffers` (from [`TerrainModel::buffers`]): on the native
    /// engine, no heap allocation.
    pub fn infer_into<'b>(
        &self,
        windows: &[f32],
        buffers: &'b mut InferenceBuffers,
    ) -> Result<&'b Inference, ModelError> {
        if windows.len() != self.input_len() {
            return Err(ModelError::WrongInput {
                path: self.path.clone(),
                given: windows.len(),
                expected: self.input_len(),
                batch: self.batch,
                length: self.metadata.window_length,
                channels: self.metadata.channel_count(),
            });
        }
        if let Some(index) = windows.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::NonFiniteInput {
                path: self.path.clone(),
                index,
                value: windows[index],
            });
        }
        let classes = self.metadata.class_count();
        let out = &mut buffers.inference;
        match &self.runtime {
            Runtime::Tract(tract) => {
                let weights = out.modality_weights.get_or_insert_with(Vec::new);
                tract.run(&self.path, windows, &mut out.probabilities, weights)?;
                if !tract.has_modality_weights() {
                    out.modality_weights = None;
                }
            }
            Runtime::Native(native) => {
                let scratch = buffers.scratch.get_or_insert_with(|| native.scratch());
                self.run_native(native, windows, out, scratch);
            }
            Runtime::Classical(model) => self.classify_classical(model, windows, out),
        }
        if let Some(window) = out
            .probabilities
            .chunks(classes)
            .position(|row| row.iter().any(|p| !p.is_finite()))
        {
            return Err(ModelError::NonFiniteOutput {
                path: self.path.clone(),
                window,
            });
        }
        // A classical model names its class itself (DTW-KNN's vote); a network's is the most
        // probable.
        if !matches!(self.runtime, Runtime::Classical(_)) {
            out.classes.clear();
            out.classes.extend(out.probabilities.chunks(classes).map(|row| {
                row.iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .map_or(0, |(i, _)| i)
            }));
        }
        Ok(&buffers.inference)
    }

    /// Z-scores each window with the file's normalisation (as the ONNX graphs do inside) and
    /// classifies it.
    fn classify_classical(&self, model: &ClassicalModel, windows: &[f32], out: &mut Inference) {
        let per_window = windows.len() / self.batch;
        let channels = self.metadata.channel_count();
        let mut z = vec![0f32; per_window];
        out.classes.clear();
        out.probabilities.clear();
        out.modality_weights = None;
        for window in windows.chunks(per_window) {
            z.copy_from_slice(window);
            z.chunks_mut(channels)
                .for_each(|sample| self.metadata.normalisation.normalise_sample(sample));
            let answer = model.classify(&z);
            out.classes.push(answer.class);
            out.probabilities.extend(answer.probabilities);
        }
    }
}

/// Refuses a network whose float initializers hold a NaN or an infinity: it could only give
/// NaN probabilities.
#[expect(clippy::expect_used, reason = "`parse` refuses a model without a graph")]
fn check_weights_finite(path: &Path, proto: &tract_onnx::pb::ModelProto) -> Result<(), ModelError> {
    use tract_onnx::pb::tensor_proto::DataType;
    let graph = proto.graph.as_ref().expect("parse checked the graph");
    for tensor in graph
        .initializer
        .iter()
        .filter(|t| t.data_type == DataType::Float as i32)
    {
        let raw = tensor
            .raw_data
            .as_chunks::<4>()
            .0
            .iter()
            .map(|b| f32::from_le_bytes(*b));
        let values = raw.chain(tensor.float_data.iter().copied());
        if let Some((index, value)) = values.enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteWeight {
                path: path.to_owned(),
                name: tensor.name.clone(),
                index,
                value,
            });
        }
    }
    Ok(())
}

/// Windows for the load-time check: raw values around the training statistics (each channel
/// its mean plus up to three standard deviations of a fixed pseudo-random walk), and one window
/// of the means; at least four windows, a whole number of batches.
fn check_windows(metadata: &ModelMetadata, batch: usize) -> Vec<f32> {
    let (length, channels) = (metadata.window_length, metadata.channel_count());
    let count = 4usize.div_ceil(batch) * batch;
    let stats = &metadata.normalisation;
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        // SplitMix64: a fixed sequence, the same on every machine.
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let mut windows = Vec::with_capacity(count * length * channels);
    for w in 0..count {
        let mut walk = vec![0f32; channels];
        for _ in 0..length {
            for (c, z) in walk.iter_mut().enumerate() {
                if w > 0 {
                    *z = (*z * 0.9 + 0.5 * uniform()).clamp(-3.0, 3.0);
                }
                windows.push(stats.mean[c] + *z * stats.std[c]);
            }
        }
    }
    windows
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::dataset::{ChannelStats, Modality};
    use common::model::Windowing;
    use terrain_classical::{Band, DtwKnn, write_model};

    fn metadata(window_length: usize) -> ModelMetadata {
        ModelMetadata {
            format_version: ModelMetadata::FORMAT_VERSION,
            model: "dtw-knn".into(),
            variant: "full".into(),
            modality_attention: false,
            parameters: 6,
            class_names: vec!["soft".into(), "hard".into()],
            channel_names: vec!["fz".into()],
            modalities: vec![Modality::new("force", 0..1)],
            window_length,
            sample_rate_hz: 400.0,
            windowing: Windowing::Contact,
            normalisation: ChannelStats {
                mean: vec![10.0],
                std: vec![2.0],
            },
            dataset: "hand-made".into(),
        }
    }

    fn write(name: &str, window_length: usize) -> PathBuf {
        // Two z-scored training windows of 2 steps: [-1, -1] (soft) and [1, 1] (hard).
        let knn = DtwKnn::new(vec![-1.0, -1.0, 1.0, 1.0], vec![0, 1], (2, 1), 2, 1, Band::Full).unwrap();
        let path = std::env::temp_dir().join(format!("inference-{name}-{}.safetensors", std::process::id()));
        std::fs::write(
            &path,
            write_model(&ClassicalModel::DtwKnn(knn), &metadata(window_length)),
        )
        .unwrap();
        path
    }

    #[test]
    fn a_classical_file_is_run_on_raw_values_with_its_normalisation() {
        let path = write("fit", 2);
        let model = TerrainModel::load(&path, 2).unwrap();
        assert_eq!(model.metadata().display_name(), "dtw-knn-full");
        assert_eq!(read_metadata_and_id(&path).unwrap().1, model.id());
        // Raw 8 N is z = -1 (soft), raw 12.5 N is z = 1.25 (hard).
        let inference = model.infer(&[8.0, 8.0, 12.5, 12.0]).unwrap();
        assert_eq!(inference.classes, vec![0, 1]);
        assert_eq!(inference.probabilities, vec![1.0, 0.0, 0.0, 1.0]);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_classical_file_that_does_not_fit_its_metadata_is_refused_by_name() {
        let path = write("misfit", 3);
        let err = TerrainModel::load(&path, 1).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, ModelError::Classical { .. }), "{text}");
        assert!(
            text.contains(path.to_str().unwrap()) && text.contains("[count, 3, 1]"),
            "{text}"
        );
        std::fs::remove_file(&path).unwrap();
    }
}
