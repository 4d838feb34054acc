//! The shared vocabulary of the terrain perception pipeline.
//!
//! - [`messages`]: what crosses shared memory between publisher, classifier and recorder;
//! - [`clock`]: the system-wide clock those messages are stamped with;
//! - [`synthetic`]: the built-in physical F/T stream of a trotting quadruped on eight terrains;
//! - [`dataset`]: labelled windows, splits, modalities and normalisation statistics;
//! - [`dataset_files`]: data sets on disk (numpy archives + manifest) and the `--data` argument;
//! - [`published`]: readers for BorealTC, PUTany and QCAT in their published formats;
//! - [`folds`]: cross-validation folds over partitions, steps or whole recordings;
//! - [`segmentation`]: contact windows (and fixed sliding windows) from a continuous stream;
//! - [`metrics`]: Acc, Acc_min, confusion matrices and latency summaries, as JSON and Markdown;
//! - [`model`]: what a model file declares about itself (classes, channels, window);
//! - [`nearest_centroid`]: the simplest classifier, a yardstick for how hard a data set is;
//! - [`transport`]: the iceoryx2 services the processes talk over, opened the same way by all;
//! - [`mod@panic`]: a panic ends the whole process, as a supervisor expects.
//!
//! Nothing here links a training framework: the robot-side binaries depend on this crate.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod clock;
pub mod dataset;
pub mod dataset_files;
pub mod engine;
pub mod error;
pub mod folds;
pub mod messages;
pub mod metrics;
pub mod model;
pub mod nearest_centroid;
pub mod panic;
pub mod published;
pub mod segmentation;
pub mod synthetic;
pub mod transport;

pub use error::InvalidParameter;
