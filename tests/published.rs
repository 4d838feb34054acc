//! The published data sets replayed live through shared memory, each prediction checked
//! against the model's answer offline on the same window:
//!
//! - BorealTC runs held out of a cross-validation fold, at 100 Hz, into a classifier running
//!   that fold's model in sliding-window mode;
//! - a PUTany pickle's windows stitched into foot streams with swing gaps, into the shipped
//!   HAPTR2 model's contact segmenter;
//! - QCAT trials as continuous streams, in which the contact segmenter finds the steps.

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::segmentation::{ContactSegmenter, ContactSegmenterConfig};
use e2e::{Process, RunFiles, read_report, repository, scratch, shared_memory_files, unique_prefix};
use terrain_data::published::borealtc::{BorealTc, BorealTcProtocol};
use terrain_data::published::putany::read_putany;
use terrain_data::published::qcat;
use terrain_inference::TerrainModel;

fn fixture(name: &str) -> PathBuf {
    repository().join("common/data/tests/fixtures").join(name)
}

/// `terrain cv` of a MiniRocket on fold 0 of 3 of `dataset`'s recording-disjoint protocol:
/// the fold's model file.
fn fold_model(dataset: &str, out: &Path) -> PathBuf {
    let mut cv = Process::start(
        "terrain",
        &[
            "cv",
            "--dataset",
            dataset,
            fixture(dataset).to_str().unwrap(),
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
            out.to_str().unwrap(),
        ],
        "unused",
    );
    let status = cv.wait(Duration::from_secs(300));
    assert!(status.success(), "{}", cv.stderr_text());
    out.join("recording-disjoint/fold-0.safetensors")
}

