//! A run under faults that are not crashes: processes paused and resumed, readers that die with
//! a full buffer. Each run says what happened and claims no more than it counted.

use std::time::Duration;

use e2e::{
    Process, RunFiles, read_report, run_to_completion, scratch, send_signal, shared_memory_files,
    unique_prefix,
};
use rustix::process::Signal;

/// `pipeline run ARGS --prefix PREFIX --out OUT`, started and past its publisher's start.
fn start_run(prefix: &str, out: &std::path::Path, args: &[&str]) -> Process {
    let mut run = Process::start(
        "pipeline",
        &[
            &["run"][..],
            args,
            &["--prefix", prefix, "--out", out.to_str().unwrap()][..],
        ]
        .concat(),
        prefix,
    );
    run.wait_for_line("pipeline: started publisher", Duration::from_secs(60));
    run
}

/// The pids the launcher gave for its processes, by name (`pipeline: started NAME (pid N)`).
fn started_pids(run: &mut Process) -> Vec<(String, u32)> {
    run.stderr_text()
        .lines()
        .filter_map(|line| line.strip_prefix("pipeline: started "))
        .filter_map(|rest| {
            let (name, pid) = rest.split_once(" (pid ")?;
            Some((name.to_owned(), pid.trim_end_matches(')').parse().ok()?))
        })
        .collect()
}

/// Ctrl-Z and `fg`, a debugger's break, a container pause: every process of a run, the
/// launcher and the bridge included, stopped for 0.2 s and resumed, and then sent a lone
/// SIGCONT, goes on as if nothing happened. The run replays its whole source and its report
/// accounts for every window, once.
#[test]
fn pausing_any_process_of_a_run_for_a_moment_ends_nothing() {
    let prefix = unique_prefix("pauses");
    let _cleanup = RunFiles(prefix.clone());
    let out = scratch("pauses");
    // 24 s of stream at 4x: 6 s, long enough for the pauses below.
    let mut run = start_run(
        &prefix,
        &out,
        &[
            "--duration",
            "24",
            "--speed",
            "4",
            "--bridge",
            &format!("pauses{}", std::process::id()),
        ],
    );
    let mut pids = started_pids(&mut run);
    let names: Vec<&str> = pids.iter().map(|(name, _)| name.as_str()).collect();
    assert_eq!(names, ["recorder", "classifier", "bridge", "publisher"]);
    pids.push(("launcher".to_owned(), run.pid()));
    for (name, pid) in &pids {
        eprintln!("pausing the {name} (pid {pid})");
        send_signal(*pid, Signal::STOP);
        std::thread::sleep(Duration::from_millis(200));
        send_signal(*pid, Signal::CONT);
        std::thread::sleep(Duration::from_millis(100));
        send_signal(*pid, Signal::CONT);
        std::thread::sleep(Duration::from_millis(200));
    }
    let status = run.wait(Duration::from_secs(60));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");
    assert!(!stderr.contains("the run goes on without it"), "{stderr}");
    let report = read_report(&out);
    assert_eq!(report["complete"], true, "{report}");
    assert_eq!(report["end_reason"], "duration", "{report}");
    // The whole source: 24 s of four feet at 400 Hz.
    assert_eq!(report["samples_sent"], 24 * 400 * 4, "{report}");
    assert_eq!(report["lost"], 0);
    assert_eq!(report["contacts"]["duplicate_windows"], 0);
    assert_eq!(report["predictions_received"], report["windows_published"]);
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
}

/// A recorder paused for longer than the classifier waits on a full reader (0.5 s) while
/// predictions keep coming is a stalled reader: the run fails and names it, and its report is
/// not complete.
#[test]
fn a_recorder_paused_beyond_the_classifiers_bound_is_named_as_stalled() {
    let prefix = unique_prefix("longpause");
    let _cleanup = RunFiles(prefix.clone());
    let out = scratch("longpause");
    let mut run = start_run(&prefix, &out, &["--max"]);
    let recorder = started_pids(&mut run)
        .into_iter()
        .find_map(|(name, pid)| (name == "recorder").then_some(pid))
        .unwrap();
    send_signal(recorder, Signal::STOP);
    std::thread::sleep(Duration::from_secs(3));
    send_signal(recorder, Signal::CONT);
    let status = run.wait(Duration::from_secs(60));
    let stderr = run.stderr_text();
    assert!(!status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "a reader of \"terrain/predictions\" stopped taking messages (it may have stalled or died): node \"recorder\" (pid {recorder})"
        )),
        "{stderr}"
    );
    if out.join("report.json").exists() {
        assert_eq!(read_report(&out)["complete"], false);
    }
}

