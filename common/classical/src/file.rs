//! The classical model file: [safetensors](https://github.com/huggingface/safetensors), an
//! 8-byte header length, a JSON header, then the raw little-endian arrays.
//!
//! Layout, format version 1. The header's `__metadata__` holds two JSON strings:
//! - `terrain.model_metadata`: the [`ModelMetadata`] every model file carries (classes,
//!   channels, window, normalisation), exactly as in an ONNX model;
//! - `terrain.classical`: `{"format_version": 1, "kind": ...}` with, for `dtw_knn`, `k` and the
//!   `band` (`{"kind": "full"}` or `{"kind": "sakoe_chiba", "radius": R}`); nothing more for
//!   `rocket` and `minirocket`.
//!
//! Arrays, by kind:
//! - `dtw_knn`: `windows` F32 `[count, length, channels]` (z-scored), `labels` U16 `[count]`;
//! - `rocket`: `kernel_lengths`, `kernel_dilations`, `kernel_paddings` U32 `[kernels]`,
//!   `kernel_biases` F32 `[kernels]`, `kernel_weights` F32 (all kernels' weights in order);
//! - `minirocket`: `dilations`, `features_per_dilation` U32, `channels_per_combination` U32
//!   `[84 x dilations]`, `channel_indices` U32, `biases` F32 `[features]`;
//! - both ROCKETs, the head: `feature_mean`, `feature_std` F32 `[features]`, `ridge_weights` F32
//!   `[classes, features]`, `ridge_intercepts` F32 `[classes]`.
//!
//! A reader refuses another format version, an unknown kind, a missing or mistyped array, and
//! a model that does not fit the window, channels or classes its metadata declares.

use std::collections::HashMap;

use common::model::ModelMetadata;
use common::model_file::metadata_from_entry;
use safetensors::tensor::{Dtype, TensorView};
use safetensors::{SafeTensors, serialize};
use serde::{Deserialize, Serialize};

use crate::{
    Band, ClassicalModel, DtwKnn, LinearHead, MiniRocket, MiniRocketClassifier, Rocket, RocketKernels,
};

/// Version of this layout.
pub const FORMAT_VERSION: u32 = 1;
/// The `__metadata__` key of the classical header.
pub const HEADER_KEY: &str = "terrain.classical";

/// Why bytes are not a usable classical model.
#[derive(Debug, thiserror::Error)]
pub enum ClassicalError {
    #[error("not a safetensors file: {0}")]
    NotSafetensors(String),
    #[error("no {0:?} entry in the file's metadata")]
    MissingHeader(&'static str),
    #[error("bad {key:?} entry: {reason}")]
    BadHeader { key: &'static str, reason: String },
    #[error("classical model format version {found}, this build reads version {FORMAT_VERSION}")]
    Version { found: u32 },
    #[error("array {name:?}: {reason}")]
    Array { name: &'static str, reason: String },
    #[error("the model does not fit its metadata: {0}")]
    Inconsistent(String),
}

/// The classical header, as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Header {
    format_version: u32,
    #[serde(flatten)]
    kind: Kind,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Kind {
    DtwKnn { k: usize, band: Band },
    Rocket,
    Minirocket,
}

/// Encodes a model and its metadata.
#[expect(
    clippy::expect_used,
    reason = "plain fields always serialise, and the views are built from arrays of their own shape"
)]
pub fn write_model(model: &ClassicalModel, metadata: &ModelMetadata) -> Vec<u8> {
    let mut arrays = Arrays::default();
    let kind = match model {
        ClassicalModel::DtwKnn(m) => {
            let (length, channels) = m.shape();
            arrays.f32("windows", vec![m.labels().len(), length, channels], m.windows());
            arrays.u16("labels", m.labels());
            Kind::DtwKnn {
                k: m.k(),
                band: m.band(),
            }
        }
        ClassicalModel::Rocket(m) => {
            let k = &m.kernels;
            arrays.u32("kernel_lengths", &k.lengths);
            arrays.u32("kernel_dilations", &k.dilations);
            arrays.u32("kernel_paddings", &k.paddings);
            arrays.f32("kernel_biases", vec![k.count()], &k.biases);
            arrays.f32("kernel_weights", vec![k.weights.len()], &k.weights);
            arrays.head(&m.head);
            Kind::Rocket
        }
        ClassicalModel::MiniRocket(m) => {
            let t = &m.transform;
            arrays.u32("dilations", &t.dilations);
            arrays.u32("features_per_dilation", &t.features_per_dilation);
            arrays.u32("channels_per_combination", &t.channels_per_combination);
            arrays.u32("channel_indices", &t.channel_indices);
            arrays.f32("biases", vec![t.biases.len()], &t.biases);
            arrays.head(&m.head);
            Kind::Minirocket
        }
    };
    let header = Header {
        format_version: FORMAT_VERSION,
        kind,
    };
    let info = HashMap::from([
        (
            ModelMetadata::KEY.to_owned(),
            serde_json::to_string(metadata).expect("metadata serialises"),
        ),
        (
            HEADER_KEY.to_owned(),
            serde_json::to_string(&header).expect("header serialises"),
        ),
    ]);
    let views: Vec<(&str, TensorView<'_>)> = arrays
        .0
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            (
                *name,
                TensorView::new(*dtype, shape.clone(), bytes).expect("shape matches the bytes"),
            )
        })
        .collect();
    serialize(views, Some(info)).expect("arrays serialise")
}

