//! The robot's own software beside a run (docs/interface.md): an outside reader of the live
//! predictions that pauses, one that comes late, and a declared reader that stalls. The
//! outside reader is `pipeline watch`, which reads through the documented services only.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use e2e::{Process, RunFiles, read_report, scratch, shared_memory_files, shipped_model, unique_prefix};
use rustix::process::Signal;

/// `pipeline watch` on `prefix`, its JSON lines into `out`, started and listening.
fn start_watch(prefix: &str, extra: &[&str], out: &Path) -> Process {
    let model = shipped_model();
    let args: Vec<&str> = ["watch", "--model", model.to_str().unwrap()]
        .into_iter()
        .chain(extra.iter().copied())
        .collect();
    let mut watch = Process::start_writing("pipeline", &args, prefix, out);
    watch.wait_for_line("watch: the haptr2-light predictions", Duration::from_secs(30));
    watch
}

/// Stops a watcher with Ctrl-C; its lines: the predictions' `(stream, publisher run, window)`
/// and class, and the summary.
fn stop_watch(mut watch: Process, out: &Path) -> (BTreeMap<(u64, u64, u64), String>, serde_json::Value) {
    watch.signal(Signal::INT);
    assert!(
        watch.wait(Duration::from_secs(30)).success(),
        "{}",
        watch.stderr_text()
    );
    let text = std::fs::read_to_string(out).unwrap();
    let mut predictions = BTreeMap::new();
    let mut summary = None;
    for line in text.lines() {
        let line: serde_json::Value = serde_json::from_str(line).unwrap();
        if let Some(p) = line.get("prediction") {
            let key = (
                p["stream"].as_u64().unwrap(),
                p["publisher_run"].as_u64().unwrap(),
                p["window"].as_u64().unwrap(),
            );
            let repeated = predictions.insert(key, p["class"].as_str().unwrap().to_owned());
            assert!(repeated.is_none(), "{key:?} twice");
        } else if let Some(s) = line.get("summary") {
            summary = Some(s.clone());
        }
    }
    (predictions, summary.expect("a summary line"))
}

/// The recorder's log: `(stream, publisher run, window)` and class.
fn recorded(out: &Path) -> BTreeMap<(u64, u64, u64), String> {
    std::fs::read_to_string(out.join("predictions.jsonl"))
        .unwrap()
        .lines()
        .map(|line| {
            let p: serde_json::Value = serde_json::from_str(line).unwrap();
            let key = (
                p["stream"].as_u64().unwrap(),
                p["publisher_run"].as_u64().unwrap(),
                p["window"].as_u64().unwrap(),
            );
            (key, p["class"].as_str().unwrap().to_owned())
        })
        .collect()
}

fn pipeline_run(prefix: &str, out: &Path, args: &[&str]) -> Process {
    let out = out.to_str().unwrap();
    let args: Vec<&str> = ["run", "--prefix", prefix, "--out", out]
        .into_iter()
        .chain(args.iter().copied())
        .collect();
    Process::start("pipeline", &args, prefix)
}

/// Lines of the recorder's log in `out` so far.
fn logged(out: &Path) -> usize {
    std::fs::read_to_string(out.join("predictions.jsonl")).map_or(0, |t| t.lines().count())
}

