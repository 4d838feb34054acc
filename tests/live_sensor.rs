//! A live F/T sensor as the publisher's source: a simulator of ATI's Net F/T (RDT over UDP on
//! 127.0.0.1) streams a foot's readings at 1 kHz, and drops packets on purpose. The run's
//! predictions must equal those of the same readings written from a file (the Python writer
//! into `--publisher external`), and every dropped packet must be one missing reading.

use std::collections::BTreeSet;
use std::net::UdpSocket;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e::{
    Process, RunFiles, clients_python, logged_windows, read_report, repository,
    run_waiting_for_an_outside_writer, scratch, unique_prefix,
};

/// The sensor's calibration in the test: 1e-5 N (N·m) per count.
const COUNTS_PER_UNIT: f64 = 100_000.0;

/// A Net F/T sensor on loopback: answers the RDT start request by streaming `counts` at
/// 1 kHz (RDT sequence numbers from 1), leaving out the packets whose index is in `dropped`,
/// then falls silent.
fn simulator(counts: Vec<[i32; 6]>, dropped: BTreeSet<usize>) -> (String, std::thread::JoinHandle<()>) {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let address = socket.local_addr().unwrap().to_string();
    let handle = std::thread::spawn(move || {
        let mut request = [0u8; 16];
        socket.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        let (len, client) = socket.recv_from(&mut request).unwrap();
        assert_eq!(
            &request[..len],
            &publisher::source::rdt_request(2, 0),
            "the start request"
        );
        let started = Instant::now();
        for (i, counts) in counts.iter().enumerate() {
            if let Some(wait) = (Duration::from_millis(1) * i as u32).checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
            if dropped.contains(&i) {
                continue;
            }
            let record = publisher::source::RdtRecord {
                rdt_sequence: i as u32 + 1,
                ft_sequence: i as u32,
                status: 0,
                counts: *counts,
            };
            socket.send_to(&record.to_bytes(), client).unwrap();
        }
    });
    (address, handle)
}

/// Foot 0's readings of a recorded run, as a sensor's counts.
fn foot_counts(mcap: &Path) -> Vec<[i32; 6]> {
    let bytes = std::fs::read(mcap).unwrap();
    let mut readings: Vec<(u64, [i32; 6])> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "/terrain/stream/0/sample")
        .map(|m| {
            let r: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let values = r["values"].as_array().unwrap();
            let counts =
                std::array::from_fn(|c| (values[c].as_f64().unwrap() * COUNTS_PER_UNIT).round() as i32);
            (r["sequence"].as_u64().unwrap(), counts)
        })
        .collect();
    readings.sort_by_key(|(sequence, _)| *sequence);
    readings.into_iter().map(|(_, counts)| counts).collect()
}

/// The same counts as the Python writer's JSON lines: the values the publisher computes from
/// them, one stream, no ground truth.
fn counts_as_json_lines(counts: &[[i32; 6]], lines: &Path) {
    let text: String = counts
        .iter()
        .enumerate()
        .map(|(sequence, counts)| {
            let values: Vec<f32> = counts
                .iter()
                .map(|&c| (f64::from(c) / COUNTS_PER_UNIT) as f32)
                .collect();
            format!(
                "{}\n",
                serde_json::json!({ "stream": 0, "sequence": sequence, "values": values })
            )
        })
        .collect();
    std::fs::write(lines, text).unwrap();
}

fn netft_run(prefix: &str, out: &Path, address: &str) -> Process {
    let counts = COUNTS_PER_UNIT.to_string();
    Process::start(
        "pipeline",
        &[
            "run",
            "--prefix",
            prefix,
            "--out",
            out.to_str().unwrap(),
            "--netft",
            address,
            "--netft-counts-per-force",
            &counts,
            "--netft-counts-per-torque",
            &counts,
            "--netft-silence",
            "0.5",
        ],
        prefix,
    )
}

#[test]
fn a_simulated_net_ft_sensor_at_1_khz_gives_the_file_replays_predictions_and_counts_its_dropped_packets() {
    let dir = scratch("live_sensor");
    // A foot's readings: 16 s of the first test walks, recorded.
    let recorded_prefix = unique_prefix("netft_recorded");
    let _recorded_cleanup = RunFiles(recorded_prefix.clone());
    let recorded = dir.join("recorded");
    let mut recording = Process::start(
        "pipeline",
        &[
            "run",
            "--prefix",
            &recorded_prefix,
            "--out",
            recorded.to_str().unwrap(),
            "--split",
            "test",
            "--duration",
            "16",
            "--max",
            "--record-samples",
        ],
        &recorded_prefix,
    );
    assert!(
        recording.wait(Duration::from_secs(300)).success(),
        "{}",
        recording.stderr_text()
    );
    let counts = foot_counts(&recorded.join("run.mcap"));
    assert_eq!(counts.len(), 6400);

    // The sensor, nothing dropped.
    let prefix = unique_prefix("netft");
    let _cleanup = RunFiles(prefix.clone());
    let (address, sensor) = simulator(counts.clone(), BTreeSet::new());
    let live = dir.join("live");
    let mut run = netft_run(&prefix, &live, &address);
    assert!(
        run.wait(Duration::from_secs(120)).success(),
        "{}",
        run.stderr_text()
    );
    sensor.join().unwrap();
    assert!(
        run.stderr_text()
            .contains("sent nothing for 0.5 s after 6400 readings; the stream ends"),
        "{}",
        run.stderr_text()
    );
    let report = read_report(&live);
    assert_eq!(report["complete"], true);
    assert_eq!(report["samples_missing"], 0);
    assert_eq!(report["samples_sent"], 6400);
    let live_predictions = logged_windows(&live);
    assert!(live_predictions.len() >= 10, "{}", live_predictions.len());

    // The same readings from a file.
    let file = dir.join("readings.jsonl");
    counts_as_json_lines(&counts, &file);
    let file_prefix = unique_prefix("netft_file");
    let _file_cleanup = RunFiles(file_prefix.clone());
    let replayed = dir.join("file");
    let mut file_run = run_waiting_for_an_outside_writer(&file_prefix, &replayed);
    let writer = Command::new(clients_python())
        .arg(repository().join("clients/python/examples/write_readings.py"))
        .args(["--prefix", &file_prefix, "--readings", file.to_str().unwrap()])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(writer.success());
    assert!(
        file_run.wait(Duration::from_secs(120)).success(),
        "{}",
        file_run.stderr_text()
    );
    assert_eq!(logged_windows(&replayed), live_predictions);

    // Dropped packets: exactly that many missing readings.
    let dropped: BTreeSet<usize> = (1000..1005).chain([3000, 5999]).collect();
    let (address, sensor) = simulator(counts, dropped.clone());
    let lossy = dir.join("lossy");
    let mut run = netft_run(&prefix, &lossy, &address);
    // The report is incomplete by those readings, and says so (the recorder's status 3).
    assert!(
        !run.wait(Duration::from_secs(120)).success(),
        "{}",
        run.stderr_text()
    );
    sensor.join().unwrap();
    let report = read_report(&lossy);
    assert_eq!(report["samples_missing"], dropped.len() as u64);
    assert_eq!(report["samples_sent"], 6400 - dropped.len() as u64);
    assert_eq!(report["lost"], 0);
    assert_eq!(report["complete"], false);
    let incomplete = report["incomplete"].to_string();
    assert!(
        incomplete.contains("stream 0: 7 readings missing (sequence gaps)"),
        "{incomplete}"
    );
}