/// A reader killed with its buffer full holds up every send until the writer's bound; the
/// writer then removes it, and the readers that are alive, which got the message already, do
/// not get it again: every reading once, in order.
#[test]
fn a_reader_that_dies_with_a_full_buffer_costs_the_others_no_duplicate() {
    use common::clock::monotonic_ns;
    use common::messages::{GroundTruth, MAX_CHANNELS, RunId, SensorSample};
    use common::transport::{self, SENSOR_TOPIC, SensorServices};

    let prefix = unique_prefix("deadreader");
    let _cleanup = RunFiles(prefix.clone());
    let config = transport::config(&prefix).unwrap();
    let (node, _) = transport::create_node("probe-sender", &config).unwrap();
    let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
    let writer = services.writer(Duration::from_millis(100)).unwrap();
    // The reader that dies: another process, so that its node is dead once it is killed.
    let mut doomed = Process::start("pipeline", &["probe-receive", "--prefix", &prefix], &prefix);
    let alive = {
        let config = config.clone();
        std::thread::spawn(move || {
            let (node, _) = transport::create_node("reader", &config).unwrap();
            let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
            let reader = services.reader().unwrap();
            let mut received = Vec::new();
            loop {
                reader.handle_wakeups().unwrap();
                match reader.receive().unwrap() {
                    Some(sample) => received.push(sample.sequence),
                    None if reader.receive_end().unwrap().is_some() => return received,
                    None => std::thread::sleep(Duration::from_micros(200)),
                }
            }
        })
    };
    writer.wait_for_readers(2, Some(Duration::from_secs(30))).unwrap();
    doomed.signal(Signal::KILL);
    doomed.wait(Duration::from_secs(10));
    let count = SENSOR_TOPIC.reader_buffer as u64 + 100;
    let run = RunId::now();
    let mut cleaned = 0;
    for sequence in 0..count {
        let sample = SensorSample {
            sequence,
            sensor_time_ns: 0,
            publish_time_ns: monotonic_ns(),
            publisher_run: run,
            stream_id: 0,
            channel_count: 6,
            values: [0.0; MAX_CHANNELS],
            evaluation_truth: GroundTruth::UNKNOWN,
        };
        cleaned += writer.send_past_dead_readers(&node, sample).unwrap().1;
        writer.notify().unwrap();
    }
    writer
        .send_end(common::messages::EndOfStream {
            samples_sent: count,
            samples_unheard: 0,
            contacts_announced: 0,
            publish_time_ns: monotonic_ns(),
            publisher_run: run,
            stream_id: 0,
            stream_count: 1,
            ticks_replayed: count,
            source_ticks: count,
            end_reason: common::messages::EndReason::SourceEnd as u32,
            reserved: 0,
        })
        .unwrap();
    let received = alive.join().unwrap();
    assert_eq!(cleaned, 1);
    assert_eq!(received, (0..count).collect::<Vec<_>>());
}

/// One flipped byte in the middle of a recording: the replay refuses the file and names where
/// it stops being MCAP; with --allow-truncated it replays what comes before, and the run ends
/// incomplete, its report saying why, with a non-zero exit.
#[test]
fn a_damaged_recording_is_refused_or_replayed_only_as_far_as_it_goes_and_never_complete() {
    let prefix = unique_prefix("damaged");
    let _cleanup = RunFiles(prefix.clone());
    let (recorded, replayed) = (scratch("damaged-recorded"), scratch("damaged-replayed"));
    run_to_completion(
        &prefix,
        &[
            "--max",
            "--walks-per-terrain",
            "1",
            "--walk-seconds",
            "2.5",
            "--record-samples",
            "--out",
            recorded.to_str().unwrap(),
        ],
    );
    let path = recorded.join("run.mcap");
    let mut bytes = std::fs::read(&path).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    let replay = |extra: &[&str]| {
        let mut run = Process::start(
            "pipeline",
            &[
                &["run", "--max", "--mcap", path.to_str().unwrap()][..],
                extra,
                &["--prefix", &prefix, "--out", replayed.to_str().unwrap()][..],
            ]
            .concat(),
            &prefix,
        );
        let status = run.wait(Duration::from_secs(120));
        (status, run.stderr_text())
    };
    let (status, stderr) = replay(&[]);
    assert!(!status.success(), "{stderr}");
    // Named where it is damaged: the chunk that stops being MCAP, or the message in it that
    // stops being a reading.
    assert!(
        stderr.contains(&format!("publisher: error: {}", path.display()))
            && (stderr.contains("stops being readable MCAP after") || stderr.contains(" message ")),
        "{stderr}"
    );
    // The recorder, started first, reports that nothing came.
    assert_eq!(read_report(&replayed)["predictions_received"], 0);
    assert_eq!(read_report(&replayed)["complete"], false);

    let (status, stderr) = replay(&["--allow-truncated"]);
    assert!(!status.success(), "{stderr}");
    assert!(stderr.contains("the report is incomplete"), "{stderr}");
    let report = read_report(&replayed);
    assert_eq!(report["complete"], false, "{report}");
    assert_eq!(report["end_reason"], "cut_short", "{report}");
    let runs = &report["publisher_runs"][0];
    let (sent, holds) = (runs["ticks_replayed"].as_u64().unwrap(), 8000);
    assert!(sent > 0 && sent < holds, "{sent} of {holds} ticks");
    assert!(
        report["incomplete"][0]
            .as_str()
            .unwrap()
            .contains("its source was cut short or damaged"),
        "{report}"
    );
}

/// The output folder removed in the middle of a run: the recorder writes the predictions' log
/// and the MCAP file under way back from its open files, says so, and the report is whole.
#[test]
fn an_output_folder_removed_mid_run_is_written_back_whole() {
    let prefix = unique_prefix("rmout");
    let _cleanup = RunFiles(prefix.clone());
    let out = scratch("rmout");
    let mut run = start_run(
        &prefix,
        &out,
        &["--duration", "16", "--speed", "4", "--record-samples"],
    );
    std::thread::sleep(Duration::from_secs(2));
    std::fs::remove_dir_all(&out).unwrap();
    let status = run.wait(Duration::from_secs(60));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");
    for file in ["predictions.jsonl", "run.mcap"] {
        assert!(
            stderr.contains(&format!(
                "{} was removed during the run",
                out.join(file).display()
            )),
            "{file}: {stderr}"
        );
    }
    let report = read_report(&out);
    assert_eq!(report["complete"], true, "{report}");
    let bytes = std::fs::read(out.join("run.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a whole file, with its summary");
    let stats = summary.stats.expect("statistics");
    let predictions = report["predictions_received"].as_u64().unwrap();
    assert_eq!(stats.message_count, 16 * 400 * 4 + predictions);
}