/// Waits until the recorder's log in `out` has `lines` lines.
fn wait_for_logged(out: &Path, lines: usize) {
    let started = std::time::Instant::now();
    while logged(out) < lines {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "{} of {lines} predictions in {} ",
            logged(out),
            out.display()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn an_outside_reader_paused_mid_run_holds_nothing_up_and_counts_what_it_missed() {
    let prefix = unique_prefix("paused_reader");
    let _cleanup = RunFiles(prefix.clone());
    let dir = scratch("paused_reader");
    let watched = dir.join("watch.jsonl");
    // A dashboard that waits on the prefix before the run.
    let watch = start_watch(&prefix, &[], &watched);
    let out = dir.join("run");
    let mut run = pipeline_run(&prefix, &out, &["--split", "test", "--speed", "16"]);
    // Paused (SIGSTOP, as by a debugger or a garbage collector) while more predictions are
    // published than the live service holds for one reader, then resumed mid-run.
    wait_for_logged(&out, 50);
    watch.signal(Signal::STOP);
    let paused_at = logged(&out);
    wait_for_logged(&out, paused_at + 1100);
    watch.signal(Signal::CONT);
    let status = run.wait(Duration::from_secs(300));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");
    let report = read_report(&out);
    assert_eq!(report["complete"], true, "{stderr}");
    assert_eq!(report["lost"], 0);
    let published = report["predictions_received"].as_u64().unwrap();
    // The launcher leaves the files to the dashboard, which still holds them.
    assert!(
        stderr.contains(&format!(
            "kept the shared-memory files for the outside clients still attached (node \"watch\" (pid {}))",
            watch.pid()
        )),
        "{stderr}"
    );
    assert!(!shared_memory_files(&prefix).is_empty());
    let (predictions, summary) = stop_watch(watch, &watched);
    // It lost the oldest of those it could not hold, and knows how many: every prediction is
    // either taken, as the recorder logged it, or counted as missed.
    let (taken, missed) = (
        summary["taken"].as_u64().unwrap(),
        summary["missed"].as_u64().unwrap(),
    );
    assert!(missed >= 1100 - 1024, "{summary}");
    assert_eq!(taken + missed, published, "{summary}");
    assert_eq!(summary["ends"], 4, "{summary}");
    assert_eq!(predictions.len() as u64, taken);
    let recorder = recorded(&out);
    for (key, class) in &predictions {
        assert_eq!(recorder.get(key), Some(class), "{key:?}");
    }
    // The last process of the prefix removed its files.
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
}

#[test]
fn a_reader_that_comes_late_first_gets_the_predictions_already_published() {
    let prefix = unique_prefix("late_reader");
    let _cleanup = RunFiles(prefix.clone());
    let dir = scratch("late_reader");
    let out = dir.join("run");
    let mut run = pipeline_run(
        &prefix,
        &out,
        &["--split", "test", "--duration", "40", "--speed", "4"],
    );
    // Joins once the recorder has logged 24 windows a foot.
    wait_for_logged(&out, 96);
    let watched = dir.join("watch.jsonl");
    let watch = start_watch(&prefix, &[], &watched);
    let status = run.wait(Duration::from_secs(120));
    assert!(status.success(), "{}", run.stderr_text());
    let report = read_report(&out);
    assert_eq!(report["complete"], true);
    let (predictions, summary) = stop_watch(watch, &watched);
    // Every window, the ones before it came among them, as the recorder logged them.
    assert_eq!(summary["missed"], 0, "{summary}");
    assert_eq!(predictions, recorded(&out));
    for stream in 0..4 {
        let early = predictions.keys().filter(|k| k.0 == stream && k.2 < 24).count();
        assert_eq!(early, 24, "stream {stream}");
    }
}

#[test]
fn a_declared_reader_is_waited_for_and_one_that_stalls_stops_the_run_named() {
    let prefix = unique_prefix("declared_reader");
    let _cleanup = RunFiles(prefix.clone());
    let dir = scratch("declared_reader");
    let out = dir.join("run");
    // The run waits for its declared reader before the first reading.
    let mut run = pipeline_run(
        &prefix,
        &out,
        &["--max", "--split", "test", "--prediction-readers", "1"],
    );
    run.wait_for_line("waiting for 2 reader(s)", Duration::from_secs(60));
    let watched = dir.join("watch.jsonl");
    let watch = start_watch(&prefix, &["--declared"], &watched);
    // It stalls once the predictions flow.
    wait_for_logged(&out, 1);
    watch.signal(Signal::STOP);
    let status = run.wait(Duration::from_secs(120));
    let stderr = run.stderr_text();
    assert!(!status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "a reader of \"terrain/predictions\" stopped taking messages (it may have stalled or died): node \"watch\" (pid {})",
            watch.pid()
        )),
        "{stderr}"
    );
    watch.signal(Signal::KILL);
}
