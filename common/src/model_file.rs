//! What a model file says about itself, read without loading the model: the [`ModelMetadata`]
//! of an ONNX network (its `metadata_props` entry) or of a classical model file (the entry of
//! its safetensors header), and the [`ModelId`] its predictions carry.
//!
//! The recorder names the classes and checks each prediction's model with this alone, so it
//! links neither an inference runtime nor the classical models.
//!
//! ```
//! use std::path::Path;
//! use common::model_file::read_metadata_and_id;
//!
//! let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/haptr2-light.onnx");
//! let (metadata, id) = read_metadata_and_id(&shipped)?;
//! assert_eq!(metadata.class_count(), 8);
//! assert_eq!(id.name(), metadata.display_name());
//! # Ok::<(), common::model_file::ModelFileError>(())
//! ```

use std::path::{Path, PathBuf};

use prost::Message;
use sha2::{Digest, Sha256};

use crate::messages::ModelId;
use crate::model::ModelMetadata;

/// Why a file's self-description cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    #[error("cannot read model file {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path} is not an ONNX model: {reason}")]
    NotOnnx { path: PathBuf, reason: String },
    #[error("{path}: not a usable classical model file: not a safetensors file: {reason}")]
    NotSafetensors { path: PathBuf, reason: String },
    #[error(
        "{path} carries no terrain metadata (no entry {key:?} in its metadata); export models with `terrain train`"
    )]
    MissingMetadata { path: PathBuf, key: &'static str },
    #[error("{path}: invalid terrain metadata: {reason}")]
    BadMetadata { path: PathBuf, reason: String },
}

/// The two fields of ONNX's `ModelProto` read here (onnx.proto: `graph = 7`,
/// `metadata_props = 14`); decoding skips every other field. The graph is kept as bytes: only
/// its presence is checked.
#[derive(Clone, PartialEq, Message)]
struct OnnxHeader {
    #[prost(bytes = "vec", optional, tag = "7")]
    graph: Option<Vec<u8>>,
    #[prost(message, repeated, tag = "14")]
    metadata_props: Vec<StringStringEntry>,
}

/// onnx.proto's `StringStringEntryProto`.
#[derive(Clone, PartialEq, Message)]
struct StringStringEntry {
    #[prost(string, tag = "1")]
    key: String,
    #[prost(string, tag = "2")]
    value: String,
}

/// The largest header the safetensors crate reads.
const MAX_SAFETENSORS_HEADER: u64 = 100_000_000;

/// Whether `bytes` start like a safetensors file (a header length safetensors accepts, then a
/// JSON object), which an ONNX protobuf never does: its first 8 bytes hold a field tag, a
/// version and the start of a string, far above that length. A file cut anywhere after its
/// ninth byte still looks like one, so that it is reported as a truncated safetensors file,
/// not as a malformed ONNX model.
pub fn looks_like_safetensors(bytes: &[u8]) -> bool {
    bytes
        .split_first_chunk::<8>()
        .is_some_and(|(header_length, rest)| {
            rest.first() == Some(&b'{') && u64::from_le_bytes(*header_length) <= MAX_SAFETENSORS_HEADER
        })
}

/// Reads `path` and its metadata, and the id its predictions carry.
pub fn read_metadata_and_id(path: &Path) -> Result<(ModelMetadata, ModelId), ModelFileError> {
    let bytes = read(path)?;
    let metadata = metadata(path, &bytes)?;
    let id = model_id(&metadata, &bytes);
    Ok((metadata, id))
}

/// Reads a model file whole.
pub fn read(path: &Path) -> Result<Vec<u8>, ModelFileError> {
    crate::input_file::read(path).map_err(|source| ModelFileError::Read {
        path: path.to_owned(),
        source,
    })
}

/// The metadata of the model file `path` whose bytes are `bytes`, checked
/// ([`ModelMetadata::validate`]).
pub fn metadata(path: &Path, bytes: &[u8]) -> Result<ModelMetadata, ModelFileError> {
    // A file named .safetensors is one, however short it was cut (the first 9 bytes are
    // what tells the formats apart).
    let named_safetensors = path.extension().is_some_and(|e| e == "safetensors");
    let entry = if named_safetensors || looks_like_safetensors(bytes) {
        safetensors_entry(bytes).map_err(|reason| ModelFileError::NotSafetensors {
            path: path.to_owned(),
            reason,
        })?
    } else {
        onnx_entry(path, bytes)?
    };
    let text = entry.ok_or_else(|| ModelFileError::MissingMetadata {
        path: path.to_owned(),
        key: ModelMetadata::KEY,
    })?;
    metadata_from_entry(&text).map_err(|reason| ModelFileError::BadMetadata {
        path: path.to_owned(),
        reason,
    })
}

/// The metadata entry's text, parsed and checked: the one reading of it, whatever file carries
/// it.
pub fn metadata_from_entry(text: &str) -> Result<ModelMetadata, String> {
    let metadata: ModelMetadata = serde_json::from_str(text).map_err(|e| e.to_string())?;
    metadata.validate()?;
    Ok(metadata)
}

