//! Bad input reaches the user as a message naming it and a non-zero exit, never a panic.

use std::process::Command;

fn publisher(args: &[&str]) -> (bool, String) {
    // One prefix per call: the tests run in parallel.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let prefix = format!("trn_cli_pub{}_{call}_", std::process::id());
    let output = Command::new(env!("CARGO_BIN_EXE_publisher"))
        .args(args)
        .env("TERRAIN_IOX2_PREFIX", &prefix)
        .output()
        .unwrap();
    // A publisher that got as far as iceoryx2 leaves the prefix's management file.
    common::transport::remove_run_files(&common::transport::config(&prefix).unwrap()).unwrap();
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn a_missing_data_set_is_named() {
    let (ok, stderr) = publisher(&["--data", "/nonexistent/campaign"]);
    assert!(!ok);
    assert!(
        stderr.contains("/nonexistent/campaign") && stderr.contains("terrain synth"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn an_unknown_modality_lists_the_known_ones() {
    let (ok, stderr) = publisher(&["--bias", "grip=1", "--duration", "1"]);
    assert!(!ok);
    assert!(
        stderr.contains("grip") && stderr.contains("force, torque"),
        "{stderr}"
    );
}

#[test]
fn bad_numbers_are_refused_before_anything_starts() {
    let (ok, stderr) = publisher(&["--speed", "0"]);
    assert!(!ok && stderr.contains("--speed 0"), "{stderr}");
    let (ok, stderr) = publisher(&["--noise", "force=-0.1"]);
    assert!(!ok && stderr.contains(">= 0"), "{stderr}");
    let (ok, stderr) = publisher(&["--split", "holdout"]);
    assert!(
        !ok && stderr.contains("possible values: train, validation, test, all"),
        "{stderr}"
    );
}

#[test]
fn without_a_reader_it_gives_up_after_its_timeout() {
    let (ok, stderr) = publisher(&["--duration", "1", "--reader-timeout", "0.2"]);
    assert!(!ok);
    assert!(stderr.contains("no reader of \"terrain/samples\""), "{stderr}");
}

/// A pace slower than a hundredth of real time would send nothing for as long as anyone
/// waits: refused. At the slowest pace allowed, the replay still stops on SIGTERM at once,
/// says so, and ends its streams as stopped.
#[test]
fn a_replay_at_the_slowest_pace_still_stops_on_sigterm_and_a_slower_one_is_refused() {
    use std::process::Stdio;
    use std::time::{Duration, Instant};
    let (ok, stderr) = publisher(&["--speed", "1e-300", "--readers", "0"]);
    assert!(!ok);
    assert!(
        stderr.contains("--speed 0.000")
            && stderr.contains("expected a factor from 0.01 to 10000 of real time"),
        "{stderr}"
    );
    let prefix = format!("trn_cli_crawl{}_", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_publisher"))
        .args(["--speed", "0.01", "--readers", "0"])
        .env("TERRAIN_IOX2_PREFIX", &prefix)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A reading every 0.25 s: the replay is asleep between two of them most of the time.
    std::thread::sleep(Duration::from_secs(1));
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    // It slept through the signal before; it has 10 s to notice.
    let asked = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if asked.elapsed() > Duration::from_secs(10) {
            child.kill().unwrap();
            child.wait().unwrap();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    common::transport::remove_run_files(&common::transport::config(&prefix).unwrap()).unwrap();
    let status = status.expect("the publisher was still asleep 10 s after SIGTERM");
    assert!(status.success(), "{status:?}: {stderr}");
    assert!(
        stderr.contains("stopped by a termination request; sent"),
        "{stderr}"
    );
}

#[test]
fn duration_limits_a_data_set_replay_too() {
    use common::dataset::{Dataset, DatasetInfo, Modality, WindowSet};
    use terrain_data::dataset_files::{LoadedDataset, write_dataset};
    // Eight windows of 100 readings at 100 Hz in each split: 8 s of readings, stitched.
    let mut set = WindowSet::empty(100, 6);
    for w in 0..8 {
        set.push(&[w as f32; 600], (w % 2) as u16, w);
    }
    let info = DatasetInfo {
        name: "long".into(),
        class_names: vec!["a".into(), "b".into()],
        channel_names: ["fx", "fy", "fz", "tx", "ty", "tz"].map(String::from).to_vec(),
        modalities: vec![Modality::new("force", 0..3), Modality::new("torque", 3..6)],
        sample_rate_hz: 100.0,
        window_length: 100,
        windowing: Default::default(),
    };
    let dir = std::env::temp_dir().join(format!("publisher-duration-{}", std::process::id()));
    let data = LoadedDataset::from_dataset(Dataset {
        info,
        train: set.clone(),
        validation: set.clone(),
        test: set,
    });
    write_dataset(&data, &dir).unwrap();
    let (ok, stderr) = publisher(&[
        "--data",
        dir.to_str().unwrap(),
        "--max",
        "--readers",
        "0",
        "--duration",
        "0.5",
    ]);
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(ok, "{stderr}");
    // 0.5 s at 100 Hz.
    assert!(stderr.contains("(50 ticks)"), "{stderr}");
}
