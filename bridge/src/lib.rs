//! The robot's predictions on other machines, over Zenoh (the layer under ROS 2's rmw_zenoh,
//! dora and copper's bridges):
//!
//! - [`forward`]: on the robot, a reader of the lossy `terrain/predictions/live` service, which
//!   puts each prediction on `terrain/<robot>/predictions` and the bridge's own counts on
//!   `terrain/<robot>/health`, and answers queries for the model's classes and modalities and
//!   for the latest predictions. It never holds up the classifier: a queue between the shared
//!   memory and the network drops, and counts, what Zenoh cannot take;
//! - [`receive`]: on another machine, a Zenoh subscriber that records those predictions as the
//!   recorder logs them, with the hop's latency;
//! - [`republish`]: the way back, on another machine: the predictions and their ends of stream
//!   into that machine's own `terrain/predictions` service, for its `recorder`;
//! - [`feed`]: what those two hear of one robot, in the order its bridge sent it;
//! - [`admission`]: the checks every message passes before the far side takes it;
//! - [`message`]: the key expressions and the JSON messages, readable by any Zenoh subscriber;
//! - [`latest`]: the latest predictions of each stream, for a subscriber that joins late;
//! - [`session`]: the Zenoh options both share and the session they open;
//! - [`exposure`]: what a session reaches beyond this machine, which takes `--insecure`;
//! - [`tls`]: mutual TLS with the fleet's certificates;
//! - [`access`]: who may put, subscribe and query on the robot's keys, given mutual TLS;
//! - [`access_log`]: each peer that access control refused, by name;
//! - [`stalls`]: each link closed for a subscriber that stalled;
//! - [`traces`]: the traces of Zenoh's those two read.
//!
//! The bridge is its own binary, started by `pipeline run` when the run's configuration has a
//! `[bridge]` table: no other process links Zenoh, and a bridge that fails or dies leaves the
//! local pipeline running.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod access;
pub mod access_log;
pub mod admission;
pub mod cli;
pub mod exposure;
pub mod feed;
pub mod forward;
pub mod latest;
pub mod message;
pub mod receive;
pub mod republish;
pub mod session;
pub mod stalls;
pub mod tls;
pub mod traces;
