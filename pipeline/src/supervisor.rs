//! Starting, watching and stopping the three processes of a run.

use std::io::{BufRead, BufReader};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::run_report::RunReport;
use common::transport::{self, PREFIX_ENV};
use crossbeam::channel::{Receiver, Sender, unbounded};

use crate::config::PipelineConfig;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("{path}: {reason}")]
    Binary { path: PathBuf, reason: String },
    #[error("{0}")]
    Start(String),
    #[error("{0}")]
    Died(String),
    #[error("{0}")]
    Setup(String),
}

/// What a run produced.
#[derive(Debug)]
pub struct RunOutcome {
    pub prefix: String,
    pub out: PathBuf,
    pub report: RunReport,
    /// From the publisher's first reading to the recorder's report.
    pub streaming: Duration,
    /// Shared-memory files of the run removed at the end.
    pub files_removed: usize,
    /// Outside clients still attached to the prefix at the end: the files stay theirs.
    pub clients_attached: Vec<transport::Peer>,
    /// Stopped by a stop request (Ctrl-C) before the source's end.
    pub interrupted: bool,
    /// As the classifier reported when it stopped.
    pub classifier_peak_resident_kib: Option<u64>,
    /// The classifier's CPU time, as it reported when it stopped.
    pub classifier_cpu_seconds: Option<f64>,
}

/// The processes of a run: this executable again, in the role of each process
/// (`pipeline publisher ...` is the `publisher` binary, from the same library), so that a run
/// needs nothing but the launcher to be built.
pub fn launcher_executable() -> Result<PathBuf, LaunchError> {
    std::env::current_exe().map_err(|e| LaunchError::Setup(format!("cannot find this executable: {e}")))
}

/// A fresh prefix for a run of this launcher.
pub fn fresh_prefix() -> String {
    format!(
        "trn{}_{}_",
        std::process::id(),
        common::clock::monotonic_ns() % 1_000_000
    )
}

/// "exited with status 1", "killed by signal 9 (SIGKILL)".
pub fn describe_exit(status: ExitStatus) -> String {
    if let Some(code) = status.code() {
        return format!("exited with status {code}");
    }
    let signal = status.signal().unwrap_or(0);
    let name = match signal {
        1 => " (SIGHUP)",
        2 => " (SIGINT)",
        6 => " (SIGABRT)",
        9 => " (SIGKILL)",
        11 => " (SIGSEGV)",
        15 => " (SIGTERM)",
        _ => "",
    };
    format!("killed by signal {signal}{name}")
}

/// Names a process that died, on stderr at once (stopping the others takes up to their
/// grace), and returns the same words for the run's error.
fn announce_death(name: &str, pid: u32, status: ExitStatus, when: &str) -> String {
    let message = format!("{name} (pid {pid}) {} {when}", describe_exit(status));
    eprintln!("pipeline: {message}; stopping the others");
    message
}

enum Event {
    Ready(&'static str),
    /// A `summary {json}` line a process printed when it stopped.
    Summary(&'static str, String),
}

struct Managed {
    name: &'static str,
    child: Child,
    exit: Option<ExitStatus>,
    /// Forwards the process's stdout; ends when the process does.
    stdout: Option<std::thread::JoinHandle<()>>,
}

impl Managed {
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none() {
            self.exit = self.child.try_wait().ok().flatten();
        }
        self.exit
    }

    fn signal(&self, signal: rustix::process::Signal) {
        if self.exit.is_none() {
            // The process may have exited since the last poll; then there is nothing to stop.
            let _ = rustix::process::kill_process(rustix::process::Pid::from_child(&self.child), signal);
        }
    }

    /// SIGINT (every process ends cleanly on it), then SIGKILL after `grace`.
    fn stop(&mut self, grace: Duration) {
        self.signal(rustix::process::Signal::INT);
        let deadline = Instant::now() + grace;
        while self.poll().is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        if self.poll().is_none() {
            eprintln!(
                "pipeline: {} did not stop within {grace:?}; killing it",
                self.name
            );
            self.signal(rustix::process::Signal::KILL);
            self.exit = self.child.wait().ok();
        }
    }
}

/// The running processes of one run.
struct Run {
    prefix: String,
    executable: PathBuf,
    processes: Vec<Managed>,
    events: (Sender<Event>, Receiver<Event>),
}

impl Run {
    /// Starts this executable in the role `name` and waits until it is ready.
    fn start(
        &mut self,
        name: &'static str,
        args: &[String],
        ready_timeout: Duration,
    ) -> Result<(), LaunchError> {
        let role: Vec<String> = std::iter::once(name.to_owned())
            .chain(args.iter().cloned())
            .collect();
        self.start_program(name, &self.executable.clone(), &role, ready_timeout)
    }

