//! The shared vocabulary of the terrain perception pipeline.
//!
//! - [`messages`]: what crosses shared memory between publisher, classifier and recorder;
//! - [`console`]: status lines that survive a launcher gone from the other end of the pipe;
//! - [`clock`]: the system-wide clock those messages are stamped with;
//! - [`ft_sensor`]: the channel layout of a foot's six-axis force/torque sensor;
//! - [`dataset`]: labelled windows, splits, modalities and normalisation statistics;
//! - [`segmentation`]: contact windows (and fixed sliding windows) from a continuous stream;
//! - [`run_report`]: the run report's schema, which the recorder writes and the tools read;
//! - [`metrics`]: Acc, Acc_min, confusion matrices and latency summaries, as JSON and Markdown;
//! - [`model`]: what a model file declares about itself (classes, channels, window);
//! - [`model_file`]: that declaration read from a model file, without loading the model;
//! - [`input_file`]: a file a user names as input, refused at once if it is none (a FIFO);
//! - [`output_file`]: a file written whole or not at all;
//! - [`transport`]: the iceoryx2 services the processes talk over, opened the same way by all;
//! - [`prediction_gaps`]: what a reader of the lossy live predictions missed;
//! - [`random`]: seeded random draws that give the same bits on every machine;
//! - [`recording_files`]: the names of a run's MCAP recording, one file or a set;
//! - [`mod@panic`]: a panic ends the whole process, as a supervisor expects;
//! - [`placement`]: a process pinned to CPUs, scheduled `SCHED_FIFO`, its memory locked.
//!
//! Every robot-side binary links this crate, so it holds no training framework and no file
//! reader a robot does not need: the synthetic stream, the data set files and the published
//! readers are in `terrain-data`, which only the publisher and the offline tool link.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod clock;
pub mod console;
pub mod dataset;
pub mod engine;
pub mod error;
pub mod ft_sensor;
pub mod input_file;
pub mod messages;
pub mod metrics;
pub mod model;
pub mod model_file;
pub mod output_file;
pub mod panic;
pub mod placement;
pub mod prediction_gaps;
pub mod random;
pub mod recording_files;
pub mod run_report;
pub mod segmentation;
pub mod transport;

pub use error::InvalidParameter;
