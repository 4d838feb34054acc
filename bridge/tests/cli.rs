//! Bad input reaches the user as a message naming it and a non-zero exit, before any Zenoh
//! session or shared memory is opened.

use std::process::Command;

fn bridge(args: &[&str]) -> (bool, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(args)
        .env(
            "TERRAIN_IOX2_PREFIX",
            format!("trn_cli_brg{}_", std::process::id()),
        )
        .output()
        .unwrap();
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn bad_options_and_a_missing_model_are_named() {
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/haptr2-light.onnx");
    let (ok, stderr) = bridge(&["forward", "--model", shipped, "--robot", "a/b"]);
    assert!(!ok && stderr.contains("--robot \"a/b\""), "{stderr}");
    let (ok, stderr) = bridge(&["forward", "--model", "/nonexistent/model.onnx"]);
    assert!(!ok && stderr.contains("/nonexistent/model.onnx"), "{stderr}");
    let (ok, stderr) = bridge(&["republish", "--model", "/nonexistent/model.onnx"]);
    assert!(!ok && stderr.contains("/nonexistent/model.onnx"), "{stderr}");
    let (ok, stderr) = bridge(&["forward", "--model", shipped, "--queue", "0"]);
    assert!(
        !ok && stderr.contains("--queue 0: expected 1 to 1048576 predictions held for Zenoh"),
        "{stderr}"
    );
    let (ok, stderr) = bridge(&["republish", "--model", shipped, "--readers", "100"]);
    assert!(
        !ok && stderr
            .contains("--readers 100: expected at most 8 (the readers \"terrain/predictions\" has room for)"),
        "{stderr}"
    );
    let (ok, stderr) = bridge(&["republish", "--silence-timeout=-1"]);
    assert!(
        !ok && stderr.contains("--silence-timeout -1: expected a positive number of seconds"),
        "{stderr}"
    );
    let (ok, stderr) = bridge(&["receive", "--silence-timeout", "0"]);
    assert!(
        !ok && stderr.contains("--silence-timeout 0: expected a positive number of seconds"),
        "{stderr}"
    );
    let out = std::env::temp_dir().join(format!("bridge-cli-{}", std::process::id()));
    let (ok, stderr) = bridge(&["receive", "--connect", "nowhere", "--out", out.to_str().unwrap()]);
    assert!(!ok && stderr.contains("--connect [\"nowhere\"]"), "{stderr}");
    // Beyond this machine without TLS: refused before anything is opened or written.
    let (ok, stderr) = bridge(&[
        "receive",
        "--listen",
        "tcp/0.0.0.0:7447",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !ok && stderr.contains("refusing to open a Zenoh session that listens on tcp/0.0.0.0:7447")
            && stderr.contains("--insecure"),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing written for options that do not parse");
}