    /// Starts `program` with `args` as the process `name` and waits until it is ready.
    #[expect(clippy::expect_used, reason = "the command above pipes stdout")]
    fn start_program(
        &mut self,
        name: &'static str,
        program: &std::path::Path,
        args: &[String],
        ready_timeout: Duration,
    ) -> Result<(), LaunchError> {
        let launcher = rustix::process::getpid();
        let mut command = Command::new(program);
        command
            .args(args)
            .env(PREFIX_ENV, &self.prefix)
            .stdout(Stdio::piped())
            // Its own process group: a Ctrl-C in the terminal reaches the launcher only, which
            // then stops the run in order (publisher first, so every stream gets its end).
            .process_group(0);
        // If the launcher dies (even by SIGKILL), its processes get SIGTERM and end cleanly
        // rather than run on unsupervised.
        // SAFETY: the closure runs in the forked child before exec and only makes the prctl
        // and getppid system calls, which are async-signal-safe.
        unsafe {
            command.pre_exec(move || {
                rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))?;
                // The launcher may have died between fork and prctl.
                if rustix::process::getppid() != Some(launcher) {
                    return Err(std::io::Error::other("the launcher is gone"));
                }
                Ok(())
            });
        }
        let mut child = command.spawn().map_err(|e| LaunchError::Binary {
            path: program.to_owned(),
            reason: format!("cannot start it as the {name}: {e}"),
        })?;
        eprintln!("pipeline: started {name} (pid {})", child.id());
        let stdout = child.stdout.take().expect("stdout was piped");
        let sender = self.events.0.clone();
        let forward = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                // The launcher outlives its processes, so the receiver is still there.
                if line == "ready" {
                    let _ = sender.send(Event::Ready(name));
                } else if let Some(json) = line.strip_prefix("summary ") {
                    let _ = sender.send(Event::Summary(name, json.to_owned()));
                } else {
                    println!("{line}");
                }
            }
        });
        self.processes.push(Managed {
            name,
            child,
            exit: None,
            stdout: Some(forward),
        });
        let started = Instant::now();
        loop {
            if let Ok(Event::Ready(ready)) = self.events.1.recv_timeout(Duration::from_millis(20))
                && ready == name
            {
                return Ok(());
            }
            // Any process of the run, not only this one: a classifier that dies while the
            // publisher waits for it would otherwise be blamed on the publisher's timeout.
            // A dead bridge is left out (and named by the supervision); only its own start fails.
            if let Some((dead, pid, status)) = self
                .processes
                .iter_mut()
                .filter(|p| p.name != BRIDGE || name == BRIDGE)
                .find_map(|p| p.poll().map(|status| (p.name, p.child.id(), status)))
            {
                let when = if dead == name {
                    "during start-up".to_owned()
                } else {
                    format!("while the {name} was starting")
                };
                let when = format!("{when} (its message is above)");
                // The bridge's failure stops nothing: its caller names it, once.
                let message = if dead == BRIDGE {
                    format!("{dead} (pid {pid}) {} {when}", describe_exit(status))
                } else {
                    announce_death(dead, pid, status, &when)
                };
                return Err(LaunchError::Start(message));
            }
            if started.elapsed() > ready_timeout {
                return Err(LaunchError::Start(format!(
                    "{name} was not ready within {ready_timeout:?}"
                )));
            }
        }
    }

    fn get(&mut self, name: &str) -> Option<&mut Managed> {
        self.processes.iter_mut().find(|p| p.name == name)
    }

    /// Stops what still runs, publisher first, and collects the summaries they printed. A
    /// process that was running and did not end cleanly on the stop request (killed meanwhile,
    /// or killed after its grace) is named: its death, for the run's error.
    fn stop_all(&mut self) -> (Vec<(&'static str, String)>, Option<String>) {
        let mut failure = None;
        // The bridge last: it forwards every prediction the classifier sent.
        for name in ["publisher", "classifier", "recorder", BRIDGE] {
            if let Some(p) = self.get(name) {
                let was_running = p.poll().is_none();
                p.stop(Duration::from_secs(3));
                let failed = p.exit.filter(|s| was_running && !s.success());
                if let Some(status) = failed.filter(|_| name == BRIDGE) {
                    eprintln!(
                        "pipeline: warning: the bridge (pid {}) {} while stopping; the local run is not affected",
                        p.child.id(),
                        describe_exit(status)
                    );
                } else if let Some(status) = failed {
                    let death = announce_death(p.name, p.child.id(), status, "while stopping");
                    failure.get_or_insert(death);
                }
                if let Some(forward) = p.stdout.take() {
                    let _ = forward.join();
                }
            }
        }
        let summaries = self
            .events
            .1
            .try_iter()
            .filter_map(|event| match event {
                Event::Summary(name, json) => Some((name, json)),
                Event::Ready(_) => None,
            })
            .collect();
        (summaries, failure)
    }
}

