//! The launcher: one run of publisher, classifier and recorder, each its own process, over
//! shared memory with the run's own iceoryx2 prefix.
//!
//! - [`config`]: the TOML file and the processes' arguments;
//! - [`supervisor`]: start in order (readers first), wait for readiness, supervise, stop,
//!   remove the run's files, read the report;
//! - [`probe`]: a bare iceoryx2 hop between two processes, the yardstick of the overhead;
//! - [`mod@bench`]: latency in real time, the bare hop, `--max` throughput, standalone inference;
//! - [`load`]: the same real-time run at loads of up to 64 streams and other rates;
//! - [`mod@stress`]: the kill storm, a random process of a run SIGKILLed at a random moment and
//!   what it left checked;
//! - [`mod@soak`]: a long run at real time, its losses, memory and latency drift measured;
//! - [`watch`]: an outside reader of a run's predictions, lossy by default, declared on demand.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod bench;
pub mod config;
pub mod load;
pub mod probe;
pub mod soak;
pub mod stress;
pub mod supervisor;
pub mod watch;
mod watched_run;
