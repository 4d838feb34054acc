//! Who owns a run's shared-memory files, and who removes them: the prefix is the run's, its
//! files are its user's, and the last process of the run to stop removes them, unless an
//! outside client still holds them.

use iceoryx2::prelude::*;

use super::peer::{self, Peer};
use super::{Ipc, TransportError, config};

/// The run's shared memory belongs to the user who started it: every file of the prefix must
/// be this user's (another user's file there is another user's run, or a squatter), and
/// iceoryx2's management segment, which it makes readable and writable by every user (it
/// holds the domain's node counter), is narrowed to the owner.
pub(super) fn keep_to_owner(config: &Config) -> Result<(), TransportError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let prefix = config.global.prefix.to_string();
    let uid = rustix::process::getuid().as_raw();
    let failure = |file: &std::path::Path, e: std::io::Error| {
        TransportError::new(format!("could not check {}", file.display()), e)
    };
    let files = run_files(config)
        .map_err(|e| TransportError::new(format!("could not list the files of prefix {prefix:?}"), e))?;
    for file in files {
        let metadata = match std::fs::symlink_metadata(&file) {
            Ok(metadata) => metadata,
            // Removed since it was listed: a process of the run stopped.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(failure(&file, e)),
        };
        if metadata.uid() != uid {
            return Err(TransportError::refused(format!(
                "{} belongs to user {}, not to this user ({uid}): another user's files use the iceoryx2 prefix {prefix:?}; give this run its own --prefix",
                file.display(),
                metadata.uid()
            )));
        }
        let open_to_others = metadata.permissions().mode() & 0o077 != 0;
        if open_to_others && file.to_string_lossy().ends_with(".global_mgmt") {
            std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600))
                .map_err(|e| failure(&file, e))?;
        }
    }
    Ok(())
}

/// Where iceoryx2 keeps a run's shared memory; its other files live under the config's root path.
pub(super) const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// What [`clean_prefix`] found on a prefix.
#[derive(Debug)]
pub enum PrefixState {
    /// Live processes of a pipeline run use the prefix ([`Peer::is_pipeline_process`]);
    /// nothing was touched.
    InUse(Vec<Peer>),
    /// Only outside clients live there (a reader that waits for the next run, a dashboard):
    /// the resources of dead nodes were removed, and the files kept, since the clients hold
    /// them.
    Shared(Vec<Peer>),
    /// No live node: the files removed.
    Cleaned(Vec<std::path::PathBuf>),
}