/// Runs the pipeline of `config` to the end of its stream (or until `stop` is set), then
/// stops every process, removes the run's shared-memory files and reads the report.
pub fn run_pipeline(config: &PipelineConfig, stop: &AtomicBool) -> Result<RunOutcome, LaunchError> {
    let prefix = config.prefix.clone().unwrap_or_else(fresh_prefix);
    let iceoryx = transport::config(&prefix).map_err(|e| LaunchError::Setup(e.to_string()))?;
    // Files of an earlier run that crashed with the same prefix would be mistaken for live
    // services; a live run with it is refused, outside clients that wait on it stay, and
    // other prefixes are not touched.
    let stale = transport::prepare_prefix(&iceoryx).map_err(|e| LaunchError::Setup(e.to_string()))?;
    if !stale.is_empty() {
        eprintln!(
            "pipeline: removed {} files left by an earlier run with prefix {prefix:?}",
            stale.len()
        );
    }
    let ready_timeout = Duration::try_from_secs_f64(config.ready_timeout).map_err(|_| {
        LaunchError::Setup(format!(
            "ready_timeout {}: expected seconds",
            config.ready_timeout
        ))
    })?;
    let args = config.commands();
    let mut run = Run {
        prefix: prefix.clone(),
        executable: launcher_executable()?,
        processes: Vec::new(),
        events: unbounded(),
    };
    let result = supervise(&mut run, &args, ready_timeout, stop);
    let (summaries, stop_failure) = run.stop_all();
    let classifier_summary = summaries
        .iter()
        .filter(|(name, _)| *name == "classifier")
        .find_map(|(_, json)| serde_json::from_str::<serde_json::Value>(json).ok());
    let classifier_peak_resident_kib = classifier_summary
        .as_ref()
        .and_then(|summary| summary["peak_resident_kib"].as_u64());
    let classifier_cpu_seconds = classifier_summary
        .as_ref()
        .and_then(|summary| summary["cpu_seconds"].as_f64());
    // The run's own processes are gone; outside clients may still hold the files.
    let (removed, clients_attached) =
        match transport::clean_prefix(&iceoryx).map_err(|e| LaunchError::Setup(e.to_string()))? {
            transport::PrefixState::Cleaned(removed) => (removed, Vec::new()),
            transport::PrefixState::Shared(live) | transport::PrefixState::InUse(live) => (Vec::new(), live),
        };
    let (streaming, interrupted) = result?;
    if let Some(death) = stop_failure {
        return Err(LaunchError::Died(death));
    }
    let report_path = config.out.join("report.json");
    let report = std::fs::read_to_string(&report_path)
        .map_err(|e| e.to_string())
        .and_then(|text| serde_json::from_str(&text).map_err(|e| e.to_string()))
        .map_err(|e| LaunchError::Setup(format!("{}: {e}", report_path.display())))?;
    Ok(RunOutcome {
        prefix,
        out: config.out.clone(),
        report,
        streaming,
        files_removed: removed.len(),
        clients_attached,
        interrupted,
        classifier_peak_resident_kib,
        classifier_cpu_seconds,
    })
}

/// The name of the bridge process, and of its binary beside the launcher's.
const BRIDGE: &str = "bridge";

/// Starts the bridge; returns whether it runs. A bridge that cannot start is named and left
/// out, and the run goes on (only the death of one of the run's own processes meanwhile fails
/// it).
fn start_bridge(run: &mut Run, args: &[String], ready_timeout: Duration) -> Result<bool, LaunchError> {
    let program = run.executable.with_file_name(BRIDGE);
    let Err(err) = run.start_program(BRIDGE, &program, args, ready_timeout) else {
        return Ok(true);
    };
    let own_died = run
        .processes
        .iter_mut()
        .any(|p| p.name != BRIDGE && p.poll().is_some());
    if own_died {
        return Err(err);
    }
    if let Some(bridge) = run.get(BRIDGE) {
        bridge.stop(Duration::from_secs(1));
    }
    eprintln!("pipeline: warning: the bridge did not start ({err}); the run goes on without it");
    Ok(false)
}

