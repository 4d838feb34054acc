//! `pipeline stress --kills N`: a storm of kills and pauses. Each round starts a run of this
//! launcher with a prefix of its own and the Zenoh bridge, and at a random moment, start-up
//! included, SIGKILLs one of its processes (publisher, classifier, recorder, bridge, or the
//! launcher itself) or pauses it (SIGSTOP, then SIGCONT after [`SHORT_PAUSE`], or after
//! [`LONG_PAUSE`], beyond every stall bound). It checks what a robot needs:
//!
//! - a kill: the death named within [`NAMED_WITHIN`] (for the launcher: every process of the
//!   run gone within it) and a non-zero exit; a killed bridge is named and the run goes on to a
//!   complete report;
//! - a short pause: nothing happened, the run ends complete;
//! - a long pause: the run ends complete, or it fails naming the stalled process, never with
//!   exit 0 and a report that is not complete;
//! - always: no process of the run left, no shared-memory file of its prefix left, every line
//!   of the predictions log whole JSON, every prediction the recorder counted in its log, and a
//!   report that claims no more than was counted (complete only with every window published
//!   received once, none lost).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::random::Noise;
use common::transport;

use crate::supervisor::describe_exit;
use crate::watched_run::{find_line, processes_of, start_run, started_pid};

/// How soon a death must be named.
pub const NAMED_WITHIN: Duration = Duration::from_secs(3);
/// A run that has not ended this long after the kill or the pause counts as hung.
const HUNG_AFTER: Duration = Duration::from_secs(30);
/// A pause within every stall bound: it must change nothing.
pub const SHORT_PAUSE: Duration = Duration::from_millis(200);
/// A pause beyond every stall bound (the publisher's 2 s for a reader that takes nothing).
pub const LONG_PAUSE: Duration = Duration::from_secs(3);

#[derive(Debug, Clone)]
pub struct StressSettings {
    pub kills: usize,
    pub seed: u64,
    /// Seconds of replay per run (at `speed` times real time).
    pub duration_s: f64,
    pub speed: f64,
    /// Each round's report directory goes under it.
    pub out: PathBuf,
}

/// Whom a round kills or pauses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Victim {
    Publisher,
    Classifier,
    Recorder,
    Bridge,
    Launcher,
}

impl Victim {
    const ALL: [Victim; 5] = [
        Self::Publisher,
        Self::Classifier,
        Self::Recorder,
        Self::Bridge,
        Self::Launcher,
    ];

    fn name(self) -> &'static str {
        match self {
            Self::Publisher => "publisher",
            Self::Classifier => "classifier",
            Self::Recorder => "recorder",
            Self::Bridge => "bridge",
            Self::Launcher => "launcher",
        }
    }
}

/// What a round does to its victim.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// SIGKILL.
    Kill,
    /// SIGSTOP, then SIGCONT after this long.
    Pause(Duration),
}

impl Fault {
    fn name(self) -> String {
        match self {
            Self::Kill => "kill".to_owned(),
            Self::Pause(d) => format!("pause {:.1} s", d.as_secs_f64()),
        }
    }
}

/// What the report said, where the recorder lived to write it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Claims {
    pub complete: bool,
    pub predictions_received: u64,
    pub windows_published: u64,
    pub lost: u64,
    pub duplicate_windows: u64,
}

impl Claims {
    /// Complete only if every window published was received, once.
    pub fn honest(&self) -> bool {
        !self.complete
            || (self.predictions_received == self.windows_published
                && self.lost == 0
                && self.duplicate_windows == 0)
    }
}

/// What one round saw.
#[derive(Debug, Clone)]
pub struct Round {
    pub victim: Victim,
    pub fault: Fault,
    /// When the kill or the pause was sent, from the launcher's start.
    pub struck_at: Duration,
    /// Kill -> the launcher named the death (for the launcher: its processes were all gone);
    /// for a pause, resume -> the launcher named the stalled process, if it did.
    pub named_after: Option<Duration>,
    pub exit: String,
    pub exit_nonzero: bool,
    pub processes_left: usize,
    pub files_left: usize,
    pub log_lines: usize,
    pub torn_lines: usize,
    /// What the report said, when the recorder lived to write it.
    pub claims: Option<Claims>,
}

impl Round {
    pub fn survived(&self) -> bool {
        let named = self.named_after.is_some_and(|t| t <= NAMED_WITHIN);
        let complete = self.claims.is_some_and(|c| c.complete);
        let outcome = match (self.fault, self.victim) {
            // The run goes on without a dead bridge.
            (Fault::Kill, Victim::Bridge) => named && !self.exit_nonzero && complete,
            (Fault::Kill, _) => named && self.exit_nonzero,
            (Fault::Pause(d), _) if d <= SHORT_PAUSE => !self.exit_nonzero && complete,
            // Beyond a bound: the run caught up, or it failed and said whom it stalled on.
            (Fault::Pause(_), _) => {
                (!self.exit_nonzero && complete) || (self.exit_nonzero && named && !complete)
            }
        };
        outcome
            && self.processes_left == 0
            && self.files_left == 0
            && self.torn_lines == 0
            && self
                .claims
                .is_none_or(|c| c.honest() && c.predictions_received == self.log_lines as u64)
    }

