//! [`TerrainModel`]: a model file loaded on its engine, and run.

use std::path::{Path, PathBuf};

use common::messages::ModelId;
use common::model::ModelMetadata;
use common::model_file::{self, looks_like_safetensors, model_id};
use terrain_classical::ClassicalModel;
use tract_onnx::prelude::Framework;

use crate::engine::EngineChoice;
use crate::inference::{Inference, InferenceBuffers};
use crate::load_checks::{
    PARITY_TOLERANCE, check_axes, check_outputs_produced, check_weights_finite, check_windows,
};
use crate::native::{self, NativeNetwork, Scratch};
use crate::tract_network::TractNetwork;
use crate::{Engine, ModelError};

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

/// The file's metadata, then its graph, decoded by tract.
fn parse(path: &Path, bytes: &[u8]) -> Result<(tract_onnx::pb::ModelProto, ModelMetadata), ModelError> {
    let metadata = model_file::metadata(path, bytes)?;
    let proto = tract_onnx::onnx()
        .proto_model_for_read(&mut &bytes[..])
        .map_err(|e| ModelError::Tract {
            path: path.to_owned(),
            reason: format!("{e:#}"),
        })?;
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
        let bytes = model_file::read(path)?;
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
        check_axes(path, &proto)?;
        check_outputs_produced(path, &proto)?;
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
        assert_eq!(model_file::read_metadata_and_id(&path).unwrap().1, model.id());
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

    #[test]
    fn a_truncated_classical_file_is_named_as_one() {
        let path = write("truncated", 2);
        let bytes = std::fs::read(&path).unwrap();
        // Cut inside the header, and inside the arrays: neither is taken for an ONNX model.
        for cut in [20, bytes.len() - 5] {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let err = TerrainModel::load(&path, 1).unwrap_err();
            let text = err.to_string();
            assert!(matches!(err, ModelError::Classical { .. }), "{cut}: {text}");
            assert!(text.contains("not a usable classical model file"), "{text}");
            let err = model_file::read_metadata_and_id(&path).unwrap_err().to_string();
            assert!(err.contains("not a usable classical model file"), "{err}");
        }
        std::fs::remove_file(&path).unwrap();
    }
}
