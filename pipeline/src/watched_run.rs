//! A run of this launcher watched from outside, as `stress` and `soak` do: started as a child
//! process with its own prefix, its stderr lines kept with when they came, the pids it
//! announced, and the processes still alive under its prefix.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use common::transport::PREFIX_ENV;

use crate::supervisor::launcher_executable;

/// The launcher's stderr lines as they came, with when.
pub type Lines = Arc<Mutex<Vec<(Instant, String)>>>;

/// `pipeline run --prefix PREFIX ARGS...` as a child, its stdout discarded, its stderr kept.
pub fn start_run(prefix: &str, args: &[String]) -> Result<(Child, Lines), String> {
    let mut launcher = Command::new(launcher_executable().map_err(|e| e.to_string())?)
        .args(["run", "--prefix", prefix])
        .args(args)
        .env(PREFIX_ENV, prefix)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start the launcher: {e}"))?;
    let lines = read_lines(&mut launcher)?;
    Ok((launcher, lines))
}

fn read_lines(child: &mut Child) -> Result<Lines, String> {
    let stderr = child.stderr.take().ok_or("the launcher's stderr is not piped")?;
    let lines: Lines = Arc::default();
    let sink = Arc::clone(&lines);
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Ok(mut lines) = sink.lock() {
                lines.push((Instant::now(), line));
            }
        }
    });
    Ok(lines)
}

/// The first line that `what` accepts, with when it came.
pub fn find_line(lines: &Lines, what: impl Fn(&str) -> bool) -> Option<(Instant, String)> {
    lines.lock().ok()?.iter().find(|(_, l)| what(l)).cloned()
}

/// The pid the launcher gave when it started `name` (`pipeline: started NAME (pid N)`).
pub fn started_pid(lines: &Lines, name: &str) -> Option<i32> {
    let needle = format!("pipeline: started {name} (pid ");
    let (_, line) = find_line(lines, |l| l.starts_with(&needle))?;
    line[needle.len()..].trim_end_matches(')').parse().ok()
}

/// Live processes whose environment names the run's prefix (the launcher's children; a
/// zombie's environment reads empty).
pub fn processes_of(prefix: &str) -> Vec<u32> {
    let needle = format!("{PREFIX_ENV}={prefix}");
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .filter_map(Result::ok)
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/environ"))
                .is_ok_and(|env| env.split(|&b| b == 0).any(|var| var == needle.as_bytes()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pids_are_read_from_the_launchers_start_lines() {
        let lines: Lines = Arc::default();
        lines.lock().unwrap().extend([
            (Instant::now(), "pipeline: started recorder (pid 41)".to_owned()),
            (Instant::now(), "pipeline: started classifier (pid 42)".to_owned()),
        ]);
        assert_eq!(started_pid(&lines, "classifier"), Some(42));
        assert_eq!(started_pid(&lines, "publisher"), None);
    }
}
