//! The recorder: subscribes to the classifier's predictions, logs each one as it arrives, and
//! reports at the end of the stream.
//!
//! - [`cli`]: the command line (`recorder --help`);
//! - [`log`]: the append-only `predictions.jsonl`;
//! - [`report`]: `report.json` and `report.md` (Acc, Acc_min, confusion, accounting, latency);
//! - [`run`]: the process around them.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod cli;
pub mod log;
pub mod report;
pub mod run;
