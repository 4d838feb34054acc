//! The recorder: subscribes to the classifier's predictions, logs each one as it arrives, and
//! reports at the end of the stream.
//!
//! - [`cli`]: the command line (`recorder --help`);
//! - [`heap`]: the allocator's setting that keeps a long recording's memory flat;
//! - [`log`]: the append-only `predictions.jsonl`;
//! - [`accumulator`]: the predictions counted and scored as they arrive, and the run report
//!   (`common::run_report`: Acc, Acc_min, confusion, accounting, latency) made of them;
//! - [`contact_tally`]: which true contacts had a window, in bounded memory;
//! - [`mcap_recording`]: `run.mcap`, the predictions (and readings) for Foxglove and rosbag2's
//!   tools;
//! - [`publisher_runs`]: the account of every publisher run and stream, and why a report is
//!   incomplete;
//! - [`run`]: the process around them;
//! - [`write_back`]: a file of the run removed under it, written back from the open file.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod accumulator;
pub mod cli;
pub mod contact_tally;
pub mod heap;
pub mod log;
pub mod mcap_recording;
pub mod publisher_runs;
pub mod run;
pub mod write_back;
