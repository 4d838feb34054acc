//! Real robot data end to end: BorealTC runs held out of a cross-validation fold, replayed at
//! 100 Hz through shared memory into a classifier running that fold's model in sliding-window
//! mode, scored by the recorder.

use std::time::Duration;

use e2e::{Process, RunFiles, read_report, repository, scratch, shared_memory_files, unique_prefix};
use terrain_data::published::borealtc::{BorealTc, BorealTcProtocol};
use terrain_inference::TerrainModel;

fn fixture() -> std::path::PathBuf {
    repository().join("common/data/tests/fixtures/borealtc")
}

#[test]
fn held_out_runs_replayed_live_get_the_fold_models_own_predictions() {
    let out = scratch("borealtc");
    let cv_out = out.join("cv");
    // Fold 0 of 3 of the recording-disjoint protocol: its model never saw the fold's runs.
    let mut cv = Process::start(
        "terrain",
        &[
            "cv",
            "--dataset",
            "borealtc",
            fixture().to_str().unwrap(),
            "--model",
            "minirocket",
            "--features",
            "840",
            "--folds",
            "3",
            "--run-folds",
            "1",
            "--protocol",
            "recording",
            "--out",
            cv_out.to_str().unwrap(),
        ],
        "unused",
    );
    let status = cv.wait(Duration::from_secs(300));
    assert!(status.success(), "{}", cv.stderr_text());
    let model_path = cv_out.join("recording-disjoint/fold-0.safetensors");
    let cv_report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cv_out.join("report.json")).unwrap()).unwrap();
    assert_eq!(cv_report["protocols"][0]["per_fold"][0]["test_recordings"], 5);

    let prefix = unique_prefix("borealtc");
    let _cleanup = RunFiles(prefix.clone());
    let live = out.join("live");
    let mut run = Process::start(
        "pipeline",
        &[
            "run",
            "--borealtc",
            fixture().to_str().unwrap(),
            "--fold",
            "0",
            "--model",
            model_path.to_str().unwrap(),
            "--max",
            "--prefix",
            &prefix,
            "--out",
            live.to_str().unwrap(),
            "--folds",
            "3",
        ],
        &prefix,
    );
    let status = run.wait(Duration::from_secs(300));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");

    // The same runs offline: every 1.7 s window every 0.1 s of each, through the same file.
    let data = BorealTc::read(&fixture()).unwrap();
    let protocol = BorealTcProtocol::default();
    let fold_of_run = data.recording_folds(&protocol, 3);
    let runs: Vec<_> = (0..data.runs.len())
        .filter(|&r| fold_of_run[r] == Some(0))
        .collect();
    assert_eq!(runs.len(), 5, "one run of each class");
    let model = TerrainModel::load(&model_path, 1).unwrap();
    let samples = protocol.at(data.sample_rate_hz);
    let (length, hop) = (samples.window, samples.hop);
    let expected_windows: usize = runs
        .iter()
        .map(|&r| (data.runs[r].len() - length) / hop + 1)
        .sum();

    let report = read_report(&live);
    assert_eq!(report["complete"], true);
    assert_eq!(report["streams"], 5);
    assert_eq!(report["lost"], 0);
    assert_eq!(report["samples_missing"], 0);
    let samples: usize = runs.iter().map(|&r| data.runs[r].len()).sum();
    assert_eq!(report["samples_sent"].as_u64().unwrap() as usize, samples);
    assert_eq!(report["samples_sent"], report["samples_received_by_classifier"]);
    assert_eq!(
        report["predictions_received"].as_u64().unwrap() as usize,
        expected_windows
    );

    // Each live prediction is the model's answer on exactly that window of that run.
    let log = std::fs::read_to_string(live.join("predictions.jsonl")).unwrap();
    let mut correct = 0;
    for line in log.lines() {
        let p: serde_json::Value = serde_json::from_str(line).unwrap();
        let run = &data.runs[runs[p["stream"].as_u64().unwrap() as usize]];
        let (first, last) = (
            p["first_sample"].as_u64().unwrap() as usize,
            p["last_sample"].as_u64().unwrap() as usize,
        );
        assert_eq!(last + 1 - first, length);
        assert_eq!(first % hop, 0, "windows every 0.1 s from the run's start");
        let window = &run.samples[first * 10..(last + 1) * 10];
        let offline = model.infer(window).unwrap().classes[0];
        let names = &model.metadata().class_names;
        assert_eq!(p["class"], names[offline].as_str(), "{line}");
        assert_eq!(p["true_class"], names[usize::from(run.class)].as_str());
        correct += usize::from(offline == usize::from(run.class));
    }
    assert_eq!(log.lines().count(), expected_windows);
    let accuracy = report["accuracy"].as_f64().unwrap();
    assert!((accuracy - correct as f64 / expected_windows as f64).abs() < 1e-9);
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
}