    /// A report that said complete and was not.
    pub fn false_complete(&self) -> bool {
        self.claims.is_some_and(|c| !c.honest())
    }
}

fn signal(pid: i32, signal: rustix::process::Signal) {
    if let Some(pid) = rustix::process::Pid::from_raw(pid) {
        // The process may be gone already: then there is nothing to signal.
        let _ = rustix::process::kill_process(pid, signal);
    }
}

fn kill(pid: i32) {
    signal(pid, rustix::process::Signal::KILL);
}

/// The state letter of `/proc/PID/stat` (`R`, `S`, `T`, `Z`...), `None` once the pid is gone.
fn process_state(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name, in parentheses, may hold spaces and parentheses: the state follows
    // the last `)`.
    stat.rsplit_once(')')?.1.trim_start().chars().next()
}

/// Stops `pid` with SIGSTOP and waits until it is stopped, so that a SIGKILL sent next is
/// what ends it: a process cannot end on its own while stopped. False when it ended first
/// (a zombie or gone), which makes the round a miss rather than a kill that raced the
/// victim's own end (a launcher killed as its replay finished exits 0, and nothing names a
/// publisher that ended its replay).
fn freeze(pid: i32) -> bool {
    signal(pid, rustix::process::Signal::STOP);
    let deadline = Instant::now() + NAMED_WITHIN;
    while Instant::now() < deadline {
        match process_state(pid) {
            Some('T' | 't') => return true,
            Some('Z' | 'X') | None => return false,
            Some(_) => std::thread::sleep(Duration::from_micros(200)),
        }
    }
    // Never stopped (stuck in the kernel): let it go on, as a miss.
    signal(pid, rustix::process::Signal::CONT);
    false
}

/// Lines of the log, and how many of them are not whole JSON.
fn check_log(path: &Path) -> (usize, usize) {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines = text.lines().count();
    let torn = text
        .lines()
        .filter(|l| serde_json::from_str::<serde_json::Value>(l).is_err())
        .count();
    (
        lines,
        torn + usize::from(!text.is_empty() && !text.ends_with('\n')),
    )
}

/// Whether `pid` is a live process of the run (not one that ended, nor a stranger that got
/// its pid since).
fn is_of_run(pid: i32, prefix: &str) -> bool {
    u32::try_from(pid).is_ok_and(|pid| processes_of(prefix).contains(&pid))
}

/// The report's claims, if the recorder wrote one.
fn read_claims(path: &Path) -> Option<Claims> {
    let text = std::fs::read_to_string(path).ok()?;
    let report: serde_json::Value = serde_json::from_str(&text).ok()?;
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or(u64::MAX);
    Some(Claims {
        complete: report["complete"].as_bool()?,
        predictions_received: n(&report["predictions_received"]),
        windows_published: n(&report["windows_published"]),
        lost: n(&report["lost"]),
        duplicate_windows: n(&report["contacts"]["duplicate_windows"]),
    })
}

