//! A panic anywhere ends the whole process, at once.
//!
//! The robot-side binaries call [`abort_on_panic`] first thing. A panicking thread that only
//! unwound itself would leave its process running without it (a classifier whose reader is
//! gone, a launcher that no longer forwards its children's lines), which a supervisor cannot
//! tell from a healthy one. `panic = "abort"` in the release profile did the same, but cargo
//! builds test harnesses with unwinding, so every dependency was compiled twice by `cargo test
//! --release`: once for the binaries, once for the tests.

/// Prints the panic as usual, then aborts the process (exit by SIGABRT).
pub fn abort_on_panic() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        report(info);
        std::process::abort();
    }));
}

#[cfg(test)]
mod tests {
    use std::os::unix::process::ExitStatusExt;
    use std::process::Command;

    const CHILD: &str = "TERRAIN_ABORT_ON_PANIC_CHILD";

    /// Runs itself again as a child process that panics in a worker thread.
    #[test]
    fn a_panicking_thread_ends_the_whole_process() {
        if std::env::var_os(CHILD).is_some() {
            super::abort_on_panic();
            let _ = std::thread::spawn(|| panic!("the worker fails")).join();
            println!("the process went on without its worker");
            return;
        }
        let output = Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "panic::tests::a_panicking_thread_ends_the_whole_process",
            ])
            .args(["--nocapture", "--test-threads", "1"])
            .env(CHILD, "1")
            .output()
            .unwrap();
        let (stdout, stderr) = (
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr),
        );
        let abort = rustix::process::Signal::ABORT.as_raw();
        assert_eq!(output.status.signal(), Some(abort), "{stdout}\n{stderr}");
        assert!(
            stderr.contains("the worker fails"),
            "the panic is still printed: {stderr}"
        );
        assert!(!stdout.contains("went on"), "{stdout}");
    }
}