fn supervise(
    run: &mut Run,
    args: &crate::config::ProcessArgs,
    ready_timeout: Duration,
    stop: &AtomicBool,
) -> Result<(Duration, bool), LaunchError> {
    // Readers before writers: each waits for its reader, so no reading is lost.
    run.start("recorder", &args.recorder, ready_timeout)?;
    run.start("classifier", &args.classifier, ready_timeout)?;
    // A reader of the predictions too, ready before the first one is sent. One that did not
    // start was named already: its exit is not news.
    let mut bridge_gone = match &args.bridge {
        Some(bridge) => !start_bridge(run, bridge, ready_timeout)?,
        None => true,
    };
    match &args.publisher {
        Some(publisher) => run.start("publisher", publisher, ready_timeout)?,
        // The prefix is what the outside writer needs to find the run.
        None => eprintln!(
            "pipeline: waiting for an outside writer of {:?} on prefix {:?} (docs/interface.md)",
            transport::SENSOR_TOPIC.name,
            run.prefix
        ),
    }
    let streaming = Instant::now();
    let mut stopping: Option<Instant> = None;
    loop {
        for p in &mut run.processes {
            if let Some(status) = p.poll() {
                if p.name == BRIDGE {
                    if !bridge_gone {
                        bridge_gone = true;
                        eprintln!(
                            "pipeline: warning: the bridge (pid {}) {} while streaming; the run goes on without it",
                            p.child.id(),
                            describe_exit(status)
                        );
                    }
                    continue;
                }
                // A recorder whose report is incomplete exits with status 3 once it wrote it (a
                // source cut short, a run stopped before every stream ended): the report says why.
                let reported_incomplete = p.name == "recorder" && status.code() == Some(3);
                let expected_end = (status.success() && (p.name == "publisher" || p.name == "recorder"))
                    || reported_incomplete;
                if !expected_end {
                    return Err(LaunchError::Died(announce_death(
                        p.name,
                        p.child.id(),
                        status,
                        "while streaming",
                    )));
                }
            }
        }
        if run.get("recorder").and_then(|p| p.exit).is_some() {
            return Ok((streaming.elapsed(), stopping.is_some()));
        }
        if stop.load(Ordering::Relaxed) && stopping.is_none() {
            stopping = Some(Instant::now());
            if let Some(p) = run.get("publisher") {
                eprintln!("pipeline: stopping: the publisher ends its streams, the recorder reports");
                p.signal(rustix::process::Signal::INT);
            } else if let Some(p) = run.get("recorder") {
                // An outside writer's streams are its own to end: the recorder reports what
                // came, marked incomplete.
                eprintln!("pipeline: stopping: the recorder reports what the outside writer sent");
                p.signal(rustix::process::Signal::INT);
            }
        }
        if stopping.is_some_and(|t| t.elapsed() > Duration::from_secs(10)) {
            return Err(LaunchError::Died(
                "the run did not end within 10 s of the stop request".into(),
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_process_that_dies_while_the_next_starts_is_named_at_once() {
        // A stand-in for this executable: the classifier gets ready and dies, the publisher
        // never gets ready (it waits for a classifier that is gone).
        let script = std::env::temp_dir().join(format!("supervisor-roles-{}.sh", std::process::id()));
        std::fs::write(
            &script,
            "#!/bin/sh\ncase \"$1\" in\n  classifier) echo ready; sleep 0.3; exit 3 ;;\n  *) sleep 30 ;;\nesac\n",
        )
        .unwrap();
        std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
        let mut run = Run {
            prefix: "trn_unused_".into(),
            executable: script.clone(),
            processes: Vec::new(),
            events: unbounded(),
        };
        run.start("classifier", &[], Duration::from_secs(20)).unwrap();
        let err = run
            .start("publisher", &[], Duration::from_secs(20))
            .unwrap_err()
            .to_string();
        let _ = run.stop_all();
        std::fs::remove_file(&script).unwrap();
        // Named when it died, not blamed on the publisher when its start-up time ran out.
        assert!(err.starts_with("classifier (pid "), "{err}");
        assert!(
            err.ends_with(") exited with status 3 while the publisher was starting (its message is above)"),
            "{err}"
        );
    }
}
