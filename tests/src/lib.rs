//! Helpers of the end-to-end tests: the workspace's binaries, isolated prefixes, processes
//! that are killed if a test fails half-way, and a look at what a run left in shared memory.
//!
//! The binaries are the workspace's, in the test executable's profile (they sit two
//! directories above it), built by [`binary`] when this package's tests run alone.

pub mod fleet;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

/// The repository root (models, fixtures).
pub fn repository() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the repository")
        .to_owned()
}

/// The shipped model.
pub fn shipped_model() -> PathBuf {
    repository().join("models/haptr2-light.onnx")
}

/// A binary of the workspace, built for this test run. `cargo test --workspace` has built
/// them all (each process crate has command-line tests of its own); `cargo test -p e2e` has
/// not, so the first call builds the workspace's binaries in the same profile when one is
/// missing. Run alone, these tests take the binaries already in `target/` as they are: always
/// rebuilding them here would rebuild the dependencies, since `cargo build` unifies features
/// without the dev-dependencies that `cargo test` builds with.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable has a path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>");
    let path = dir.join(name);
    if !path.is_file() {
        build_binaries(dir);
    }
    assert!(
        path.is_file(),
        "{} is missing after building the workspace's binaries",
        path.display()
    );
    path
}

/// `cargo build --workspace --bins` in the profile whose output directory is `dir`, once per
/// test process.
fn build_binaries(dir: &Path) {
    static BUILT: std::sync::Once = std::sync::Once::new();
    BUILT.call_once(|| {
        let profile = dir.file_name().and_then(|n| n.to_str()).unwrap_or("debug");
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut build = Command::new(cargo);
        build
            .args(["build", "--workspace", "--bins"])
            .current_dir(repository());
        if profile != "debug" {
            build.args(["--profile", profile]);
        }
        let status = build.status().expect("cargo runs");
        assert!(
            status.success(),
            "cargo build --workspace --bins --profile {profile}: {status}"
        );
    });
}

/// The Python of the clients' virtual environment, with iceoryx2's Python binding
/// (`clients/python/setup-venv.sh`, which `.ci/run` runs first), made beside the binaries
/// when missing.
pub fn clients_python() -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable has a path");
    let target = exe
        .parent()
        .and_then(Path::parent)
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>");
    let venv = target.join("python-clients");
    let setup = Command::new(repository().join("clients/python/setup-venv.sh"))
        .arg(&venv)
        .status()
        .expect("clients/python/setup-venv.sh runs");
    assert!(
        setup.success(),
        "clients/python/setup-venv.sh {}: {setup}",
        venv.display()
    );
    venv.join("bin/python")
}

/// `pipeline run --publisher external` on `prefix` into `out`, started and waiting for the
/// outside writer.
pub fn run_waiting_for_an_outside_writer(prefix: &str, out: &Path) -> Process {
    let out = out.to_str().expect("a UTF-8 path");
    let mut run = Process::start(
        "pipeline",
        &["run", "--prefix", prefix, "--out", out, "--publisher", "external"],
        prefix,
    );
    run.wait_for_line("waiting for an outside writer", Duration::from_secs(60));
    run
}

/// A child process (not one of the workspace's binaries) killed however the test ends.
pub struct KilledOnDrop(pub Child);

impl Drop for KilledOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A prefix no other test (or run) uses.
pub fn unique_prefix(test: &str) -> String {
    // Tests of one executable run side by side and may share a name: a count tells them apart.
    static MADE: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("trne2e_{test}_{}_{n}_", std::process::id())
}