fn metadata_entry(entries: &HashMap<String, String>) -> Result<ModelMetadata, ClassicalError> {
    let text = entries
        .get(ModelMetadata::KEY)
        .ok_or(ClassicalError::MissingHeader(ModelMetadata::KEY))?;
    metadata_from_entry(text).map_err(|reason| ClassicalError::BadHeader {
        key: ModelMetadata::KEY,
        reason,
    })
}

/// Decodes a model file and checks that the model fits its metadata.
pub fn read_model(bytes: &[u8]) -> Result<(ModelMetadata, ClassicalModel), ClassicalError> {
    let tensors =
        SafeTensors::deserialize(bytes).map_err(|e| ClassicalError::NotSafetensors(e.to_string()))?;
    let (_, info) =
        SafeTensors::read_metadata(bytes).map_err(|e| ClassicalError::NotSafetensors(e.to_string()))?;
    let entries = info.metadata().clone().unwrap_or_default();
    let metadata = metadata_entry(&entries)?;
    let text = entries
        .get(HEADER_KEY)
        .ok_or(ClassicalError::MissingHeader(HEADER_KEY))?;
    // The version first, so that a newer file is named as such rather than as malformed.
    let version: serde_json::Value = serde_json::from_str(text).map_err(|e| ClassicalError::BadHeader {
        key: HEADER_KEY,
        reason: e.to_string(),
    })?;
    match version.get("format_version").and_then(serde_json::Value::as_u64) {
        Some(v) if v == u64::from(FORMAT_VERSION) => {}
        Some(v) => return Err(ClassicalError::Version { found: v as u32 }),
        None => {
            return Err(ClassicalError::BadHeader {
                key: HEADER_KEY,
                reason: "no format_version".into(),
            });
        }
    }
    let header: Header = serde_json::from_value(version).map_err(|e| ClassicalError::BadHeader {
        key: HEADER_KEY,
        reason: format!("{e} (kinds this build reads: dtw_knn, rocket, minirocket)"),
    })?;
    let read = Reader(&tensors);
    let (length, channels) = (metadata.window_length, metadata.channel_count());
    let classes = metadata.class_count();
    let inconsistent = ClassicalError::Inconsistent;
    let model = match header.kind {
        Kind::DtwKnn { k, band } => {
            let (windows, shape) = read.f32("windows")?;
            if shape.len() != 3 || shape[1] != length || shape[2] != channels {
                return Err(inconsistent(format!(
                    "training windows of shape {shape:?}, the metadata declares [count, {length}, {channels}]"
                )));
            }
            let labels = read.u16("labels")?;
            ClassicalModel::DtwKnn(
                DtwKnn::new(windows, labels, (length, channels), classes, k, band).map_err(inconsistent)?,
            )
        }
        Kind::Rocket => {
            let kernels = RocketKernels {
                input_length: length,
                lengths: read.u32("kernel_lengths")?,
                dilations: read.u32("kernel_dilations")?,
                paddings: read.u32("kernel_paddings")?,
                biases: read.f32("kernel_biases")?.0,
                weights: read.f32("kernel_weights")?.0,
            };
            kernels.validate().map_err(inconsistent)?;
            let head = read.head(classes)?;
            let expected = kernels.features_per_channel() * channels;
            if head.features() != expected {
                return Err(inconsistent(format!(
                    "a head over {} features, {} kernels on {channels} channels make {expected}",
                    head.features(),
                    kernels.count()
                )));
            }
            ClassicalModel::Rocket(Rocket {
                kernels,
                channels,
                head,
            })
        }
        Kind::Minirocket => {
            let transform = MiniRocket {
                input_length: length,
                channels,
                dilations: read.u32("dilations")?,
                features_per_dilation: read.u32("features_per_dilation")?,
                channels_per_combination: read.u32("channels_per_combination")?,
                channel_indices: read.u32("channel_indices")?,
                biases: read.f32("biases")?.0,
            };
            transform.validate().map_err(inconsistent)?;
            let head = read.head(classes)?;
            if head.features() != transform.feature_count() {
                return Err(inconsistent(format!(
                    "a head over {} features, the transform makes {}",
                    head.features(),
                    transform.feature_count()
                )));
            }
            ClassicalModel::MiniRocket(MiniRocketClassifier { transform, head })
        }
    };
    if model.kind() != metadata.model {
        return Err(inconsistent(format!(
            "a {} model, the metadata says {}",
            model.kind(),
            metadata.model
        )));
    }
    Ok((metadata, model))
}

