//! The data the pipeline replays and the offline tool trains on.
//!
//! - [`synthetic`]: the built-in physical F/T stream of a trotting quadruped on eight terrains;
//! - [`dataset_files`]: data sets on disk (numpy archives + manifest) and the `--data` argument;
//! - [`published`]: readers for BorealTC, PUTany and QCAT in their published formats;
//! - [`folds`]: cross-validation folds over partitions, steps or whole recordings;
//! - [`nearest_centroid`]: the simplest classifier, a yardstick for how hard a data set is.
//!
//! The types these produce (windows, splits, modalities, normalisation) are `common`'s, so a
//! model trained on them runs on the robot without this crate: the classifier and the recorder
//! do not link it.

// Robot-side: the publisher links it (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod dataset_files;
pub mod folds;
pub mod nearest_centroid;
pub mod published;
pub mod synthetic;
