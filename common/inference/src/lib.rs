//! A terrain model file, loaded and run: the one facade the classifier and the offline
//! evaluation share, whatever the model is.
//!
//! A model file is either ONNX whose `metadata_props` carry a
//! [`ModelMetadata`](common::model::ModelMetadata) (classes, channels, window, normalisation),
//! a network, or a classical model file (`terrain_classical::file`, safetensors with the same
//! metadata: DTW-KNN, ROCKET, MiniRocket). The file's first bytes say which. Loading checks that the model takes what the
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
mod error;
mod inference;
mod load_checks;
pub mod native;
mod terrain_model;
mod tract_network;

pub use common::engine::Engine;
pub use engine::EngineChoice;
pub use error::ModelError;
pub use inference::{Inference, InferenceBuffers};
pub use load_checks::PARITY_TOLERANCE;
pub use terrain_model::TerrainModel;

/// Names of the graph's input and outputs (see the training tool's exporter).
pub const INPUT: &str = "windows";
pub const PROBABILITIES: &str = "probabilities";
pub const MODALITY_WEIGHTS: &str = "modality_weights";
