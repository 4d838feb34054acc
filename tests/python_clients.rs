//! Programs nobody here wrote the transport of: the Python clients (`clients/python`), on
//! iceoryx2's and Zenoh's official Python bindings, through the documented contract only. A
//! Python writer feeds a run started with `--publisher external`, a Python reader reads its live
//! predictions, and both are compared window for window with the Rust publisher's run of the
//! same readings; Python Zenoh subscribers follow a run's bridge from before it is up and from
//! half-way through.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use e2e::{
    Process, RunFiles, clients_python, free_port, logged_windows, read_report, repository,
    run_waiting_for_an_outside_writer, scratch, shared_memory_files, unique_prefix,
};

/// A Python example with `args`, its stdout into `out` and its stderr beside it (`.err`) when
/// given.
fn example(python: &Path, name: &str, args: &[&str], out: Option<&Path>) -> std::process::Child {
    let file = |path: &Path| Stdio::from(std::fs::File::create(path).unwrap());
    let stdout = out.map_or_else(Stdio::null, file);
    let stderr = out.map_or_else(Stdio::inherit, |path| file(&path.with_extension("err")));
    Command::new(python)
        .arg(repository().join("clients/python/examples").join(name))
        .args(args)
        .stdout(stdout)
        .stderr(stderr)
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

/// What `subscribe_zenoh.py` printed: the model's description, and every prediction it got
/// (from the latest it asked for, then as they came) by stream and window, with how many
/// came from the latest by stream.
struct Subscribed {
    model: serde_json::Value,
    predictions: BTreeMap<(u64, u64), serde_json::Value>,
    latest: BTreeMap<u64, Vec<u64>>,
    ended: bool,
}

fn subscribed(out: &Path) -> Subscribed {
    let mut model = serde_json::Value::Null;
    let (mut predictions, mut latest) = (BTreeMap::new(), BTreeMap::<u64, Vec<u64>>::new());
    let mut ended = false;
    for line in std::fs::read_to_string(out).unwrap().lines() {
        let line: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(line["encoding"], "application/json", "{line}");
        let message = &line["message"];
        let key = || {
            (
                message["stream"].as_u64().unwrap(),
                message["window"].as_u64().unwrap(),
            )
        };
        match line["kind"].as_str().unwrap() {
            "model" => model = message.clone(),
            "latest" => {
                latest.entry(key().0).or_default().push(key().1);
                predictions.insert(key(), message.clone());
            }
            "prediction" => {
                // Once from the latest and once as it came, it is the same message.
                if let Some(before) = predictions.insert(key(), message.clone()) {
                    assert_eq!(&before, message);
                }
            }
            "health" => ended |= message["last"] == true,
            _ => {}
        }
    }
    Subscribed {
        model,
        predictions,
        latest,
        ended,
    }
}

/// The recorder's log by stream and window.
fn recorded(out: &Path) -> BTreeMap<(u64, u64), serde_json::Value> {
    std::fs::read_to_string(out.join("predictions.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(|line| {
            let p: serde_json::Value = serde_json::from_str(line).unwrap();
            ((p["stream"].as_u64().unwrap(), p["window"].as_u64().unwrap()), p)
        })
        .collect()
}

/// The recorder's fields of a bridged prediction but its latency, which the bridge measures
/// on its own receive.
fn as_logged(p: &serde_json::Value) -> serde_json::Value {
    let mut logged = serde_json::Map::new();
    for field in [
        "publisher_run",
        "classifier_run",
        "stream",
        "window",
        "first_sample",
        "last_sample",
        "class",
        "true_class",
        "true_contact",
        "probabilities",
        "inference_us",
    ] {
        logged.insert(field.into(), p[field].clone());
    }
    logged.into()
}

#[test]
fn python_zenoh_subscribers_from_before_the_bridge_and_from_half_way_get_every_prediction() {
    let python = clients_python();
    let dir = scratch("python_zenoh");
    let robot = format!("pyzenoh{}", std::process::id());
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let subscribe = ["--robot", robot.as_str(), "--connect", endpoint.as_str()];
    // A Zenoh client before the bridge is up: it waits for it.
    let early_out = dir.join("early.jsonl");
    let mut early = example(&python, "subscribe_zenoh.py", &subscribe, Some(&early_out));
    std::thread::sleep(Duration::from_secs(1));
    assert!(early.try_wait().unwrap().is_none(), "it gave up on the bridge");

    let config = dir.join("run.toml");
    std::fs::write(
        &config,
        format!("[bridge]\nrobot = \"{robot}\"\nargs = [\"--listen={endpoint}\"]\n"),
    )
    .unwrap();
    let prefix = unique_prefix("py_zenoh");
    let _cleanup = RunFiles(prefix.clone());
    let out = dir.join("run");
    let mut run = Process::start(
        "pipeline",
        &[
            "run",
            "--prefix",
            &prefix,
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--walks-per-terrain",
            "1",
            "--walk-seconds",
            "5",
            "--speed",
            "4",
        ],
        &prefix,
    );
    // A second one half-way: once the recorder has 20 predictions of each of the 4 feet.
    let started = std::time::Instant::now();
    while (0..4).any(|stream| recorded(&out).keys().filter(|(s, _)| *s == stream).count() < 20) {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "{}",
            run.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let late_out = dir.join("late.jsonl");
    let mut late = example(&python, "subscribe_zenoh.py", &subscribe, Some(&late_out));
    assert!(
        run.wait(Duration::from_secs(120)).success(),
        "{}",
        run.stderr_text()
    );
    wait_for(
        &mut early,
        "subscribe_zenoh.py before the bridge",
        Duration::from_secs(30),
    );
    wait_for(&mut late, "subscribe_zenoh.py half-way", Duration::from_secs(30));

    let report = read_report(&out);
    assert_eq!(report["complete"], true);
    let logged = recorded(&out);
    assert!(logged.len() > 150, "{} predictions", logged.len());
    let modalities: Vec<_> = report["modality_weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["modality"].clone())
        .collect();
    for (who, out) in [("before the bridge", &early_out), ("half-way", &late_out)] {
        let heard = subscribed(out);
        assert!(heard.ended, "{who}: no last health message");
        // What the probabilities mean, without the model file.
        let model = &heard.model;
        assert_eq!(
            (&model["model"], &model["model_digest"], &model["classes"]),
            (&report["model"], &report["model_digest"], &report["classes"]),
            "{who}"
        );
        assert_eq!(
            model["modalities"],
            serde_json::Value::from(modalities.clone()),
            "{who}"
        );
        // Each is the recorder's prediction.
        for (key, p) in &heard.predictions {
            assert_eq!(as_logged(p), as_logged(&logged[key]), "{who}: {key:?}");
        }
        // From the first it got to each stream's end, nothing missing.
        for stream in 0..4 {
            let windows: Vec<u64> = heard
                .predictions
                .keys()
                .filter(|(s, _)| *s == stream)
                .map(|(_, w)| *w)
                .collect();
            let all: Vec<u64> = logged
                .keys()
                .filter(|(s, _)| *s == stream)
                .map(|(_, w)| *w)
                .collect();
            let from = all.iter().position(|w| Some(w) == windows.first()).unwrap();
            assert_eq!(windows, all[from..], "{who}: stream {stream}");
        }
    }
    // Before the bridge, nothing was missed at all (what came before it connected, the latest
    // made up for); half-way, the latest 16 of each foot came on joining.
    assert_eq!(subscribed(&early_out).predictions.len(), logged.len());
    let late = subscribed(&late_out);
    for stream in 0..4 {
        let latest = &late.latest[&stream];
        assert_eq!(latest.len(), 16, "stream {stream}: {latest:?}");
        assert!(latest.windows(2).all(|w| w[1] == w[0] + 1), "{latest:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