/// The model's name and the first 8 bytes of the file's SHA-256.
pub fn model_id(metadata: &ModelMetadata, bytes: &[u8]) -> ModelId {
    let digest = Sha256::digest(bytes);
    ModelId::new(
        &metadata.display_name(),
        u64::from_le_bytes(std::array::from_fn(|i| digest[i])),
    )
}

fn onnx_entry(path: &Path, bytes: &[u8]) -> Result<Option<String>, ModelFileError> {
    let not_onnx = |reason: String| ModelFileError::NotOnnx {
        path: path.to_owned(),
        reason,
    };
    let header = OnnxHeader::decode(bytes).map_err(|e| not_onnx(e.to_string()))?;
    if header.graph.is_none() {
        return Err(not_onnx("no graph".into()));
    }
    Ok(header
        .metadata_props
        .into_iter()
        .find(|p| p.key == ModelMetadata::KEY)
        .map(|p| p.value))
}

fn safetensors_entry(bytes: &[u8]) -> Result<Option<String>, String> {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| e.to_string())?;
    Ok(header
        .metadata()
        .as_ref()
        .and_then(|entries| entries.get(ModelMetadata::KEY).cloned()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("model-file-{}-{name}", std::process::id()))
    }

    fn onnx(graph: Option<&[u8]>, props: &[(&str, &str)]) -> Vec<u8> {
        OnnxHeader {
            graph: graph.map(<[u8]>::to_vec),
            metadata_props: props
                .iter()
                .map(|(key, value)| StringStringEntry {
                    key: (*key).into(),
                    value: (*value).into(),
                })
                .collect(),
        }
        .encode_to_vec()
    }

    #[test]
    fn the_shipped_network_reads_as_its_card_says() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/haptr2-light.onnx");
        let (metadata, id) = read_metadata_and_id(&shipped).unwrap();
        assert_eq!(metadata.window_length, 160);
        assert_eq!(metadata.channel_count(), 6);
        // The id is the file's digest: another byte gives another id.
        let mut bytes = std::fs::read(&shipped).unwrap();
        bytes.push(0);
        assert_ne!(model_id(&metadata, &bytes), id);
    }

    #[test]
    fn a_network_without_the_entry_or_a_graph_is_named_as_such() {
        let path = Path::new("m.onnx");
        let err = metadata(path, &onnx(Some(b""), &[("other", "{}")])).unwrap_err();
        assert!(matches!(err, ModelFileError::MissingMetadata { .. }), "{err}");
        let err = metadata(path, &onnx(None, &[])).unwrap_err();
        assert!(err.to_string().contains("no graph"), "{err}");
        let err = metadata(path, b"\x07\x08 this is not protobuf").unwrap_err();
        assert!(matches!(err, ModelFileError::NotOnnx { .. }), "{err}");
        let err = metadata(path, &onnx(Some(b""), &[(ModelMetadata::KEY, "{")])).unwrap_err();
        assert!(matches!(err, ModelFileError::BadMetadata { .. }), "{err}");
        assert!(err.to_string().starts_with("m.onnx: "), "{err}");
    }

    #[test]
    fn a_truncated_classical_file_is_named_as_one() {
        // A safetensors header that claims more bytes than follow it.
        let mut bytes = 100u64.to_le_bytes().to_vec();
        bytes.extend_from_slice(b"{\"__metadata__\":{}}");
        assert!(looks_like_safetensors(&bytes));
        let err = metadata(Path::new("m.safetensors"), &bytes).unwrap_err();
        assert!(matches!(err, ModelFileError::NotSafetensors { .. }), "{err}");
        // Whole, it reads (and lacks the terrain entry).
        bytes.resize(8 + 100, b' ');
        assert!(looks_like_safetensors(&bytes));
        let err = metadata(Path::new("m.safetensors"), &bytes).unwrap_err();
        assert!(matches!(err, ModelFileError::MissingMetadata { .. }), "{err}");
        // Cut after the header: the tensors' bytes are missing.
        let mut cut = 20u64.to_le_bytes().to_vec();
        cut.extend_from_slice(b"{\"w\":{\"dtype\":\"F32\",\"shape\":[4],\"data_offsets\":[0,16]}}");
        let header_length = (cut.len() - 8) as u64;
        cut[..8].copy_from_slice(&header_length.to_le_bytes());
        assert!(looks_like_safetensors(&cut));
        let err = metadata(Path::new("m.safetensors"), &cut).unwrap_err();
        assert!(matches!(err, ModelFileError::NotSafetensors { .. }), "{err}");
        // Cut within its header's length: too short to tell by its bytes, so by its name.
        let err = metadata(Path::new("m.safetensors"), &cut[..5]).unwrap_err();
        assert!(matches!(err, ModelFileError::NotSafetensors { .. }), "{err}");
    }

    #[test]
    fn a_missing_file_is_named() {
        let path = scratch("missing");
        let err = read_metadata_and_id(&path).unwrap_err();
        assert!(matches!(err, ModelFileError::Read { .. }), "{err}");
        assert!(err.to_string().contains(path.to_str().unwrap()), "{err}");
    }
}
