//! Checkpoints resume where they stopped, a run does not depend on what trains beside it, and a
//! model is refused for data it does not fit.

use std::path::PathBuf;

use terrain_data::dataset_files::LoadedDataset;
use terrain_data::synthetic::{SyntheticConfig, synthetic_dataset};
use terrain_inference::TerrainModel;
use terrain_training::evaluation::check_fit;
use terrain_training::haptr2::Variant;
use terrain_training::network::{Architecture, NetworkConfig};
use terrain_training::train::{Progress, TrainConfig, train_network};

fn small_data() -> LoadedDataset {
    let mut config = SyntheticConfig::with_seed(31);
    config.walks_per_terrain = [3, 0, 0, 0, 3, 0, 0, 0];
    config.walk_duration_s = (5.0, 6.0);
    LoadedDataset::from_dataset(synthetic_dataset(&config).unwrap().dataset)
}

#[test]
fn a_resumed_run_continues_the_interrupted_one() {
    let data = small_data();
    let config = NetworkConfig::for_data(Architecture::Haptr2, Variant::Light, true, &data.dataset.info);
    let dir = std::env::temp_dir().join(format!("terrain-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Every perturbation on: a run with a recipe resumes on the same schedule (the draws are
    // keyed by step, so they need no state of their own in the checkpoint).
    let train = TrainConfig {
        epochs: 2,
        augmentation: terrain_training::augment::Augmentation {
            shift: 2,
            scale: 0.1,
            noise: 0.1,
            bias: 1.0,
            modality_dropout: 0.2,
        },
        ..TrainConfig::default()
    };
    // Two epochs in one go...
    let whole = train_network(&config, &data, &train, None, false, Progress::Hidden).unwrap();
    // ...and the same two epochs, interrupted after the first (the checkpoint of epoch 0 is
    // what a killed run leaves; patience 0 ends this one there, on the same schedule) and
    // resumed.
    let first = train_network(
        &config,
        &data,
        &TrainConfig {
            patience: 0,
            ..train.clone()
        },
        Some(&dir),
        false,
        Progress::Hidden,
    );
    assert_eq!(first.unwrap().history.len(), 1);
    let state = dir.join("state.json");
    let text = std::fs::read_to_string(&state)
        .unwrap()
        .replace("\"patience\": 0", &format!("\"patience\": {}", train.patience));
    std::fs::write(&state, text).unwrap();
    let resumed = train_network(&config, &data, &train, Some(&dir), true, Progress::Hidden).unwrap();
    assert_eq!(resumed.history.len(), 2);
    assert_eq!(resumed.steps, whole.steps);
    // The cosine schedule continued: the second epoch ran at the same learning rate.
    assert_eq!(resumed.history[1].learning_rate, whole.history[1].learning_rate);
    // Resuming with other settings is refused, naming the checkpoint.
    let other = TrainConfig { seed: 9, ..train };
    let err = train_network(&config, &data, &other, Some(&dir), true, Progress::Hidden)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("state.json") && err.contains("other settings"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_run_is_the_same_alone_or_beside_another_on_another_thread() {
    let data = small_data();
    let config = NetworkConfig::for_data(Architecture::Haptr2, Variant::Light, true, &data.dataset.info);
    let train = |seed| TrainConfig {
        epochs: 2,
        seed,
        ..TrainConfig::default()
    };
    let losses = |seed| -> Vec<f64> {
        let outcome = train_network(&config, &data, &train(seed), None, false, Progress::Hidden).unwrap();
        outcome.history.iter().map(|e| e.train_loss).collect()
    };
    let alone = losses(0);
    // `terrain cv --jobs 2`: two folds on two threads, each drawing weights and masks.
    let (beside, other) = std::thread::scope(|s| {
        let first = s.spawn(|| losses(0));
        let second = s.spawn(|| losses(1));
        (first.join().unwrap(), second.join().unwrap())
    });
    assert_eq!(beside, alone);
    assert_ne!(other, alone, "another seed trained the same");
}

#[test]
fn a_model_is_refused_for_data_of_another_shape_or_classes() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/haptr2-light.onnx");
    let model = TerrainModel::load(&path, 1).unwrap();
    let mut info = small_data().dataset.info;
    check_fit(&model, &info, "small").unwrap();
    info.window_length = 200;
    let err = check_fit(&model, &info, "small").unwrap_err();
    assert!(
        err.contains("haptr2-light.onnx takes windows of 160 x 6") && err.contains("200 x 6"),
        "{err}"
    );
    info.window_length = 160;
    info.class_names.pop();
    let err = check_fit(&model, &info, "small").unwrap_err();
    assert!(err.contains("names the classes"), "{err}");
}
