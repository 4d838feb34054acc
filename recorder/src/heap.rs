//! The recorder's heap over a long recording.
//!
//! Every file of a recording set ([`crate::mcap_recording::Split`]) has its own MCAP writer,
//! and each writer its own zstd compression context of about a megabyte, freed when the file
//! is finished. glibc's malloc serves a block that large by `mmap` until one such block is
//! freed, and then raises its mmap threshold to that block's size (the "dynamic threshold"),
//! so that every later context comes from the heap, where the blocks allocated meanwhile
//! split the freed space: the recorder's resident memory grew by a megabyte or more at each
//! new file of a long run. A fixed threshold keeps blocks of 128 KiB and more out of the heap,
//! mapped when allocated and unmapped when freed.

/// glibc's own default threshold, made fixed: setting it turns the dynamic adjustment off.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: libc::c_int = 128 * 1024;

/// Fixes glibc's mmap threshold (see the module's documentation); nothing elsewhere. Calling
/// it again changes nothing.
pub fn map_large_blocks() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt takes plain integers and changes only malloc's parameters, under
    // malloc's own lock; no memory is touched.
    unsafe {
        // It returns 0 on an invalid parameter, which M_MMAP_THRESHOLD and this value are
        // not; the recorder works either way, only with a heap that may grow.
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
    }
}