/// A scratch directory, emptied first.
pub fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("terrain-e2e-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Files in /dev/shm with this prefix.
pub fn shared_memory_files(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|entries| {
            entries
                .filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|name| name.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// Removes whatever a run of this prefix left (for tests that start processes by hand).
pub fn remove_run_files(prefix: &str) {
    let config = common::transport::config(prefix).unwrap();
    common::transport::remove_run_files(&config).unwrap();
}

/// Removes the prefix's files when dropped, so that a test that fails half-way leaves none
/// either. Create it before the test's processes: it is then dropped after them.
pub struct RunFiles(pub String);

impl Drop for RunFiles {
    fn drop(&mut self) {
        if let Ok(config) = common::transport::config(&self.0) {
            let _ = common::transport::remove_run_files(&config);
        }
    }
}

/// A child process that is killed when dropped, with its stderr collected line by line.
pub struct Process {
    pub name: String,
    child: Child,
    stderr: Receiver<String>,
    pub stderr_lines: Vec<String>,
}

impl Process {
    pub fn start(name: &str, args: &[&str], prefix: &str) -> Self {
        Self::start_with_stdout(name, args, prefix, Stdio::null())
    }

    /// [`Process::start`] with the process's stdout into a file.
    pub fn start_writing(name: &str, args: &[&str], prefix: &str, stdout: &Path) -> Self {
        let file = std::fs::File::create(stdout).unwrap_or_else(|e| panic!("{}: {e}", stdout.display()));
        Self::start_with_stdout(name, args, prefix, Stdio::from(file))
    }

    fn start_with_stdout(name: &str, args: &[&str], prefix: &str, stdout: Stdio) -> Self {
        let mut child = Command::new(binary(name))
            .args(args)
            .current_dir(repository())
            .env(common::transport::PREFIX_ENV, prefix)
            .stdout(stdout)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (sender, stderr) = channel();
        let pipe = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                eprintln!("    | {line}");
                if sender.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            name: name.to_owned(),
            child,
            stderr,
            stderr_lines: Vec::new(),
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    fn collect(&mut self) {
        self.stderr_lines.extend(self.stderr.try_iter());
    }

    /// Waits for a stderr line containing `needle`; returns it.
    pub fn wait_for_line(&mut self, needle: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        if let Some(line) = self.stderr_lines.iter().find(|l| l.contains(needle)) {
            return line.clone();
        }
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stderr.recv_timeout(left.max(Duration::from_millis(1))) {
                Ok(line) => {
                    self.stderr_lines.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(_) => panic!(
                    "{} printed no line with {needle:?} within {timeout:?}:\n{}",
                    self.name,
                    self.stderr_lines.join("\n")
                ),
            }
            assert!(
                Instant::now() < deadline,
                "{} printed no line with {needle:?} within {timeout:?}",
                self.name
            );
        }
    }

    /// Waits for the exit; kills the process and fails the test after `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // The reader thread ends with the pipe; give it a moment to pass the last lines.
                std::thread::sleep(Duration::from_millis(50));
                self.collect();
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "{} did not exit within {timeout:?}",
                self.name
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn signal(&self, signal: rustix::process::Signal) {
        rustix::process::kill_process(rustix::process::Pid::from_child(&self.child), signal).unwrap();
    }

    pub fn stderr_text(&mut self) -> String {
        self.collect();
        self.stderr_lines.join("\n")
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Sends SIGKILL to a process that is not a child of the test.
pub fn kill(pid: u32) {
    send_signal(pid, rustix::process::Signal::KILL);
}

pub fn send_signal(pid: u32, signal: rustix::process::Signal) {
    let pid = rustix::process::Pid::from_raw(pid as i32).expect("a pid is positive");
    rustix::process::kill_process(pid, signal).unwrap();
}

/// A window's first and last readings, class and probabilities, as the recorder logged them.
pub type LoggedWindow = (u64, u64, String, Vec<f32>);

/// The recorder's log, per `(stream, window)`.
pub fn logged_windows(out: &Path) -> BTreeMap<(u64, u64), LoggedWindow> {
    std::fs::read_to_string(out.join("predictions.jsonl"))
        .unwrap()
        .lines()
        .map(|line| {
            let p: serde_json::Value = serde_json::from_str(line).unwrap();
            let probabilities = p["probabilities"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap() as f32)
                .collect();
            (
                (p["stream"].as_u64().unwrap(), p["window"].as_u64().unwrap()),
                (
                    p["first_sample"].as_u64().unwrap(),
                    p["last_sample"].as_u64().unwrap(),
                    p["class"].as_str().unwrap().to_owned(),
                    probabilities,
                ),
            )
        })
        .collect()
}

/// Parses a run's report.json.
pub fn read_report(dir: &Path) -> serde_json::Value {
    let path = dir.join("report.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// A TCP port of 127.0.0.1 that nothing listens on now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("a port of 127.0.0.1")
        .local_addr()
        .expect("a bound listener has an address")
        .port()
}

/// A run's predictions, window for window: what must not change when its readings are
/// replayed.
pub fn predictions_of(out: &Path) -> Vec<(u64, u64, u64, u64, String, Vec<f64>)> {
    let text = std::fs::read_to_string(out.join("predictions.jsonl")).unwrap();
    let mut predictions: Vec<_> = text
        .lines()
        .map(|line| {
            let p: serde_json::Value = serde_json::from_str(line).unwrap();
            let n = |key: &str| p[key].as_u64().unwrap();
            let probabilities = p["probabilities"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            (
                n("stream"),
                n("window"),
                n("first_sample"),
                n("last_sample"),
                p["class"].as_str().unwrap().to_owned(),
                probabilities,
            )
        })
        .collect();
    // Streams interleave in arrival order; each stream's own order is the window order.
    predictions.sort_by_key(|p| (p.0, p.1));
    predictions
}

/// `pipeline run --prefix PREFIX ARGS...` to its end, which must be a success: its stderr.
pub fn run_to_completion(prefix: &str, args: &[&str]) -> String {
    let mut run = Process::start(
        "pipeline",
        &[&["run", "--prefix", prefix][..], args].concat(),
        prefix,
    );
    let status = run.wait(Duration::from_secs(300));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");
    stderr
}