/// Removes the resources of the prefix's dead nodes through iceoryx2 and, once no node of
/// exactly this prefix lives, the files they leave ([`remove_run_files`]). Live nodes are
/// left alone, and so are the files while any lives.
pub fn clean_prefix(config: &Config) -> Result<PrefixState, TransportError> {
    let prefix = config.global.prefix.to_string();
    // One listing for both: the live nodes decide, the dead ones are removed.
    let mut live = Vec::new();
    let mut dead = Vec::new();
    Node::<Ipc>::list(config, |state| {
        match state {
            NodeState::Alive(view) => live.push(peer::peer_of(&view)),
            NodeState::Dead(view) => dead.push(view),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::new(format!("could not list the nodes of prefix {prefix:?}"), e))?;
    if live.iter().any(Peer::is_pipeline_process) {
        return Ok(PrefixState::InUse(live));
    }
    for view in dead {
        view.try_remove_stale_resources().map_err(|e| {
            TransportError::new(format!("could not remove a dead node of prefix {prefix:?}"), e)
        })?;
    }
    if !live.is_empty() {
        return Ok(PrefixState::Shared(live));
    }
    remove_run_files(config)
        .map(PrefixState::Cleaned)
        .map_err(|e| TransportError::new(format!("could not remove the files of prefix {prefix:?}"), e))
}

/// Makes `config`'s prefix ready for a new run ([`clean_prefix`]): refused while a process of
/// another pipeline run lives on exactly this prefix, naming it. Outside clients that wait
/// there are no run: they stay, with their files. Another run whose prefix only starts with
/// this one (`relpx_` and `relpx_a_`) is not touched. Returns the files removed.
pub fn prepare_prefix(config: &Config) -> Result<Vec<std::path::PathBuf>, TransportError> {
    match clean_prefix(config)? {
        PrefixState::Cleaned(removed) => Ok(removed),
        PrefixState::Shared(_) => Ok(Vec::new()),
        PrefixState::InUse(live) => Err(TransportError::refused(format!(
            "the iceoryx2 prefix {:?} is in use by a live run ({}); stop it, or give this run its own --prefix",
            config.global.prefix.to_string(),
            peer::describe(&live)
        ))),
    }
}

/// Called by each process of a run once its node is gone: the last one to stop removes the
/// prefix's files (iceoryx2 leaves a management file even after a clean shutdown), so that a
/// run whose launcher was killed leaves nothing in `/dev/shm` either. While another node of the
/// prefix lives, nothing is touched. Returns the files removed.
pub fn remove_run_files_if_last(config: &Config) -> Result<Vec<std::path::PathBuf>, TransportError> {
    match clean_prefix(config)? {
        PrefixState::Cleaned(removed) => Ok(removed),
        PrefixState::InUse(_) | PrefixState::Shared(_) => Ok(Vec::new()),
    }
}

/// What a process of a run calls as it exits, once its node is gone
/// ([`remove_run_files_if_last`]). A failure to clean up is reported on stderr and leaves the
/// process's exit status alone: the launcher, or the next run of the prefix, removes the rest.
pub fn leave_prefix(process: &str, prefix: &str) {
    if let Err(e) = config(prefix).and_then(|c| remove_run_files_if_last(&c)) {
        crate::status!("{process}: warning: {e}");
    }
}

/// Whether `file_name` is a file iceoryx2 made for exactly `prefix`: the prefix, then a
/// 40-digit hex service hash or a decimal node or port id, then `_` or `.`. Files of a prefix
/// that merely starts with this one (`relpx_a_` for `relpx_`) have a letter or a short token
/// there.
pub(super) fn is_file_of_prefix(file_name: &str, prefix: &str) -> bool {
    let Some(rest) = file_name.strip_prefix(prefix) else {
        return false;
    };
    let token_end = rest.find(['_', '.']).unwrap_or(rest.len());
    let token = &rest[..token_end];
    let hash = token.len() == 40 && token.bytes().all(|b| b.is_ascii_hexdigit());
    let id = token.len() >= 16 && token.bytes().all(|b| b.is_ascii_digit());
    (hash || id) && token_end < rest.len()
}

/// Every file of the run with this prefix: the shared memory in `/dev/shm` and the
/// management files under iceoryx2's root, including what crashed processes left behind.
pub fn run_files(config: &Config) -> std::io::Result<Vec<std::path::PathBuf>> {
    let prefix = config.global.prefix.to_string();
    let root = std::path::PathBuf::from(config.global.root_path().to_string());
    let mut files = Vec::new();
    let mut pending = vec![std::path::PathBuf::from(SHARED_MEMORY_DIR), root];
    while let Some(dir) = pending.pop() {
        let entries = match std::fs::read_dir(&dir) {
            Ok(entries) => entries,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let path = entry.path();
            if entry.file_type()?.is_dir() {
                if dir != std::path::Path::new(SHARED_MEMORY_DIR) {
                    pending.push(path);
                }
            } else if is_file_of_prefix(&entry.file_name().to_string_lossy(), &prefix) {
                files.push(path);
            }
        }
    }
    Ok(files)
}

/// Removes every file of the run with this prefix ([`run_files`]): iceoryx2 leaves its
/// management files even after a clean shutdown. Call it only once no process of the run is
/// alive. Returns the files removed.
pub fn remove_run_files(config: &Config) -> std::io::Result<Vec<std::path::PathBuf>> {
    let mut removed = Vec::new();
    for path in run_files(config)? {
        match std::fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    Ok(removed)
}
