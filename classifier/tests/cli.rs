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

#[test]
fn impossible_thresholds_are_refused_by_name() {
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/haptr2-light.onnx");
    let (ok, stderr) = classifier(&["--model", model, "--enter", "10", "--exit", "20"]);
    assert!(!ok);
    assert!(stderr.contains("threshold"), "{stderr}");
}
