//! The one clock every process of the pipeline stamps its messages with.

/// Nanoseconds of `CLOCK_MONOTONIC`.
///
/// `std::time::Instant` cannot be sent to another process (its epoch is opaque), while
/// `CLOCK_MONOTONIC` is one system-wide clock on Linux: a timestamp taken by the publisher can
/// be subtracted from one taken by the classifier. It never jumps with wall-clock changes.
pub fn monotonic_ns() -> u64 {
    let now = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    // tv_sec and tv_nsec of the monotonic clock are never negative.
    now.tv_sec as u64 * 1_000_000_000 + now.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn monotonic_clock_never_goes_back() {
        let a = super::monotonic_ns();
        let b = super::monotonic_ns();
        assert!(b >= a);
        assert!(a > 0);
    }
}