/// Arrays to write: name, type, shape, little-endian bytes.
#[derive(Default)]
struct Arrays(Vec<(&'static str, Dtype, Vec<usize>, Vec<u8>)>);

impl Arrays {
    fn f32(&mut self, name: &'static str, shape: Vec<usize>, values: &[f32]) {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.0.push((name, Dtype::F32, shape, bytes));
    }

    #[expect(
        clippy::expect_used,
        reason = "the model's sizes were checked to fit in u32 when it was built"
    )]
    fn u32(&mut self, name: &'static str, values: &[usize]) {
        let bytes = values
            .iter()
            .flat_map(|&v| u32::try_from(v).expect("sizes below 2^32").to_le_bytes())
            .collect();
        self.0.push((name, Dtype::U32, vec![values.len()], bytes));
    }

    fn u16(&mut self, name: &'static str, values: &[u16]) {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.0.push((name, Dtype::U16, vec![values.len()], bytes));
    }

    fn head(&mut self, head: &LinearHead) {
        let f = head.features();
        self.f32("feature_mean", vec![f], &head.feature_mean);
        self.f32("feature_std", vec![f], &head.feature_std);
        self.f32("ridge_weights", vec![head.classes(), f], &head.weights);
        self.f32("ridge_intercepts", vec![head.classes()], &head.intercepts);
    }
}

struct Reader<'a>(&'a SafeTensors<'a>);