/// `pipeline run ARGS --max --out OUT` under a prefix of its own: the run's predictions.
fn run_live(test: &str, args: &[&str], out: &Path) -> Vec<serde_json::Value> {
    let prefix = unique_prefix(test);
    let _cleanup = RunFiles(prefix.clone());
    let mut all = vec![
        "run",
        "--max",
        "--prefix",
        &prefix,
        "--out",
        out.to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    let mut run = Process::start("pipeline", &all, &prefix);
    let status = run.wait(Duration::from_secs(300));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
    let log = std::fs::read_to_string(out.join("predictions.jsonl")).unwrap();
    log.lines()
        .map(|line| serde_json::from_str(line).unwrap())
        .collect()
}

/// A prediction's stream, first and last sample.
fn place(p: &serde_json::Value) -> (usize, usize, usize) {
    let field = |name: &str| p[name].as_u64().unwrap() as usize;
    (field("stream"), field("first_sample"), field("last_sample"))
}

#[test]
fn held_out_runs_replayed_live_get_the_fold_models_own_predictions() {
    let out = scratch("borealtc");
    // Fold 0 of 3 of the recording-disjoint protocol: its model never saw the fold's runs.
    let model_path = fold_model("borealtc", &out.join("cv"));
    let cv_report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("cv/report.json")).unwrap()).unwrap();
    assert_eq!(cv_report["protocols"][0]["per_fold"][0]["test_recordings"], 5);

    let live = out.join("live");
    let dir = fixture("borealtc");
    let args = [
        "--borealtc",
        dir.to_str().unwrap(),
        "--fold",
        "0",
        "--folds",
        "3",
        "--model",
        model_path.to_str().unwrap(),
    ];
    let predictions = run_live("borealtc", &args, &live);

    // The same runs offline: every 1.7 s window every 0.1 s of each, through the same file.
    let data = BorealTc::read(&dir).unwrap();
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
    let mut correct = 0;
    for p in &predictions {
        let (stream, first, last) = place(p);
        let run = &data.runs[runs[stream]];
        assert_eq!(last + 1 - first, length);
        assert_eq!(first % hop, 0, "windows every 0.1 s from the run's start");
        let window = &run.samples[first * 10..(last + 1) * 10];
        let offline = model.infer(window).unwrap().classes[0];
        let names = &model.metadata().class_names;
        assert_eq!(p["class"], names[offline].as_str(), "{p}");
        assert_eq!(p["true_class"], names[usize::from(run.class)].as_str());
        correct += usize::from(offline == usize::from(run.class));
    }
    assert_eq!(predictions.len(), expected_windows);
    let accuracy = report["accuracy"].as_f64().unwrap();
    assert!((accuracy - correct as f64 / expected_windows as f64).abs() < 1e-9);
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_putany_pickles_stitched_windows_replayed_live_get_the_models_offline_predictions() {
    let out = scratch("putany");
    // Contacts of about 200 N, one of each class (see the fixture's make_fixture.py).
    let pickle = fixture("putany/putany-contacts.pkl");
    // The test split's 8 windows on 2 streams (windows 0, 2, 4, 6 on stream 0), each followed
    // by an 80-reading swing gap.
    let args = [
        "--putany",
        pickle.to_str().unwrap(),
        "--split",
        "test",
        "--streams",
        "2",
    ];
    let predictions = run_live("putany", &args, &out);
    let report = read_report(&out);
    assert_eq!(
        (&report["complete"], &report["lost"], &report["streams"]),
        (&true.into(), &0.into(), &2.into())
    );
    assert_eq!(report["samples_sent"], 2 * 4 * (160 + 80));

    let data = read_putany(&pickle).unwrap();
    let test = &data.dataset.test;
    let model = TerrainModel::load(&e2e::shipped_model(), 1).unwrap();
    let names = &model.metadata().class_names;
    let mut live: Vec<_> = predictions.iter().map(|p| (place(p), p)).collect();
    live.sort_by_key(|(place, _)| *place);
    let places: Vec<_> = live.iter().map(|(place, _)| *place).collect();
    let expected: Vec<_> = (0..2)
        .flat_map(|stream| (0..4).map(move |rank| (stream, rank * 240, rank * 240 + 159)))
        .collect();
    assert_eq!(places, expected);
    for ((stream, first, _), p) in live {
        // Window `rank * streams + stream`, from the rank's first reading.
        let index = first / 240 * 2 + stream;
        let window = test.window(index);
        let offline = model.infer(window.as_slice().unwrap()).unwrap();
        assert_eq!(p["class"], names[offline.classes[0]].as_str(), "{p}");
        for (live, offline) in p["probabilities"]
            .as_array()
            .unwrap()
            .iter()
            .zip(&offline.probabilities)
        {
            let live = live.as_f64().unwrap() as f32;
            assert!((live - offline).abs() <= 1e-5, "{p}: {offline}");
        }
        assert_eq!(p["true_class"], names[usize::from(test.labels[index])].as_str());
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn qcat_trials_replayed_live_get_the_offline_segmenters_windows_and_the_models_predictions() {
    let out = scratch("qcat");
    let model_path = fold_model("qcat", &out.join("cv"));
    let dir = fixture("qcat");
    // The fixture's walks (8 gait cycles each, see its make_fixture.py), one per terrain.
    let trials = ["0_1/0", "1_1/0", "2_1/0", "3_1/0", "4_1/0", "5_1/0"];
    // The model's channels have no `fz`: the first foot's normal force is channel 2.
    let config = out.join("qcat.toml");
    std::fs::write(&config, "[classifier]\nargs = [\"--normal-channel=2\"]\n").unwrap();
    let runs = trials.join(",");
    let args = [
        "--config",
        config.to_str().unwrap(),
        "--qcat",
        dir.to_str().unwrap(),
        "--runs",
        &runs,
        "--model",
        model_path.to_str().unwrap(),
    ];
    let predictions = run_live("qcat", &args, &out.join("live"));
    let report = read_report(&out.join("live"));
    assert_eq!(
        (&report["complete"], &report["lost"], &report["streams"]),
        (&true.into(), &0.into(), &6.into())
    );

    // Offline: the same segmenter (the classifier's defaults, channel 2) over each whole trial,
    // the model on each window it gives.
    let model = TerrainModel::load(&model_path, 1).unwrap();
    let names = &model.metadata().class_names;
    let config = ContactSegmenterConfig {
        channels: qcat::CHANNELS,
        normal_channel: 2,
        window_length: qcat::WINDOW_LENGTH,
        ..ContactSegmenterConfig::synthetic_ft()
    };
    let mut offline = Vec::new();
    for (stream, name) in trials.iter().enumerate() {
        let terrain: u16 = name[..1].parse().unwrap();
        let trial = &qcat::read_terrain_speed(&dir, terrain, 1).unwrap()[0];
        assert_eq!(trial.name(), *name);
        let mut segmenter = ContactSegmenter::new(config).unwrap();
        for i in 0..trial.len() {
            if let Some(window) = segmenter.push(trial.sample(i)) {
                let first = window.first_index as usize;
                let class = model.infer(window.values).unwrap().classes[0];
                offline.push((
                    (stream, first, first + qcat::WINDOW_LENGTH - 1),
                    names[class].clone(),
                ));
            }
        }
        assert_eq!(
            segmenter.stats().contacts,
            8,
            "{name}: one stance of the first foot a cycle"
        );
    }
    let mut live: Vec<_> = predictions
        .iter()
        .map(|p| (place(p), p["class"].as_str().unwrap().to_owned()))
        .collect();
    live.sort();
    offline.sort();
    // Two windows a walk: a 662-reading window spans almost four of its 190-reading cycles, and
    // the contacts confirmed while it fills get none of their own.
    assert_eq!(offline.len(), 12, "{offline:?}");
    assert_eq!(live, offline);
    assert_eq!(report["predictions_received"], 12);
    std::fs::remove_dir_all(&out).unwrap();
}
