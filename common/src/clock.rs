//! The one clock every process of the pipeline stamps its messages with.

/// Nanoseconds of `CLOCK_MONOTONIC`.
///
/// `std::time::Instant` cannot be sent to another process (its epoch is opaque), while
/// `CLOCK_MONOTONIC` is one system-wide clock on Linux: a timestamp taken by the publisher can
/// be subtracted from one taken by the classifier. It never jumps with wall-clock changes.
pub fn monotonic_ns() -> u64 {
    nanoseconds(rustix::time::clock_gettime(rustix::time::ClockId::Monotonic))
}

/// CPU time this process has used so far (every thread, user and system), in nanoseconds: the
/// share of a core a process takes is this over the wall time.
pub fn process_cpu_ns() -> u64 {
    nanoseconds(rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime))
}

/// A reading of a clock that never goes below zero (the monotonic clock, a CPU clock).
fn nanoseconds(time: rustix::time::Timespec) -> u64 {
    time.tv_sec as u64 * 1_000_000_000 + time.tv_nsec as u64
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

    #[test]
    fn cpu_time_grows_with_work_and_not_with_sleep() {
        let before = super::process_cpu_ns();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let slept = super::process_cpu_ns() - before;
        let started = std::time::Instant::now();
        let mut x = 0u64;
        while started.elapsed() < std::time::Duration::from_millis(50) {
            x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(7));
        }
        let worked = super::process_cpu_ns() - before - slept;
        assert!(slept < 25_000_000, "{slept} ns of CPU in a 50 ms sleep");
        assert!(worked > 25_000_000, "{worked} ns of CPU in 50 ms of work");
    }
}
