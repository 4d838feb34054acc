//! Opening a file a user names as input (a model, a data set, a recording, a launch file,
//! a certificate) without hanging on one that is not a file: a FIFO blocks `open` until a
//! writer comes, and a read of a device may never end, neither of which SIGINT could
//! interrupt. Such a path is refused at once.
//!
//! ```
//! let err = common::input_file::read("/dev/null").unwrap_err();
//! assert_eq!(err.to_string(), "not a regular file (a character device)");
//! ```

use std::fs::{File, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// Opens `path` for reading if it is a regular file (or a link to one).
pub fn open(path: impl AsRef<Path>) -> io::Result<File> {
    // Non-blocking, the open of a FIFO returns at once; the flag means nothing for the
    // regular file that is all this lets through.
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(rustix::fs::OFlags::NONBLOCK.bits() as i32)
        .open(path)?;
    let kind = file.metadata()?.file_type();
    if kind.is_file() {
        return Ok(file);
    }
    let what = if kind.is_dir() {
        "a directory"
    } else if kind.is_fifo() {
        "a FIFO"
    } else if kind.is_char_device() {
        "a character device"
    } else if kind.is_block_device() {
        "a block device"
    } else if kind.is_socket() {
        "a socket"
    } else {
        "not a file"
    };
    Err(io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("not a regular file ({what})"),
    ))
}

/// The whole of the regular file `path`.
pub fn read(path: impl AsRef<Path>) -> io::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    open(path)?.read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// The whole of the regular file `path`, as UTF-8 text.
pub fn read_to_string(path: impl AsRef<Path>) -> io::Result<String> {
    let mut text = String::new();
    open(path)?.read_to_string(&mut text)?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fifo_without_a_writer_is_refused_at_once_and_a_file_is_read() {
        let dir = std::env::temp_dir().join(format!("input-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("fifo");
        let _ = std::fs::remove_file(&fifo);
        rustix::fs::mkfifoat(rustix::fs::CWD, &fifo, rustix::fs::Mode::from_raw_mode(0o600)).unwrap();
        assert_eq!(
            read(&fifo).unwrap_err().to_string(),
            "not a regular file (a FIFO)"
        );
        assert_eq!(
            read_to_string(&dir).unwrap_err().to_string(),
            "not a regular file (a directory)"
        );
        std::fs::write(dir.join("text"), "abc").unwrap();
        assert_eq!(read_to_string(dir.join("text")).unwrap(), "abc");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
