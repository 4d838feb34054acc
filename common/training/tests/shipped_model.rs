//! The model shipped under `models/` loads in tract, declares what it is, and still reaches the
//! accuracy its model card states on the synthetic test split it was evaluated on.

use std::path::PathBuf;

use common::model::Windowing;
use terrain_data::dataset_files::load_dataset;
use terrain_inference::TerrainModel;
use terrain_training::evaluation::evaluate;

fn models_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models")
}

#[test]
fn shipped_haptr2_light_reaches_its_card() {
    let path = models_dir().join("haptr2-light.onnx");
    let model = TerrainModel::load(&path, 1).unwrap();
    let meta = model.metadata();
    assert_eq!(meta.display_name(), "haptr2-light");
    assert!(meta.modality_attention);
    assert_eq!(meta.parameters, 13_268);
    assert_eq!(
        (meta.window_length, meta.channel_count(), meta.class_count()),
        (160, 6, 8)
    );
    assert_eq!(meta.windowing, Windowing::Contact);
    assert_eq!(meta.sample_rate_hz, 400.0);
    assert_eq!(meta.dataset, "synthetic (seed 0)");

    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path.with_extension("json")).unwrap()).unwrap();
    let card_accuracy = record["test"]["accuracy"].as_f64().unwrap();
    let card_acc_min = record["test"]["acc_min"].as_f64().unwrap();

    let data = load_dataset("synthetic:0").unwrap();
    let matrix = evaluate(&model, &data.dataset.test).unwrap();
    let accuracy = matrix.accuracy().unwrap();
    let acc_min = matrix.acc_min().unwrap().1;
    // The same file on the same windows: only tract's kernels on another CPU could flip a
    // window that sits on a decision boundary. Tolerance: 0.5 points of Acc, 2 of Acc_min.
    assert!(
        (accuracy - card_accuracy).abs() <= 0.005,
        "Acc {accuracy:.4}, card {card_accuracy:.4}"
    );
    assert!(
        (acc_min - card_acc_min).abs() <= 0.02,
        "Acc_min {acc_min:.4}, card {card_acc_min:.4}"
    );
}
