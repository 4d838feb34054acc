//! Readers for the published data sets, each in its own distribution format:
//!
//! - [`borealtc`]: BorealTC's per-run IMU and wheel CSV files (real robot data);
//! - [`putany`]: PUTany's Python pickle of numpy arrays;
//! - [`qcat`]: QCAT's per-terrain-and-speed CSV files.
//!
//! Each gives every window pooled with the published protocol's fold units
//! ([`crate::folds::PooledWindows`]); a bad file is refused with its path, line or key.

pub mod borealtc;
mod csv_columns;
mod pickle;
pub mod putany;
pub mod qcat;
