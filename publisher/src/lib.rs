//! The publisher: replays a multi-stream sensor source into iceoryx2 shared memory, one
//! message per reading, written in place in shared memory (loan, write, send), then a wake-up
//! for the readers.
//!
//! - [`cli`]: the command line (`publisher --help`);
//! - [`options`]: what to replay and how, declared once for the publisher, the launcher and a
//!   run's TOML file;
//! - [`source`]: what is sent: the synthetic four-foot stream, a data set's windows stitched
//!   into streams, BorealTC runs, QCAT trials, an MCAP recording, or a live Net F/T sensor;
//! - [`perturbation`]: bias and noise for the robustness experiments;
//! - [`replay`]: the handshake, pacing (real time, faster, or as fast as the readers take it),
//!   and the end-of-stream messages.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod cli;
pub mod options;
pub mod perturbation;
pub mod replay;
pub mod source;
