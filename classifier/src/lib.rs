//! The classifier: per-stream contact segmentation (or sliding windows, as the model asks),
//! inference of an ONNX model file through tract, one prediction per window, latency per
//! stage in HdrHistograms.
//!
//! - [`cli`]: the command line (`classifier --help`);
//! - [`windower`]: contact or sliding windows, configured from the model's metadata;
//! - [`engine`]: readings in, predictions out, no transport (tested without shared memory);
//! - [`run`]: the process around the engine: iceoryx2 topics, WaitSet, status, summary.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod cli;
pub mod engine;
pub mod run;
pub mod windower;
