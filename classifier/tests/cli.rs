//! Bad model files reach the user as a message naming the file and a non-zero exit.

use std::process::Command;

fn classifier(args: &[&str]) -> (bool, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_classifier"))
        .args(args)
        .env(
            "TERRAIN_IOX2_PREFIX",
            format!("trn_cli_cls{}_", std::process::id()),
        )
        .output()
        .unwrap();
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn a_missing_model_is_named() {
    let (ok, stderr) = classifier(&["--model", "/nonexistent/model.onnx"]);
    assert!(!ok);
    assert!(stderr.contains("/nonexistent/model.onnx"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_file_that_is_not_a_model_is_refused() {
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let (ok, stderr) = classifier(&["--model", manifest]);
    assert!(!ok);
    assert!(stderr.contains("Cargo.toml"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// A FIFO blocks the open of a file until a writer comes, and SIGINT cannot interrupt it: the
/// classifier refuses it at once instead.
#[test]
fn a_model_path_that_is_no_regular_file_or_more_readers_than_fit_are_refused() {
    let fifo = std::env::temp_dir().join(format!("classifier-cli-fifo-{}", std::process::id()));
    let _ = std::fs::remove_file(&fifo);
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let (ok, stderr) = classifier(&["--model", fifo.to_str().unwrap()]);
    std::fs::remove_file(&fifo).unwrap();
    assert!(!ok);
    assert!(stderr.contains("not a regular file (a FIFO)"), "{stderr}");
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/haptr2-light.onnx");
    let (ok, stderr) = classifier(&["--model", model, "--readers", "100"]);
    assert!(!ok);
    assert!(stderr.contains("--readers 100: expected at most 8"), "{stderr}");
}

#[test]
fn impossible_thresholds_are_refused_by_name() {
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/haptr2-light.onnx");
    let (ok, stderr) = classifier(&["--model", model, "--enter", "10", "--exit", "20"]);
    assert!(!ok);
    assert!(stderr.contains("threshold"), "{stderr}");
}

#[test]
fn a_launcher_gone_from_its_pipes_does_not_abort_it() {
    // The launcher reads the classifier's stdout and stderr through pipes; killed, it leaves
    // them broken. The classifier then ends as asked (here SIGTERM), not by an abort on its
    // next line.
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/haptr2-light.onnx");
    let prefix = format!("trn_cli_pipe{}_", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_classifier"))
        .args(["--model", model, "--readers", "0"])
        .env("TERRAIN_IOX2_PREFIX", &prefix)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Its status lines now meet a closed pipe.
    drop(child.stderr.take());
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    assert_eq!(line, "ready\n");
    // And so does its summary.
    drop(stdout);
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    // The management file iceoryx2 leaves even after a clean exit.
    common::transport::remove_run_files(&common::transport::config(&prefix).unwrap()).unwrap();
    assert!(status.success(), "{status:?}");
}
