//! The names of a run's MCAP recording: one file, or a set the recorder went on in as the run
//! grew long (`run.mcap`, `run_1.mcap`, `run_2.mcap`, ...), which a replay reads in order.
//!
//! ```
//! use std::path::Path;
//! use common::recording_files::split_path;
//!
//! assert_eq!(split_path(Path::new("runs/a/run.mcap"), 0), Path::new("runs/a/run.mcap"));
//! assert_eq!(split_path(Path::new("runs/a/run.mcap"), 2), Path::new("runs/a/run_2.mcap"));
//! ```

use std::path::{Path, PathBuf};

/// The `n`th file of the recording whose first file is `first`; the first is `first` itself.
pub fn split_path(first: &Path, n: usize) -> PathBuf {
    if n == 0 {
        return first.to_owned();
    }
    let stem = first
        .file_stem()
        .map_or_else(Default::default, |s| s.to_string_lossy().into_owned());
    first.with_file_name(format!("{stem}_{n}.mcap"))
}

/// The files of the recording whose first file is `first`: it, then each next one that
/// exists, up to the first missing.
pub fn recording_set(first: &Path) -> Vec<PathBuf> {
    let mut files = vec![first.to_owned()];
    while let Some(next) = Some(split_path(first, files.len())).filter(|p| p.exists()) {
        files.push(next);
    }
    files
}
