//! Programs nobody here wrote the transport of: the Python clients (`clients/python`), on
//! iceoryx2's official Python binding, through the documented contract only. A Python writer
//! feeds a run started with `--publisher external`, a Python reader reads its live
//! predictions, and both are compared window for window with the Rust publisher's run of the
//! same readings.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use e2e::{
    Process, RunFiles, clients_python, logged_windows, read_report, repository,
    run_waiting_for_an_outside_writer, scratch, shared_memory_files, unique_prefix,
};

/// A Python example with `args`, its stdout into `out` when given.
fn example(python: &Path, name: &str, args: &[&str], out: Option<&Path>) -> std::process::Child {
    let stdout = out.map_or_else(Stdio::null, |path| {
        Stdio::from(std::fs::File::create(path).unwrap())
    });
    Command::new(python)
        .arg(repository().join("clients/python/examples").join(name))
        .args(args)
        .stdout(stdout)
        .spawn()
        .unwrap()
}

fn wait_for(child: &mut std::process::Child, what: &str, timeout: Duration) {
    let started = std::time::Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "{what}: {status}");
            return;
        }
        if started.elapsed() > timeout {
            let _ = child.kill();
            panic!("{what} did not end within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The readings the recorder put in `run.mcap`, as the Python writer's JSON lines, tick by
/// tick.
fn readings_as_json_lines(mcap: &Path, lines: &Path) {
    let bytes = std::fs::read(mcap).unwrap();
    let mut readings: Vec<(u64, u64, serde_json::Value)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic.ends_with("/sample"))
        .map(|m| {
            let r: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let truth = &r["truth"];
            let line = serde_json::json!({
                "stream": r["stream"],
                "sequence": r["sequence"],
                "sensor_time_ns": r["sensor_time_ns"],
                "values": r["values"],
                "truth": {
                    "contact": truth["contact"].as_u64().unwrap_or(u64::from(u32::MAX)),
                    "terrain": truth["terrain_index"].as_u64().unwrap_or(u64::from(u16::MAX)),
                    "in_stance": truth["in_stance"],
                },
            });
            (
                r["sequence"].as_u64().unwrap(),
                r["stream"].as_u64().unwrap(),
                line,
            )
        })
        .collect();
    readings.sort_by_key(|(sequence, stream, _)| (*sequence, *stream));
    let text: String = readings.iter().map(|(_, _, line)| format!("{line}\n")).collect();
    std::fs::write(lines, text).unwrap();
}

#[test]
fn a_python_writer_and_a_python_reader_give_the_rust_publishers_predictions_window_for_window() {
    let python = clients_python();
    let dir = scratch("python_clients");
    // The Rust publisher's run, its readings recorded.
    let rust_prefix = unique_prefix("py_rust");
    let _rust_cleanup = RunFiles(rust_prefix.clone());
    let rust_out = dir.join("rust");
    let mut rust_run = Process::start(
        "pipeline",
        &[
            "run",
            "--prefix",
            &rust_prefix,
            "--out",
            rust_out.to_str().unwrap(),
            "--split",
            "test",
            "--duration",
            "12",
            "--max",
            "--record-samples",
        ],
        &rust_prefix,
    );
    assert!(
        rust_run.wait(Duration::from_secs(300)).success(),
        "{}",
        rust_run.stderr_text()
    );
    let readings = dir.join("readings.jsonl");
    readings_as_json_lines(&rust_out.join("run.mcap"), &readings);

    // The same readings from the Python writer into a run that waits for an outside writer,
    // read by the Python reader.
    let prefix = unique_prefix("py_clients");
    let _cleanup = RunFiles(prefix.clone());
    let out = dir.join("python");
    let mut run = run_waiting_for_an_outside_writer(&prefix, &out);
    let read = dir.join("read.jsonl");
    let mut reader = example(
        &python,
        "read_predictions.py",
        &["--prefix", &prefix],
        Some(&read),
    );
    let mut writer = example(
        &python,
        "write_readings.py",
        &["--prefix", &prefix, "--readings", readings.to_str().unwrap()],
        None,
    );
    wait_for(&mut writer, "write_readings.py", Duration::from_secs(120));
    assert!(
        run.wait(Duration::from_secs(120)).success(),
        "{}",
        run.stderr_text()
    );
    wait_for(&mut reader, "read_predictions.py", Duration::from_secs(30));

    let rust_report = read_report(&rust_out);
    let report = read_report(&out);
    for key in [
        "complete",
        "lost",
        "windows_published",
        "predictions_received",
        "samples_missing",
    ] {
        assert_eq!(report[key], rust_report[key], "{key}");
    }
    assert_eq!(report["complete"], true);
    let rust_predictions = logged_windows(&rust_out);
    assert!(rust_predictions.len() >= 40, "{}", rust_predictions.len());
    // Window for window, bit for bit.
    assert_eq!(logged_windows(&out), rust_predictions);

    // The Python reader saw every one of them, the probabilities to the bit.
    let mut summary = None;
    let mut seen = BTreeMap::new();
    for line in std::fs::read_to_string(&read).unwrap().lines() {
        let p: serde_json::Value = serde_json::from_str(line).unwrap();
        if let Some(s) = p.get("summary") {
            summary = Some(s.clone());
            continue;
        }
        let probabilities: Vec<f32> = p["probabilities"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        let key = (p["stream"].as_u64().unwrap(), p["window"].as_u64().unwrap());
        seen.insert(
            key,
            (
                p["first_sample"].as_u64().unwrap(),
                p["last_sample"].as_u64().unwrap(),
                probabilities,
            ),
        );
    }
    let summary = summary.expect("a summary line");
    assert_eq!(summary["missed"], 0, "{summary}");
    assert_eq!(summary["ends"], 4, "{summary}");
    let expected: BTreeMap<_, _> = rust_predictions
        .into_iter()
        .map(|(key, (first, last, _, probabilities))| (key, (first, last, probabilities)))
        .collect();
    assert_eq!(seen, expected);
    // The Python clients left no live node. The launcher may have ended while the reader was
    // still attached, and then left it the files (docs/interface.md, the run's files): the
    // next run of the prefix, or this, removes them.
    let config = common::transport::config(&prefix).unwrap();
    match common::transport::clean_prefix(&config).unwrap() {
        common::transport::PrefixState::Cleaned(_) => {}
        other => panic!("a node of the run is still alive: {other:?}"),
    }
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
}
