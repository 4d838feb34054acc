//! Bad input reaches the user as a message naming it and a non-zero exit.

use std::process::Command;

#[test]
fn a_missing_model_is_named_and_nothing_is_written() {
    let out = std::env::temp_dir().join(format!("recorder-cli-{}", std::process::id()));
    let output = Command::new(env!("CARGO_BIN_EXE_recorder"))
        .args(["--model", "/nonexistent/model.onnx", "--out"])
        .arg(&out)
        .env(
            "TERRAIN_IOX2_PREFIX",
            format!("trn_cli_rec{}_", std::process::id()),
        )
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("/nonexistent/model.onnx"), "{stderr}");
    assert!(!out.exists(), "no output directory for a run that never started");
}
