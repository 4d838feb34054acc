//! A terrain model file, loaded and run: the one facade the classifier and the offline
//! evaluation share, whatever the model is.
//!
//! A model file is either ONNX whose `metadata_props` carry a [`ModelMetadata`] (classes,
//! channels, window, normalisation), run through tract (the networks), or a classical model
//! file (`terrain_classical::file`, safetensors with the same metadata: DTW-KNN, ROCKET,
//! MiniRocket). The file's first bytes say which. Loading checks that the model takes what the
//! metadata declares, so a file that does not fit fails here, with its name, rather than at the
//! first window.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use common::messages::ModelId;
use common::model::ModelMetadata;
use sha2::{Digest, Sha256};
use terrain_classical::ClassicalModel;
use terrain_classical::file::looks_like_safetensors;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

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

/// One inference's results, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Inference {
    /// The class each window is given: the most probable, or for DTW-KNN the vote's winner
    /// (whose ties go to the nearest neighbour).
    pub classes: Vec<usize>,
    /// `batch x classes`.
    pub probabilities: Vec<f32>,
    /// `batch x length x modalities`, for models with a Modality Attention Layer.
    pub modality_weights: Option<Vec<f32>>,
}

/// A loaded model, prepared for a fixed batch size.
pub struct TerrainModel {
    path: PathBuf,
    metadata: ModelMetadata,
    id: ModelId,
    batch: usize,
    runtime: Runtime,
}

enum Runtime {
    /// A network, optimised by tract.
    Onnx {
        plan: Arc<TypedRunnableModel>,
        /// Output indices of the probabilities and, if present, the modality weights.
        probabilities: usize,
        modality_weights: Option<usize>,
    },
    Classical(ClassicalModel),
}