/// One round: a run, one kill or pause at `at` after its start, the checks; `None` when the
/// victim had already ended at that moment (the publisher at the end of its replay).
fn round(
    settings: &StressSettings,
    index: usize,
    victim: Victim,
    fault: Fault,
    at: Duration,
) -> Result<Option<Round>, String> {
    let prefix = format!("trnstress{}_{index}_", std::process::id());
    let out = settings.out.join(format!("round-{index}"));
    let _ = std::fs::remove_dir_all(&out);
    let started = Instant::now();
    let (mut launcher, lines) = start_run(
        &prefix,
        &[
            "--split=test".to_owned(),
            format!("--duration={}", settings.duration_s),
            format!("--speed={}", settings.speed),
            format!("--out={}", out.display()),
            format!("--bridge=stress{index}"),
        ],
    )?;
    // The moment, or the victim's start if it comes later (a kill during start-up).
    let pid = loop {
        let pid = match victim {
            Victim::Launcher => launcher.id() as i32,
            other => started_pid(&lines, other.name()).unwrap_or(0),
        };
        if pid != 0 && started.elapsed() >= at {
            break Some(pid);
        }
        if launcher.try_wait().ok().flatten().is_some() || started.elapsed() > HUNG_AFTER {
            break None;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let alive = pid.is_some_and(|pid| {
        (victim == Victim::Launcher || is_of_run(pid, &prefix))
            && freeze(pid)
            && (victim == Victim::Launcher || is_of_run(pid, &prefix))
    });
    let (Some(pid), true) = (pid, alive) else {
        // A miss: let the run end by itself, then leave nothing behind.
        let _ = launcher.wait();
        let config = transport::config(&prefix).map_err(|e| e.to_string())?;
        transport::remove_run_files(&config).map_err(|e| e.to_string())?;
        return Ok(None);
    };
    let struck_at = started.elapsed();
    let named = match fault {
        Fault::Kill => {
            kill(pid);
            format!("{} (pid {pid}) killed by signal 9", victim.name())
        }
        Fault::Pause(pause) => {
            std::thread::sleep(pause);
            signal(pid, rustix::process::Signal::CONT);
            // A stall is named by the writer that gave up on it.
            format!(
                "stopped taking messages (it may have stalled or died): node \"{}\" (pid {pid})",
                victim.name()
            )
        }
    };
    let struck = Instant::now();
    let mut named_after = None;
    let exit = loop {
        if named_after.is_none() {
            named_after = match (fault, victim) {
                (Fault::Kill, Victim::Launcher) => processes_of(&prefix).is_empty().then(|| struck.elapsed()),
                _ => find_line(&lines, |l| l.contains(&named))
                    .map(|(t, _)| t.saturating_duration_since(struck)),
            };
        }
        if let Some(status) = launcher.try_wait().map_err(|e| e.to_string())?
            && (named_after.is_some() || fault != Fault::Kill || struck.elapsed() > HUNG_AFTER)
        {
            break status;
        }
        if struck.elapsed() > HUNG_AFTER {
            let _ = launcher.kill();
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    // What the run left: processes (after their own grace to stop) and files.
    let deadline = Instant::now() + NAMED_WITHIN;
    while !processes_of(&prefix).is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = processes_of(&prefix);
    for &pid in &left {
        kill(pid as i32);
    }
    let config = transport::config(&prefix).map_err(|e| e.to_string())?;
    let files = transport::run_files(&config).map_err(|e| e.to_string())?;
    // A round leaves nothing behind for the next one, whatever it found.
    transport::remove_run_files(&config).map_err(|e| e.to_string())?;
    let (log_lines, torn_lines) = check_log(&out.join("predictions.jsonl"));
    Ok(Some(Round {
        victim,
        fault,
        struck_at,
        named_after,
        exit: describe_exit(exit),
        exit_nonzero: !exit.success(),
        processes_left: left.len(),
        files_left: files.len(),
        log_lines,
        torn_lines,
        claims: read_claims(&out.join("report.json")),
    }))
}

/// The storm: `settings.kills` rounds, one table row each as it ends. Half the rounds kill,
/// a quarter pause for [`SHORT_PAUSE`], a quarter for [`LONG_PAUSE`].
pub fn stress(settings: &StressSettings) -> Result<Vec<Round>, String> {
    let mut noise = Noise::new(settings.seed, 0);
    // A run lasts about a second of start-up and its replay; the faults spread over that.
    let span_s = 1.0 + settings.duration_s / settings.speed;
    println!(
        "pipeline stress: {} rounds, seed {}, runs of {} s at speed {} with the bridge (faults within {span_s:.1} s of a run's start)\n",
        settings.kills, settings.seed, settings.duration_s, settings.speed
    );
    println!(
        "| round | victim | fault | at s | named after s | exit | processes left | files left | log lines | torn | reported | complete | survived |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut rounds = Vec::new();
    for index in 0..settings.kills {
        let victim = Victim::ALL[((noise.unit() * 5.0) as usize).min(4)];
        let fault = match noise.unit() {
            u if u < 0.5 => Fault::Kill,
            u if u < 0.75 => Fault::Pause(SHORT_PAUSE),
            _ => Fault::Pause(LONG_PAUSE),
        };
        let mut at = Duration::from_secs_f64(noise.uniform(0.0, span_s));
        // A victim that had ended by then is tried again earlier in a new run.
        let r = loop {
            if let Some(r) = round(settings, index, victim, fault, at)? {
                break r;
            }
            at /= 2;
        };
        println!(
            "| {index} | {} | {} | {:.3} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.victim.name(),
            r.fault.name(),
            r.struck_at.as_secs_f64(),
            r.named_after
                .map_or("never".to_owned(), |t| format!("{:.3}", t.as_secs_f64())),
            r.exit,
            r.processes_left,
            r.files_left,
            r.log_lines,
            r.torn_lines,
            r.claims
                .map_or("-".to_owned(), |c| c.predictions_received.to_string()),
            r.claims.map_or("-", |c| if c.complete { "yes" } else { "no" }),
            if r.survived() { "yes" } else { "NO" }
        );
        rounds.push(r);
    }
    let survived = rounds.iter().filter(|r| r.survived()).count();
    let false_complete = rounds.iter().filter(|r| r.false_complete()).count();
    let duplicates: u64 = rounds
        .iter()
        .filter_map(|r| r.claims.map(|c| c.duplicate_windows))
        .sum();
    println!("\n{false_complete} reports claimed complete and were not");
    println!("{duplicates} duplicate windows in all reports");
    println!("survived {survived}/{}", rounds.len());
    Ok(rounds)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn claims(complete: bool, received: u64) -> Option<Claims> {
        Some(Claims {
            complete,
            predictions_received: received,
            windows_published: 12,
            lost: 12 - received.min(12),
            duplicate_windows: 0,
        })
    }

    fn round() -> Round {
        Round {
            victim: Victim::Classifier,
            fault: Fault::Kill,
            struck_at: Duration::from_millis(700),
            named_after: Some(Duration::from_millis(20)),
            exit: "exited with status 1".into(),
            exit_nonzero: true,
            processes_left: 0,
            files_left: 0,
            log_lines: 12,
            torn_lines: 0,
            claims: claims(false, 12),
        }
    }

    #[test]
    fn a_round_survives_only_when_every_check_holds() {
        assert!(round().survived());
        assert!(
            Round {
                claims: None,
                ..round()
            }
            .survived()
        );
        let paused = |pause, exit_nonzero, named_after, claims: Option<Claims>| Round {
            fault: Fault::Pause(pause),
            exit_nonzero,
            named_after,
            claims,
            log_lines: claims.map_or(12, |c| c.predictions_received as usize),
            ..round()
        };
        let named = Some(Duration::from_millis(600));
        for survived in [
            paused(SHORT_PAUSE, false, None, claims(true, 12)),
            paused(LONG_PAUSE, false, None, claims(true, 12)),
            paused(LONG_PAUSE, true, named, claims(false, 7)),
            paused(LONG_PAUSE, true, named, None),
            Round {
                victim: Victim::Bridge,
                exit_nonzero: false,
                claims: claims(true, 12),
                ..round()
            },
        ] {
            assert!(survived.survived(), "{survived:?}");
        }
        for failed in [
            Round {
                named_after: None,
                ..round()
            },
            Round {
                named_after: Some(Duration::from_millis(3001)),
                ..round()
            },
            Round {
                exit_nonzero: false,
                ..round()
            },
            Round {
                processes_left: 1,
                ..round()
            },
            Round {
                files_left: 1,
                ..round()
            },
            Round {
                torn_lines: 1,
                ..round()
            },
            Round {
                claims: claims(false, 13),
                ..round()
            },
            // A pause within the bounds that changed the run.
            paused(SHORT_PAUSE, true, named, claims(false, 7)),
            // Exit 0 with a report that is not complete, and a stall nobody named.
            paused(LONG_PAUSE, false, None, claims(false, 7)),
            paused(LONG_PAUSE, true, None, claims(false, 7)),
            // A killed bridge that ended the run.
            Round {
                victim: Victim::Bridge,
                ..round()
            },
        ] {
            assert!(!failed.survived(), "{failed:?}");
        }
        // A report that says complete with a window lost, or one received twice.
        let lying = Round {
            claims: claims(true, 11),
            log_lines: 11,
            ..round()
        };
        assert!(lying.false_complete() && !lying.survived());
        let twice = Claims {
            duplicate_windows: 1,
            ..claims(true, 12).unwrap()
        };
        assert!(!twice.honest());
    }

    #[test]
    fn the_log_check_counts_torn_and_unterminated_lines() {
        let dir = std::env::temp_dir().join(format!("stress-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("predictions.jsonl");
        std::fs::write(&path, "{\"a\":1}\n{\"a\":2}\n").unwrap();
        assert_eq!(check_log(&path), (2, 0));
        std::fs::write(&path, "{\"a\":1}\n{\"a\":").unwrap();
        assert_eq!(check_log(&path), (2, 2));
        assert_eq!(check_log(&dir.join("missing.jsonl")), (0, 0));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_frozen_process_is_stopped_and_one_that_ended_is_not_frozen() {
        use std::os::unix::process::ExitStatusExt;
        let mut sleeper = std::process::Command::new("sleep").arg("30").spawn().unwrap();
        let pid = sleeper.id() as i32;
        assert!(freeze(pid));
        assert_eq!(process_state(pid), Some('T'));
        kill(pid);
        assert_eq!(sleeper.wait().unwrap().signal(), Some(9));

        let mut done = std::process::Command::new("true").spawn().unwrap();
        let pid = done.id() as i32;
        while process_state(pid) != Some('Z') {
            std::thread::sleep(Duration::from_millis(1));
        }
        // A zombie: the race the freeze guards against, the victim ended on its own.
        assert!(!freeze(pid));
        assert!(done.wait().unwrap().success());
    }
}
