//! The recorder: subscribes to the classifier's predictions, logs each one as it arrives, and
//! reports at the end of the stream.
//!
//! - [`cli`]: the command line (`recorder --help`);
//! - [`log`]: the append-only `predictions.jsonl`;
//! - [`report`]: `report.json` and `report.md` (Acc, Acc_min, confusion, accounting, latency);
//! - [`run`]: the process around them.

// Robot side: an unwrap or expect outside tests claims it cannot fail and says why in its
// message (clippy.toml allows them in tests).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod cli;
pub mod log;
pub mod report;
pub mod run;
