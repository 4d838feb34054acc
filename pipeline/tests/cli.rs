//! Bad run settings reach the user as a message naming them and a non-zero exit.

use std::process::Command;

fn pipeline(args: &[&str]) -> (bool, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_pipeline"))
        .args(args)
        .output()
        .unwrap();
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn a_missing_model_is_named_before_any_process_starts() {
    let (ok, stderr) = pipeline(&["run", "--model", "/nonexistent/model.onnx"]);
    assert!(!ok);
    assert!(
        stderr.contains("/nonexistent/model.onnx") && !stderr.contains("started"),
        "{stderr}"
    );
}

#[test]
fn a_config_file_with_a_misspelt_key_is_refused() {
    let path = std::env::temp_dir().join(format!("pipeline-cli-{}.toml", std::process::id()));
    std::fs::write(&path, "[publisher]\nsped = 2.0\n").unwrap();
    let (ok, stderr) = pipeline(&["run", "--config", path.to_str().unwrap()]);
    std::fs::remove_file(&path).unwrap();
    assert!(!ok);
    assert!(
        stderr.contains("sped") && stderr.contains(path.to_str().unwrap()),
        "{stderr}"
    );
}
