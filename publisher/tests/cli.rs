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