impl std::fmt::Debug for TerrainModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TerrainModel")
            .field("path", &self.path)
            .field("model", &self.metadata.display_name())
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
        u64::from_le_bytes(digest[..8].try_into().expect("a SHA-256 has 32 bytes")),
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
    /// Loads `path` and prepares it to classify `batch` windows per call.
    pub fn load(path: &Path, batch: usize) -> Result<Self, ModelError> {
        let bytes = read(path)?;
        if looks_like_safetensors(&bytes) {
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
            });
        }
        let (proto, metadata) = parse(path, &bytes)?;
        let id = model_id(&metadata, &bytes);
        let tract_error = |e: TractError| ModelError::Tract {
            path: path.to_owned(),
            reason: format!("{e:#}"),
        };
        let mismatch = |reason: String| ModelError::GraphMismatch {
            path: path.to_owned(),
            reason,
        };
        let (length, channels) = (metadata.window_length, metadata.channel_count());
        let mut model = tract_onnx::onnx()
            .model_for_proto_model(&proto)
            .map_err(tract_error)?;
        if model.input_outlets().map_err(tract_error)?.len() != 1 {
            return Err(mismatch("expected exactly one input".into()));
        }
        let declared = model.input_fact(0).map_err(tract_error)?.clone();
        // The batch dimension may be symbolic; the window dimensions must be the metadata's.
        let fits = declared.shape.rank().concretize() == Some(3)
            && declared.shape.dim(1).and_then(|d| d.concretize()) == Some(length.to_dim())
            && declared.shape.dim(2).and_then(|d| d.concretize()) == Some(channels.to_dim());
        if !fits {
            return Err(mismatch(format!(
                "input of shape {:?}, the metadata says [batch, {length}, {channels}]",
                declared.shape
            )));
        }
        let wanted = InferenceFact::dt_shape(f32::datum_type(), [batch, length, channels]);
        // If the graph cannot be analysed for the declared window, the file contradicts itself.
        let misfit = |e: TractError| {
            mismatch(format!(
                "it cannot take the [{batch}, {length}, {channels}] windows its metadata declares: {e:#}"
            ))
        };
        model = model.with_input_fact(0, wanted).map_err(misfit)?;
        let model = model.into_optimized().map_err(misfit)?;
        let outputs: Vec<String> = model
            .output_outlets()
            .map_err(tract_error)?
            .iter()
            .map(|&o| {
                model
                    .outlet_label(o)
                    .map(str::to_owned)
                    .unwrap_or_else(|| model.node(o.node).name.clone())
            })
            .collect();
        let find = |name: &str| outputs.iter().position(|o| o == name);
        let probabilities = find(PROBABILITIES).ok_or_else(|| {
            mismatch(format!(
                "no output named {PROBABILITIES:?} (outputs: {outputs:?})"
            ))
        })?;
        let modality_weights = find(MODALITY_WEIGHTS);
        let output_shape = |index: usize| -> Result<Vec<usize>, ModelError> {
            let outlet = model.output_outlets().map_err(tract_error)?[index];
            let fact = model.outlet_fact(outlet).map_err(tract_error)?;
            fact.shape
                .as_concrete()
                .map(<[usize]>::to_vec)
                .ok_or_else(|| mismatch(format!("output {} has a symbolic shape", outputs[index])))
        };
        let classes = metadata.class_count();
        if output_shape(probabilities)? != [batch, classes] {
            return Err(mismatch(format!(
                "probabilities of shape {:?}, metadata names {classes} classes",
                output_shape(probabilities)?
            )));
        }
        let plan = model.into_runnable().map_err(tract_error)?;
        Ok(Self {
            path: path.to_owned(),
            metadata,
            id,
            batch,
            runtime: Runtime::Onnx {
                plan,
                probabilities,
                modality_weights,
            },
        })
    }

    pub fn metadata(&self) -> &ModelMetadata {
        &self.metadata
    }

    /// The classical model behind this file, if it is one (for benchmarks of its parts).
    pub fn classical(&self) -> Option<&ClassicalModel> {
        match &self.runtime {
            Runtime::Classical(model) => Some(model),
            Runtime::Onnx { .. } => None,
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

    /// Classifies `batch` raw (not normalised) windows, row-major `batch x length x channels`.
    pub fn infer(&self, windows: &[f32]) -> Result<Inference, ModelError> {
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
        let (plan, probabilities, modality_weights) = match &self.runtime {
            Runtime::Onnx {
                plan,
                probabilities,
                modality_weights,
            } => (plan, *probabilities, *modality_weights),
            Runtime::Classical(model) => return Ok(self.classify_classical(model, windows)),
        };
        let tract_error = |e: TractError| ModelError::Tract {
            path: self.path.clone(),
            reason: format!("{e:#}"),
        };
        let shape = [
            self.batch,
            self.metadata.window_length,
            self.metadata.channel_count(),
        ];
        let input = Tensor::from_shape(&shape, windows).map_err(tract_error)?;
        let outputs = plan.run(tvec!(input.into())).map_err(tract_error)?;
        let flat = |index: usize| -> Result<Vec<f32>, ModelError> {
            Ok(outputs[index]
                .to_plain_array_view::<f32>()
                .map_err(tract_error)?
                .iter()
                .copied()
                .collect())
        };
        let probabilities = flat(probabilities)?;
        let classes = probabilities
            .chunks(self.metadata.class_count())
            .map(|row| {
                row.iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .map_or(0, |(i, _)| i)
            })
            .collect();
        Ok(Inference {
            classes,
            probabilities,
            modality_weights: modality_weights.map(flat).transpose()?,
        })
    }

    /// Z-scores each window with the file's normalisation (as the ONNX graphs do inside) and
    /// classifies it.
    fn classify_classical(&self, model: &ClassicalModel, windows: &[f32]) -> Inference {
        let per_window = windows.len() / self.batch;
        let channels = self.metadata.channel_count();
        let mut z = vec![0f32; per_window];
        let mut inference = Inference {
            classes: Vec::with_capacity(self.batch),
            probabilities: Vec::with_capacity(self.batch * self.metadata.class_count()),
            modality_weights: None,
        };
        for window in windows.chunks(per_window) {
            z.copy_from_slice(window);
            z.chunks_mut(channels)
                .for_each(|sample| self.metadata.normalisation.normalise_sample(sample));
            let answer = model.classify(&z);
            inference.classes.push(answer.class);
            inference.probabilities.extend(answer.probabilities);
        }
        inference
    }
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
