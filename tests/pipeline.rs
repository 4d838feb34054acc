//! The pipeline end to end: real processes, real shared memory, one iceoryx2 prefix per test.

use std::time::Duration;

use e2e::{
    Process, RunFiles, kill, predictions_of, read_report, remove_run_files, repository, run_to_completion,
    scratch, shared_memory_files, shipped_model, unique_prefix,
};

/// The model card's test accuracy (windows cut at the true contacts).
fn card_accuracy() -> f64 {
    let text = std::fs::read_to_string(repository().join("models/haptr2-light.json")).unwrap();
    let card: serde_json::Value = serde_json::from_str(&text).unwrap();
    card["test"]["accuracy"].as_f64().unwrap()
}

#[test]
fn a_max_replay_of_the_test_walks_delivers_every_window_and_matches_the_model_card() {
    let prefix = unique_prefix("max");
    let _cleanup = RunFiles(prefix.clone());
    let out = scratch("max");
    let mut run = Process::start(
        "pipeline",
        &[
            "run",
            "--max",
            "--split",
            "test",
            "--prefix",
            &prefix,
            "--out",
            out.to_str().unwrap(),
        ],
        &prefix,
    );
    let status = run.wait(Duration::from_secs(600));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");

    let report = read_report(&out);
    let published = report["windows_published"].as_u64().unwrap();
    let expected = report["windows_expected"].as_u64().unwrap();
    assert_eq!(report["complete"], true);
    assert_eq!(report["streams"], 4);
    // auto picks the native engine for the shipped HAPTR2 Light, and every prediction says so.
    assert_eq!(report["engine"], "native");
    assert!(stderr.contains("haptr2-light on the native engine"), "{stderr}");
    assert_eq!(report["predictions_received"].as_u64().unwrap(), published);
    assert_eq!(report["lost"], 0);
    assert_eq!(report["samples_missing"], 0);
    assert_eq!(report["samples_sent"], report["samples_received_by_classifier"]);
    // Every reading of every test walk went through; the segmenter finds (nearly) every contact.
    assert!(
        expected > 1500,
        "the test walks have ~1550 contacts, got {expected}"
    );
    let found = report["contacts"]["found"].as_u64().unwrap();
    assert!(
        found as f64 >= 0.99 * expected as f64,
        "found {found} of {expected}"
    );
    assert!(report["contacts"]["false_windows"].as_u64().unwrap() <= expected / 100);
    // The card's test windows are cut at the true onsets, live ones at the segmenter's, and
    // the replay is another realisation of the same held-out walks. Measured live 0.831
    // against the card's 0.863 for the model trained on the revised generator (0.711 against
    // 0.724 for the one before it, which was less sensitive to a late onset). The segmenter's
    // regression this guards against, onsets not moved back to 4 N, cost 5.9 points.
    let accuracy = report["accuracy"].as_f64().unwrap();
    let card = card_accuracy();
    assert!(
        (accuracy - card).abs() <= 0.045,
        "live Acc {accuracy:.3} vs card {card:.3}"
    );
    for stage in ["end_to_end", "transport", "inference"] {
        assert_eq!(
            report["latency_us"][stage]["count"].as_u64().unwrap(),
            published,
            "{stage}"
        );
    }
    // The log has one line per prediction.
    let log = std::fs::read_to_string(out.join("predictions.jsonl")).unwrap();
    assert_eq!(log.lines().count() as u64, published);
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
    assert!(
        stderr.contains(&format!("report: {}", out.join("report.md").display())),
        "{stderr}"
    );
}

