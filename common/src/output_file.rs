//! Writing a file whole or not at all: into a temporary file beside it, flushed to the disk,
//! then renamed over it. A reader sees the old file or the new one, never a part; a failure
//! (a full disk, a folder removed under the run) leaves no temporary file behind and names the
//! file that failed.
//!
//! ```
//! let dir = std::env::temp_dir().join(format!("output-file-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! common::output_file::write_atomically(&dir.join("report.json"), b"{}").unwrap();
//! assert_eq!(std::fs::read(dir.join("report.json")).unwrap(), b"{}");
//! let err = common::output_file::write_atomically(&dir.join("gone/report.json"), b"{}").unwrap_err();
//! assert!(err.to_string().contains("gone/report.json.tmp: cannot create it"), "{err}");
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::io::Write;
use std::path::{Path, PathBuf};

/// A file that could not be written, named, with what was being done and why.
#[derive(Debug, thiserror::Error)]
#[error("{}: {doing}: {source}", path.display())]
pub struct OutputError {
    pub path: PathBuf,
    doing: &'static str,
    #[source]
    source: std::io::Error,
}

/// The error of `doing` on `at`, for `map_err`.
fn failed<'a>(at: &'a Path, doing: &'static str) -> impl FnOnce(std::io::Error) -> OutputError + 'a {
    move |source| OutputError {
        path: at.to_owned(),
        doing,
        source,
    }
}

/// Writes `bytes` to `path` through `path` + `.tmp`.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let mut temporary = path.as_os_str().to_owned();
    temporary.push(".tmp");
    let temporary = PathBuf::from(temporary);
    let mut file = std::fs::File::create(&temporary).map_err(failed(&temporary, "cannot create it"))?;
    let written = file
        .write_all(bytes)
        .map_err(failed(&temporary, "cannot write it"))
        .and_then(|()| {
            file.sync_all()
                .map_err(failed(&temporary, "cannot flush it to the disk"))
        })
        .and_then(|()| {
            std::fs::rename(&temporary, path).map_err(failed(path, "cannot rename the temporary file to it"))
        });
    if written.is_err() {
        // What was written of it is no file anyone should read.
        let _ = std::fs::remove_file(&temporary);
    }
    written
}
