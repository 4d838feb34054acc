//! A file of the run removed (or replaced) under the recorder while it runs, with its folder
//! perhaps: the open file still holds every byte written, and is copied back to its path.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::os::unix::fs::MetadataExt;
use std::path::Path;

/// Writes the first `len` bytes of `open` back to `path` if `path` no longer is that file,
/// re-creating its folder if needed; returns the bytes written back, `None` when `path` still
/// is `open`.
pub fn write_back(open: &File, path: &Path, len: u64) -> std::io::Result<Option<u64>> {
    let held = open.metadata()?;
    match std::fs::metadata(path) {
        Ok(on_disk) if (on_disk.dev(), on_disk.ino()) == (held.dev(), held.ino()) => return Ok(None),
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut copy = File::create(path)?;
    let mut source = open;
    source.seek(SeekFrom::Start(0))?;
    let written = std::io::copy(&mut source.take(len), &mut copy)?;
    copy.sync_all()?;
    Ok(Some(written))
}