#[test]
fn a_recorded_runs_readings_replay_from_mcap_to_the_same_predictions_window_for_window() {
    let prefix = unique_prefix("mcap");
    let _cleanup = RunFiles(prefix.clone());
    let (recorded, replayed) = (scratch("mcap-recorded"), scratch("mcap-replayed"));
    let tour = ["--max", "--walks-per-terrain", "1", "--walk-seconds", "2.5"];
    run_to_completion(
        &prefix,
        &[
            &tour[..],
            &["--record-samples", "--out", recorded.to_str().unwrap()][..],
        ]
        .concat(),
    );
    let mcap_path = recorded.join("run.mcap");

    // The file is whole: its summary counts a channel of predictions and one of readings per
    // foot, each with a JSON Schema, and every reading (8 walks x 2.5 s x 400 Hz x 4 feet).
    let bytes = std::fs::read(&mcap_path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let stats = summary.stats.expect("statistics");
    let topics: std::collections::BTreeSet<&str> =
        summary.channels.values().map(|c| c.topic.as_str()).collect();
    for foot in 0..4 {
        assert!(
            topics.contains(format!("/terrain/stream/{foot}/prediction").as_str()),
            "{topics:?}"
        );
        assert!(
            topics.contains(format!("/terrain/stream/{foot}/sample").as_str()),
            "{topics:?}"
        );
    }
    assert!(
        summary
            .channels
            .values()
            .all(|c| c.schema.as_ref().is_some_and(|s| s.encoding == "jsonschema"))
    );
    let original = predictions_of(&recorded);
    assert_eq!(stats.message_count, 8 * 1000 * 4 + original.len() as u64);

    let stderr = run_to_completion(
        &prefix,
        &[
            "--max",
            "--mcap",
            mcap_path.to_str().unwrap(),
            "--out",
            replayed.to_str().unwrap(),
        ],
    );
    assert!(
        stderr.contains("32000 readings on 4 streams, 6 channels, 8000 ticks at 400.0 Hz"),
        "{stderr}"
    );
    let again = predictions_of(&replayed);
    assert!(original.len() > 50, "{} predictions", original.len());
    assert_eq!(again, original);
    let report = read_report(&replayed);
    assert_eq!(
        (report["complete"].as_bool(), report["lost"].as_u64()),
        (Some(true), Some(0))
    );
}

#[test]
fn a_model_imported_from_pytorch_runs_through_the_pipeline_on_the_shipped_models_windows() {
    let dir = scratch("imported");
    let fixture = repository().join("common/training/tests/fixtures/haptr2-authors");
    let model = dir.join("haptr2-authors.onnx");
    let mut import = Process::start(
        "terrain",
        &[
            "import",
            "--onnx",
            fixture.join("haptr2-authors.onnx").to_str().unwrap(),
            "--mapping",
            fixture.join("mapping.toml").to_str().unwrap(),
            "--out",
            model.to_str().unwrap(),
        ],
        "unused",
    );
    assert!(
        import.wait(Duration::from_secs(60)).success(),
        "{}",
        import.stderr_text()
    );

    let prefix = unique_prefix("imported");
    let _cleanup = RunFiles(prefix.clone());
    let tour = ["--max", "--walks-per-terrain", "1", "--walk-seconds", "2.5"];
    let (imported, shipped) = (dir.join("imported"), dir.join("shipped"));
    for (model, out) in [(&model, &imported), (&shipped_model(), &shipped)] {
        let args = ["--model", model.to_str().unwrap(), "--out", out.to_str().unwrap()];
        run_to_completion(&prefix, &[&tour[..], &args[..]].concat());
    }
    let report = read_report(&imported);
    assert_eq!(
        (report["complete"].as_bool(), report["lost"].as_u64()),
        (Some(true), Some(0))
    );
    assert_eq!(
        (report["model"].as_str(), report["engine"].as_str()),
        (Some("haptr2-light"), Some("tract"))
    );
    // The MAL's weights came through: one mean per modality of the mapping, summing to 1.
    let weights: Vec<(String, f64)> = report["modality_weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| {
            (
                w["modality"].as_str().unwrap().to_owned(),
                w["mean"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        weights.iter().map(|w| w.0.as_str()).collect::<Vec<_>>(),
        ["force", "torque"]
    );
    assert!((weights[0].1 + weights[1].1 - 1.0).abs() < 1e-3, "{weights:?}");
    // The same contacts cut into the same windows as for the shipped model, whose metadata the
    // mapping copied: the classifier ran the imported file unchanged.
    let place = |out: &std::path::Path| -> Vec<(u64, u64, u64)> {
        predictions_of(out).into_iter().map(|p| (p.0, p.2, p.3)).collect()
    };
    let windows = place(&imported);
    assert!(windows.len() > 50, "{} predictions", windows.len());
    assert_eq!(windows, place(&shipped));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_classifier_killed_mid_stream_is_named_and_the_run_is_stopped_and_cleaned_up() {
    let prefix = unique_prefix("kill");
    let _cleanup = RunFiles(prefix.clone());
    let out = scratch("kill");
    let mut run = Process::start(
        "pipeline",
        &[
            "run",
            "--duration",
            "60",
            "--prefix",
            &prefix,
            "--out",
            out.to_str().unwrap(),
        ],
        &prefix,
    );
    let started = run.wait_for_line("started classifier (pid ", Duration::from_secs(60));
    let pid: u32 = started
        .rsplit("(pid ")
        .next()
        .and_then(|rest| rest.trim_end_matches(')').parse().ok())
        .unwrap();
    run.wait_for_line("started publisher", Duration::from_secs(60));
    // Let a few contacts go through first.
    std::thread::sleep(Duration::from_secs(2));
    kill(pid);
    let status = run.wait(Duration::from_secs(30));
    let stderr = run.stderr_text();
    assert!(!status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("classifier (pid {pid}) killed by signal 9 (SIGKILL)")),
        "{stderr}"
    );
    // The recorder was stopped, not killed: it reported what it had, marked incomplete.
    let report = read_report(&out);
    assert_eq!(report["complete"], false);
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
}

#[test]
fn the_recorders_log_survives_its_own_sigkill() {
    let prefix = unique_prefix("log");
    let _cleanup = RunFiles(prefix.clone());
    let out = scratch("log");
    let model = shipped_model();
    let model = model.to_str().unwrap();
    // The three processes by hand, as in three terminals.
    let mut recorder = Process::start(
        "recorder",
        &["--model", model, "--out", out.to_str().unwrap()],
        &prefix,
    );
    recorder.wait_for_line("waiting for a classifier", Duration::from_secs(30));
    let mut classifier = Process::start("classifier", &["--model", model, "--status-every", "0"], &prefix);
    classifier.wait_for_line("waiting for one", Duration::from_secs(30));
    // About 40 windows a second, so the dead recorder's 256-message buffer fills long before
    // the end: the classifier must notice and go on.
    let mut publisher = Process::start("publisher", &["--speed", "8", "--duration", "120"], &prefix);

    let log = out.join("predictions.jsonl");
    let lines = |path: &std::path::Path| {
        std::fs::read_to_string(path)
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    // Three seconds of predictions: the recorder has finished a chunk of run.mcap since.
    while lines(&log) < 120 {
        assert!(
            std::time::Instant::now() < deadline,
            "no 120 predictions within 60 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let before = lines(&log);
    let killed_ns = common::clock::monotonic_ns();
    recorder.signal(rustix::process::Signal::KILL);
    recorder.wait(Duration::from_secs(10));
    let text = std::fs::read_to_string(&log).unwrap();
    let after: Vec<serde_json::Value> = text
        .lines()
        .map(|line| serde_json::from_str(line).expect("every line is whole"))
        .collect();
    assert!(
        after.len() >= before,
        "{} lines after the kill, {before} before",
        after.len()
    );
    assert!(text.ends_with('\n'));
    let streams: std::collections::BTreeSet<u64> =
        after.iter().map(|p| p["stream"].as_u64().unwrap()).collect();
    assert_eq!(streams.len(), 4, "all four feet are in the log");
    // run.mcap has no summary or footer, but reads up to its last whole chunk: the log's
    // predictions in the same order, all but those of the last second before the kill.
    let file = std::io::BufReader::new(std::fs::File::open(out.join("run.mcap")).unwrap());
    let recorded: Vec<_> = mcap::io::MessageReader::new(file).map_while(Result::ok).collect();
    assert!(recorded.len() >= 20, "{} predictions in run.mcap", recorded.len());
    for (message, logged) in recorded.iter().zip(&after) {
        let json: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        assert_eq!(
            (&json["stream"], &json["window"], &json["class"]),
            (&logged["stream"], &logged["window"], &logged["class"])
        );
    }
    let last_ns = recorded.last().unwrap().log_time;
    let unrecorded_s = killed_ns.saturating_sub(last_ns) as f64 / 1e9;
    // A chunk is finished every second; the rest is the tick's own scheduling.
    assert!(
        unrecorded_s < 1.5,
        "the last recorded prediction came {unrecorded_s:.3} s before the kill"
    );
    eprintln!(
        "run.mcap after SIGKILL: {} of {} predictions, the last {unrecorded_s:.3} s before the kill",
        recorded.len(),
        after.len()
    );
    // The rest of the pipeline carries on without its recorder.
    assert!(
        publisher.wait(Duration::from_secs(60)).success(),
        "{}",
        publisher.stderr_text()
    );
    classifier.wait_for_line("a recorder died; removed 1 dead node(s)", Duration::from_secs(10));
    classifier.signal(rustix::process::Signal::INT);
    assert!(
        classifier.wait(Duration::from_secs(30)).success(),
        "{}",
        classifier.stderr_text()
    );
    remove_run_files(&prefix);
}

#[test]
fn the_classifier_survives_a_publisher_restart_and_a_second_publisher_is_refused() {
    let prefix = unique_prefix("restart");
    let _cleanup = RunFiles(prefix.clone());
    let model = shipped_model();
    let model = model.to_str().unwrap();
    let replay = ["--speed", "4", "--duration", "6", "--split", "test"];
    let run = |name: &str, classifier: Option<&mut Process>| -> serde_json::Value {
        let out = scratch(name);
        let mut recorder = Process::start(
            "recorder",
            &["--model", model, "--out", out.to_str().unwrap()],
            &prefix,
        );
        recorder.wait_for_line("waiting for a classifier", Duration::from_secs(30));
        if let Some(classifier) = classifier {
            classifier.wait_for_line("waiting for one", Duration::from_secs(30));
        }
        let mut publisher = Process::start("publisher", &replay, &prefix);
        publisher.wait_for_line("waiting for 1 reader", Duration::from_secs(30));
        // The stream is taken: a second publisher is told so and exits.
        let mut second = Process::start("publisher", &replay, &prefix);
        assert!(!second.wait(Duration::from_secs(30)).success());
        let writer = format!(
            "\"terrain/samples\" already has its one writer: node \"publisher\" (pid {})",
            publisher.pid()
        );
        assert!(second.stderr_text().contains(&writer), "{}", second.stderr_text());
        assert!(
            publisher.wait(Duration::from_secs(60)).success(),
            "{}",
            publisher.stderr_text()
        );
        assert!(
            recorder.wait(Duration::from_secs(30)).success(),
            "{}",
            recorder.stderr_text()
        );
        read_report(&out)
    };
    let mut classifier = Process::start("classifier", &["--model", model, "--status-every", "0"], &prefix);
    let first = run("restart1", Some(&mut classifier));
    // The same replay again, with a new recorder, through the same classifier.
    let second = run("restart2", None);
    for report in [&first, &second] {
        assert_eq!(report["complete"], true);
        assert_eq!(report["lost"], 0);
        assert_eq!(report["predictions_received"], report["windows_published"]);
    }
    // Every stream started over: the second run is the first one again, window for window.
    assert!(first["predictions_received"].as_u64().unwrap() >= 25);
    assert_eq!(first["predictions_received"], second["predictions_received"]);
    assert_eq!(first["confusion"], second["confusion"]);
    classifier.signal(rustix::process::Signal::INT);
    assert!(classifier.wait(Duration::from_secs(30)).success());
    assert!(
        classifier.stderr_text().contains("8 streams ended"),
        "{}",
        classifier.stderr_text()
    );
    remove_run_files(&prefix);
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
}

/// Starts a recorder of `model` into `out` and waits until it listens.
fn start_recorder(model: &str, out: &std::path::Path, prefix: &str) -> Process {
    let mut recorder = Process::start(
        "recorder",
        &["--model", model, "--out", out.to_str().unwrap()],
        prefix,
    );
    recorder.wait_for_line("waiting for a classifier", Duration::from_secs(30));
    recorder
}

/// Starts a classifier of `model` (without a status line, with `extra` options) and waits
/// until it waits for a publisher.
fn start_classifier(model: &str, extra: &[&str], prefix: &str) -> Process {
    let args: Vec<&str> = ["--model", model, "--status-every", "0"]
        .into_iter()
        .chain(extra.iter().copied())
        .collect();
    let mut classifier = Process::start("classifier", &args, prefix);
    classifier.wait_for_line("waiting for one", Duration::from_secs(30));
    classifier
}

/// Stops a process with Ctrl-C and checks that it ended cleanly.
fn stop_cleanly(mut process: Process) {
    process.signal(rustix::process::Signal::INT);
    assert!(
        process.wait(Duration::from_secs(30)).success(),
        "{}",
        process.stderr_text()
    );
}

/// Waits until the predictions log in `out` has `lines` lines.
/// The publisher ends its replay, the recorder then stops with an incomplete report (exit
/// status 3), the classifier is stopped: the report.
fn end_incomplete_run(
    mut publisher: Process,
    mut recorder: Process,
    classifier: Process,
    out: &std::path::Path,
) -> serde_json::Value {
    assert!(
        publisher.wait(Duration::from_secs(60)).success(),
        "{}",
        publisher.stderr_text()
    );
    assert_eq!(
        recorder.wait(Duration::from_secs(30)).code(),
        Some(3),
        "{}",
        recorder.stderr_text()
    );
    stop_cleanly(classifier);
    read_report(out)
}

fn wait_for_predictions(out: &std::path::Path, lines: usize) {
    let log = out.join("predictions.jsonl");
    let started = std::time::Instant::now();
    while std::fs::read_to_string(&log).map_or(0, |t| t.lines().count()) < lines {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "no predictions in {}",
            log.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The finding: a classifier restarted mid-run used to leave a report that said
/// `complete: true, lost 0` while a quarter of the readings were never classified, with more
/// predictions than windows published.
#[test]
fn a_classifier_restarted_mid_run_leaves_an_incomplete_report_that_says_where_the_readings_went() {
    let prefix = unique_prefix("reclassify");
    let _cleanup = RunFiles(prefix.clone());
    let model = shipped_model();
    let model = model.to_str().unwrap();
    let out = scratch("reclassify");
    let mut recorder = start_recorder(model, &out, &prefix);
    let mut first = start_classifier(model, &[], &prefix);
    let mut publisher = Process::start(
        "publisher",
        &["--speed", "1", "--duration", "8", "--split", "test"],
        &prefix,
    );
    // Let the first classifier publish a few windows, then kill it and start another: the
    // publisher (or the new classifier) removes what the dead one left, and the replay goes on.
    wait_for_predictions(&out, 5);
    first.signal(rustix::process::Signal::KILL);
    assert!(!first.wait(Duration::from_secs(30)).success());
    // Not waited for: the publisher goes on meanwhile.
    let second = Process::start("classifier", &["--model", model, "--status-every", "0"], &prefix);
    assert!(
        publisher.wait(Duration::from_secs(60)).success(),
        "{}",
        publisher.stderr_text()
    );
    // Incomplete: the recorder says so in its exit status and in the report.
    let status = recorder.wait(Duration::from_secs(30));
    assert_eq!(status.code(), Some(3), "{}", recorder.stderr_text());
    stop_cleanly(second);

    let report = read_report(&out);
    let n = |key: &str| report[key].as_u64().unwrap();
    assert_eq!(report["complete"], false);
    let from_stopped = n("predictions_from_stopped_classifiers");
    assert!(from_stopped >= 5, "{report:#}");
    assert_eq!(n("predictions_received"), n("windows_published") + from_stopped);
    assert_eq!(n("lost"), 0);
    // Every reading sent is accounted for: the successor's, none connected, the stopped one's.
    assert!(n("samples_to_stopped_classifier") > 0, "{report:#}");
    assert_eq!(
        n("samples_sent"),
        n("samples_received_by_classifier")
            + n("samples_unheard")
            + n("samples_to_stopped_classifier")
            + n("samples_missing")
    );
    let reasons: Vec<&str> = report["incomplete"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap())
        .collect();
    // One per stream (and one more per stream where readings came while no classifier ran).
    let restarts = reasons
        .iter()
        .filter(|r| r.contains("went to a classifier that stopped before the end"))
        .count();
    assert_eq!(restarts, 4, "{reasons:?}");
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(markdown.contains("Incomplete:\n- publisher run "), "{markdown}");
    remove_run_files(&prefix);
}

/// A publisher killed mid-run and a new one: one recorder reports the two runs apart, the
/// first without its end of stream, the second whole.
#[test]
fn a_recorder_reports_a_killed_publisher_and_its_successor_as_two_runs() {
    let prefix = unique_prefix("republish");
    let _cleanup = RunFiles(prefix.clone());
    let model = shipped_model();
    let model = model.to_str().unwrap();
    let out = scratch("republish");
    let recorder = start_recorder(model, &out, &prefix);
    let classifier = start_classifier(model, &[], &prefix);
    let replay = ["--speed", "2", "--duration", "8", "--split", "test"];
    let mut first = Process::start("publisher", &replay, &prefix);
    wait_for_predictions(&out, 5);
    first.signal(rustix::process::Signal::KILL);
    assert!(!first.wait(Duration::from_secs(30)).success());
    let second = Process::start("publisher", &replay, &prefix);
    // The latest run ended: the recorder stops, incomplete because the first run did not end.
    let report = end_incomplete_run(second, recorder, classifier, &out);
    let runs = report["publisher_runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2, "{report:#}");
    let streams = |run: &serde_json::Value| run["streams"].as_array().unwrap().clone();
    assert!(streams(&runs[0]).iter().all(|s| s["ended"] == false));
    assert!(
        streams(&runs[0])
            .iter()
            .map(|s| s["predictions_received"].as_u64().unwrap())
            .sum::<u64>()
            >= 5
    );
    for s in streams(&runs[1]) {
        assert_eq!(s["ended"], true);
        assert_eq!(s["samples_sent"], s["samples_received"], "{s:#}");
        assert_eq!(s["windows_published"], s["predictions_received"], "{s:#}");
        assert_eq!(s["lost"], 0);
    }
    let reasons = report["incomplete"].as_array().unwrap();
    assert_eq!(reasons.len(), 4, "one per stream of the first run: {reasons:?}");
    assert!(
        reasons
            .iter()
            .all(|r| r.as_str().unwrap().contains("no end of stream"))
    );
    remove_run_files(&prefix);
}

/// A recorder started while a run goes on gets the following predictions; its report says
/// from when, and does not call the earlier windows lost.
#[test]
fn a_late_recorder_reports_from_when_it_started() {
    let prefix = unique_prefix("laterec");
    let _cleanup = RunFiles(prefix.clone());
    let model = shipped_model();
    let model = model.to_str().unwrap();
    let classifier = start_classifier(model, &["--readers", "0"], &prefix);
    let mut publisher = Process::start(
        "publisher",
        &["--speed", "2", "--duration", "8", "--split", "test"],
        &prefix,
    );
    publisher.wait_for_line("waiting for 1 reader", Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(1));
    let out = scratch("laterec");
    let recorder = start_recorder(model, &out, &prefix);
    let report = end_incomplete_run(publisher, recorder, classifier, &out);
    let n = |key: &str| report[key].as_u64().unwrap();
    let after = report["publisher_runs"][0]["recorder_started_after_s"]
        .as_f64()
        .unwrap();
    assert!(after >= 1.0, "{report:#}");
    assert!(n("windows_before_recorder") > 0, "{report:#}");
    assert!(n("predictions_received") > 0, "{report:#}");
    assert_eq!(n("lost"), 0, "{report:#}");
    assert_eq!(
        n("windows_published"),
        n("predictions_received") + n("windows_before_recorder")
    );
    assert!(
        std::fs::read_to_string(out.join("report.md"))
            .unwrap()
            .contains("The recorder started "),
    );
    remove_run_files(&prefix);
}

#[test]
fn ctrl_c_on_the_launcher_ends_the_streams_and_leaves_a_complete_report() {
    let prefix = unique_prefix("stop");
    let _cleanup = RunFiles(prefix.clone());
    let out = scratch("stop");
    let mut run = Process::start(
        "pipeline",
        &[
            "run",
            "--duration",
            "120",
            "--prefix",
            &prefix,
            "--out",
            out.to_str().unwrap(),
        ],
        &prefix,
    );
    run.wait_for_line("started publisher", Duration::from_secs(60));
    std::thread::sleep(Duration::from_secs(2));
    run.signal(rustix::process::Signal::INT);
    let status = run.wait(Duration::from_secs(30));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains("stopped early"), "{stderr}");
    let report = read_report(&out);
    assert_eq!(report["complete"], true);
    assert_eq!(report["lost"], 0);
    assert_eq!(report["predictions_received"], report["windows_published"]);
    let sent = report["samples_sent"].as_u64().unwrap();
    assert!(
        sent > 0 && sent < 120 * 1600,
        "{sent} readings: stopped well before the end"
    );
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
}

/// Whether a process runs (a zombie waiting for its new parent to reap it does not).
fn is_running(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|stat| {
            let state = stat.rsplit(')').next().unwrap_or("").trim_start().chars().next();
            !matches!(state, Some('Z') | Some('X') | None)
        })
        .unwrap_or(false)
}

#[test]
fn the_processes_do_not_outlive_a_killed_launcher() {
    let prefix = unique_prefix("orphans");
    let _cleanup = RunFiles(prefix.clone());
    let out = scratch("orphans");
    let mut run = Process::start(
        "pipeline",
        &[
            "run",
            "--duration",
            "60",
            "--prefix",
            &prefix,
            "--out",
            out.to_str().unwrap(),
        ],
        &prefix,
    );
    run.wait_for_line("started publisher", Duration::from_secs(60));
    let pids: Vec<u32> = run
        .stderr_text()
        .lines()
        .filter_map(|line| line.split("(pid ").nth(1))
        .filter_map(|rest| rest.trim_end_matches(')').parse().ok())
        .collect();
    assert_eq!(pids.len(), 3, "{}", run.stderr_text());
    std::thread::sleep(Duration::from_secs(1));
    run.signal(rustix::process::Signal::KILL);
    run.wait(Duration::from_secs(10));
    let deadline = std::time::Instant::now() + Duration::from_secs(15);
    while pids.iter().any(|&pid| is_running(pid)) {
        assert!(
            std::time::Instant::now() < deadline,
            "still running: {:?}",
            pids.iter().filter(|&&p| is_running(p)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    remove_run_files(&prefix);
}

/// The kill storm of `pipeline stress`, ten rounds: each SIGKILLs the publisher, the
/// classifier, the recorder or the launcher at a random moment (start-up included), and checks
/// the death named within 3 s, a non-zero exit, no process and no shared-memory file left, a
/// whole predictions log and every prediction the recorder counted in it.
#[test]
fn ten_random_kills_are_each_named_and_leave_nothing_behind() {
    let out = scratch("stress");
    // The storm bounds each round itself (a run not ended 30 s after its kill counts as hung).
    let storm = std::process::Command::new(e2e::binary("pipeline"))
        .args([
            "stress",
            "--kills",
            "10",
            "--seed",
            "1",
            "--out",
            out.to_str().unwrap(),
        ])
        .current_dir(repository())
        .output()
        .unwrap();
    let output = String::from_utf8_lossy(&storm.stdout);
    assert!(
        storm.status.success(),
        "{output}\n{}",
        String::from_utf8_lossy(&storm.stderr)
    );
    assert!(output.trim_end().ends_with("survived 10/10"), "{output}");
    // Every kind of victim came up in the ten.
    for victim in ["| publisher |", "| classifier |", "| recorder |", "| launcher |"] {
        assert!(output.contains(victim), "{victim}: {output}");
    }
}

/// A recording the recorder went on in new files (here every second, `[recorder] args`)
/// replays from its first file as one: every file whole, the same predictions window for
/// window.
#[test]
fn a_recording_split_into_files_replays_from_its_first_as_one() {
    let prefix = unique_prefix("split");
    let _cleanup = RunFiles(prefix.clone());
    let (recorded, replayed) = (scratch("split-recorded"), scratch("split-replayed"));
    let config = recorded.join("run.toml");
    std::fs::write(&config, "[recorder]\nargs = [\"--split-seconds\", \"1\"]\n").unwrap();
    let stderr = run_to_completion(
        &prefix,
        &[
            "--config",
            config.to_str().unwrap(),
            "--speed",
            "8",
            "--walks-per-terrain",
            "1",
            "--walk-seconds",
            "2.5",
            "--record-samples",
            "--out",
            recorded.to_str().unwrap(),
        ],
    );
    let files = common::recording_files::recording_set(&recorded.join("run.mcap"));
    assert!(files.len() >= 2, "{files:?}\n{stderr}");
    let mut readings = 0;
    for file in &files {
        let bytes = std::fs::read(file).unwrap();
        let summary = mcap::Summary::read(&bytes)
            .unwrap()
            .expect("each file whole, with a summary");
        let stats = summary.stats.expect("statistics");
        readings += summary
            .channels
            .values()
            .filter(|c| c.topic.ends_with("/sample"))
            .map(|c| stats.channel_message_counts.get(&c.id).copied().unwrap_or(0))
            .sum::<u64>();
    }
    assert_eq!(readings, 8 * 1000 * 4);
    let stderr = run_to_completion(
        &prefix,
        &[
            "--max",
            "--mcap",
            recorded.join("run.mcap").to_str().unwrap(),
            "--out",
            replayed.to_str().unwrap(),
        ],
    );
    assert!(stderr.contains("32000 readings on 4 streams"), "{stderr}");
    assert_eq!(predictions_of(&replayed), predictions_of(&recorded));
    assert_eq!(read_report(&replayed)["complete"], true);
}
