//! Why a model file cannot be loaded or run: every error names the file.

use std::path::PathBuf;

use common::model_file::ModelFileError;

use crate::load_checks::{MAX_RANK, PARITY_TOLERANCE};

/// Why a model file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file cannot be read, or what it says about itself is missing or invalid.
    #[error(transparent)]
    File(#[from] ModelFileError),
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
    #[error(
        "{path}: node {node} ({op}) has {attribute} = {value}, outside [-{MAX_RANK}, {MAX_RANK}) (no tensor of a terrain model has more than {MAX_RANK} dimensions)"
    )]
    AxisOutOfRange {
        path: PathBuf,
        node: String,
        op: String,
        attribute: String,
        value: i64,
    },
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