impl Reader<'_> {
    fn view(&self, name: &'static str, dtype: Dtype) -> Result<TensorView<'_>, ClassicalError> {
        let view = self.0.tensor(name).map_err(|e| ClassicalError::Array {
            name,
            reason: e.to_string(),
        })?;
        if view.dtype() != dtype {
            return Err(ClassicalError::Array {
                name,
                reason: format!("type {:?}, expected {dtype:?}", view.dtype()),
            });
        }
        Ok(view)
    }

    fn f32(&self, name: &'static str) -> Result<(Vec<f32>, Vec<usize>), ClassicalError> {
        let view = self.view(name, Dtype::F32)?;
        let values = view
            .data()
            .as_chunks::<4>()
            .0
            .iter()
            .map(|b| f32::from_le_bytes(*b))
            .collect();
        Ok((values, view.shape().to_vec()))
    }

    fn u32(&self, name: &'static str) -> Result<Vec<usize>, ClassicalError> {
        let view = self.view(name, Dtype::U32)?;
        Ok(view
            .data()
            .as_chunks::<4>()
            .0
            .iter()
            .map(|b| u32::from_le_bytes(*b) as usize)
            .collect())
    }

    fn u16(&self, name: &'static str) -> Result<Vec<u16>, ClassicalError> {
        let view = self.view(name, Dtype::U16)?;
        Ok(view
            .data()
            .as_chunks::<2>()
            .0
            .iter()
            .map(|b| u16::from_le_bytes(*b))
            .collect())
    }

    fn head(&self, classes: usize) -> Result<LinearHead, ClassicalError> {
        let head = LinearHead::new(
            self.f32("feature_mean")?.0,
            self.f32("feature_std")?.0,
            self.f32("ridge_weights")?.0,
            self.f32("ridge_intercepts")?.0,
        )
        .map_err(ClassicalError::Inconsistent)?;
        if head.classes() != classes {
            return Err(ClassicalError::Inconsistent(format!(
                "a head for {} classes, the metadata names {classes}",
                head.classes()
            )));
        }
        Ok(head)
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use common::dataset::{ChannelStats, Modality};
    use common::model::Windowing;
    use common::model_file::{self, looks_like_safetensors};

    pub(crate) fn metadata(model: &str, length: usize, channels: usize) -> ModelMetadata {
        ModelMetadata {
            format_version: ModelMetadata::FORMAT_VERSION,
            model: model.into(),
            variant: "test".into(),
            modality_attention: false,
            parameters: 0,
            class_names: vec!["a".into(), "b".into()],
            channel_names: (0..channels).map(|c| format!("c{c}")).collect(),
            modalities: vec![Modality::new("all", 0..channels)],
            window_length: length,
            sample_rate_hz: 400.0,
            windowing: Windowing::Contact,
            normalisation: ChannelStats {
                mean: vec![0.0; channels],
                std: vec![1.0; channels],
            },
            dataset: "test".into(),
        }
    }

    fn rocket(length: usize, channels: usize) -> ClassicalModel {
        let kernels = RocketKernels::generate(3, length, 1);
        let features = kernels.features_per_channel() * channels;
        let head = LinearHead::new(
            vec![0.5; features],
            vec![2.0; features],
            (0..2 * features).map(|i| i as f32 * 0.01).collect(),
            vec![0.1, -0.1],
        )
        .unwrap();
        ClassicalModel::Rocket(Rocket {
            kernels,
            channels,
            head,
        })
    }

    #[test]
    fn every_kind_round_trips() {
        let dtw = ClassicalModel::DtwKnn(
            DtwKnn::new(
                vec![0.0, 1.0, 2.0, 3.0],
                vec![0, 1],
                (2, 1),
                2,
                1,
                Band::SakoeChiba { radius: 1 },
            )
            .unwrap(),
        );
        let windows: Vec<f32> = (0..4 * 20 * 2).map(|i| ((i * 7) % 11) as f32 - 5.0).collect();
        let transform = MiniRocket::fit(&windows, (20, 2), 168, 3).unwrap();
        let features = transform.feature_count();
        let mini = ClassicalModel::MiniRocket(MiniRocketClassifier {
            transform,
            head: LinearHead::new(
                vec![0.0; features],
                vec![1.0; features],
                vec![0.5; 2 * features],
                vec![0.0, 1.0],
            )
            .unwrap(),
        });
        for (model, meta) in [
            (dtw, metadata("dtw-knn", 2, 1)),
            (rocket(20, 2), metadata("rocket", 20, 2)),
            (mini, metadata("minirocket", 20, 2)),
        ] {
            let bytes = write_model(&model, &meta);
            assert!(looks_like_safetensors(&bytes));
            let (back_meta, back) = read_model(&bytes).unwrap();
            assert_eq!((back_meta, &back), (meta.clone(), &model));
            // What the recorder reads of it, without this crate.
            assert_eq!(model_file::metadata(Path::new("m"), &bytes).unwrap(), meta);
        }
    }

    /// Rewrites the classical header of a file.
    fn with_header(bytes: &[u8], header: &str) -> Vec<u8> {
        let tensors = SafeTensors::deserialize(bytes).unwrap();
        let (_, info) = SafeTensors::read_metadata(bytes).unwrap();
        let mut entries = info.metadata().clone().unwrap();
        entries.insert(HEADER_KEY.into(), header.into());
        serialize(tensors.tensors(), Some(entries)).unwrap()
    }

    #[test]
    fn unknown_kinds_versions_and_misfits_are_refused() {
        let meta = metadata("rocket", 20, 2);
        let bytes = write_model(&rocket(20, 2), &meta);
        let err = read_model(&with_header(&bytes, r#"{"format_version": 2, "kind": "rocket"}"#)).unwrap_err();
        assert!(err.to_string().contains("version 2"), "{err}");
        let err = read_model(&with_header(
            &bytes,
            r#"{"format_version": 1, "kind": "shapelets"}"#,
        ))
        .unwrap_err();
        assert!(err.to_string().contains("shapelets"), "{err}");

        // Fitted on 2 channels, the metadata says 3.
        let err = read_model(&write_model(&rocket(20, 2), &metadata("rocket", 20, 3))).unwrap_err();
        assert!(err.to_string().contains("3 channels make"), "{err}");
        // Fitted on windows of 20, the metadata says 10 (the kernels' dilations no longer fit,
        // or the DTW windows have another shape).
        let dtw =
            ClassicalModel::DtwKnn(DtwKnn::new(vec![0.0; 8], vec![0, 1], (4, 1), 2, 1, Band::Full).unwrap());
        let err = read_model(&write_model(&dtw, &metadata("dtw-knn", 5, 1))).unwrap_err();
        assert!(err.to_string().contains("[count, 5, 1]"), "{err}");
        // The metadata names another architecture.
        let err = read_model(&write_model(&rocket(20, 2), &metadata("minirocket", 20, 2))).unwrap_err();
        assert!(err.to_string().contains("a rocket model"), "{err}");

        assert!(!looks_like_safetensors(b"\x08\x07onnx..."));
        assert!(matches!(
            read_model(b"short"),
            Err(ClassicalError::NotSafetensors(_))
        ));
    }
}
