//! The exported ONNX file, run by tract, gives what burn's eval-mode forward pass gives.

use std::path::PathBuf;

use burn::prelude::*;
use burn::tensor::activation::softmax;
use common::dataset_files::LoadedDataset;
use common::model::ModelMetadata;
use common::synthetic::{SyntheticConfig, synthetic_dataset};
use terrain_inference::{ModelError, TerrainModel};
use terrain_training::haptr2::{Haptr2, Haptr2Config, Variant};
use terrain_training::onnx_export::{export_haptr2, haptr2_metadata};
use terrain_training::train::{TrainConfig, train_haptr2};

fn small_data() -> LoadedDataset {
    let mut config = SyntheticConfig::with_seed(21);
    config.walks_per_terrain = [3, 0, 3, 0, 0, 0, 3, 0];
    config.walk_duration_s = (6.0, 8.0);
    LoadedDataset::from_dataset(synthetic_dataset(&config).unwrap().dataset)
}

fn metadata(data: &LoadedDataset, config: &Haptr2Config, model: &Haptr2) -> ModelMetadata {
    haptr2_metadata(config, model, &data.dataset.info, &data.normalisation)
}

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("terrain-parity-{name}-{}.onnx", std::process::id()))
}

/// Trains briefly (so BatchNorm statistics and weights are not at their initial values), exports,
/// and compares tract with burn on real windows at batch 1 and 16.
fn check_parity(mal: bool) {
    let data = small_data();
    let info = &data.dataset.info;
    let config = Haptr2Config::for_data(Variant::Light, mal, info);
    let train = TrainConfig {
        epochs: 1,
        ..TrainConfig::default()
    };
    let model = train_haptr2(&config, &data, &train, None, false, false)
        .unwrap()
        .model;
    let path = scratch(if mal { "mal" } else { "nomal" });
    std::fs::write(&path, export_haptr2(&model, &metadata(&data, &config, &model))).unwrap();

    let test = &data.dataset.test;
    let device = Device::flex();
    for batch in [1usize, 16] {
        let onnx = TerrainModel::load(&path, batch).unwrap();
        assert_eq!(onnx.metadata().parameters, if mal { 13_268 } else { 12_568 });
        let raw: Vec<f32> = (0..batch)
            .flat_map(|i| test.window(i * 3).iter().copied().collect::<Vec<_>>())
            .collect();
        let tract = onnx.infer(&raw).unwrap();

        let mut normalised = raw.clone();
        normalised
            .chunks_mut(6)
            .for_each(|s| data.normalisation.normalise_sample(s));
        let out = model.forward(Tensor::from_data(
            TensorData::new(normalised, [batch, 160, 6]),
            &device,
        ));
        let burn_probabilities: Vec<f32> = softmax(out.logits, 1).into_data().try_to_vec().unwrap();
        let max_diff =
            |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert_eq!(tract.probabilities.len(), batch * info.class_count());
        let diff = max_diff(&tract.probabilities, &burn_probabilities);
        assert!(diff <= 1e-5, "batch {batch}: probabilities differ by {diff}");
        match (out.modality_weights, tract.modality_weights) {
            (Some(burn_weights), Some(tract_weights)) => {
                let burn_weights: Vec<f32> = burn_weights.into_data().try_to_vec().unwrap();
                let diff = max_diff(&tract_weights, &burn_weights);
                assert!(diff <= 1e-5, "batch {batch}: MAL weights differ by {diff}");
            }
            (None, None) => assert!(!mal),
            other => panic!(
                "MAL weights present in only one of burn / tract: {:?}",
                (other.0.is_some(), other.1.is_some())
            ),
        }
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn tract_matches_burn_with_modality_attention() {
    check_parity(true);
}

#[test]
fn tract_matches_burn_without_modality_attention() {
    check_parity(false);
}

#[test]
fn files_that_are_not_terrain_models_are_refused_by_name() {
    let path = scratch("garbage");
    std::fs::write(&path, b"\x07\x08 this is not protobuf").unwrap();
    let err = TerrainModel::load(&path, 1).unwrap_err();
    assert!(matches!(err, ModelError::NotOnnx { .. }), "{err}");
    assert!(err.to_string().contains(path.to_str().unwrap()), "{err}");

    // Valid ONNX, but without the metadata.
    let model = tract_onnx::pb::ModelProto {
        graph: Some(tract_onnx::pb::GraphProto::default()),
        ..Default::default()
    };
    std::fs::write(&path, prost::Message::encode_to_vec(&model)).unwrap();
    let err = TerrainModel::load(&path, 1).unwrap_err();
    assert!(matches!(err, ModelError::MissingMetadata { .. }), "{err}");
    std::fs::remove_file(&path).unwrap();

    let missing = TerrainModel::load(&scratch("missing"), 1).unwrap_err();
    assert!(matches!(missing, ModelError::Read { .. }), "{missing}");
}

#[test]
fn a_graph_that_does_not_fit_its_metadata_is_refused() {
    let data = small_data();
    let config = Haptr2Config::for_data(Variant::Light, true, &data.dataset.info);
    let model = config.init(&Device::flex());
    let mut meta = metadata(&data, &config, &model);
    // The metadata claims a longer window than the graph takes.
    meta.window_length = 200;
    let path = scratch("misfit");
    std::fs::write(&path, export_haptr2(&model, &meta)).unwrap();
    let err = TerrainModel::load(&path, 1).unwrap_err();
    assert!(matches!(err, ModelError::GraphMismatch { .. }), "{err}");
    std::fs::remove_file(&path).unwrap();

    // And a fitting model refuses input of the wrong size.
    let path = scratch("fit");
    std::fs::write(&path, export_haptr2(&model, &metadata(&data, &config, &model))).unwrap();
    let onnx = TerrainModel::load(&path, 1).unwrap();
    let err = onnx.infer(&[0.0; 10]).unwrap_err().to_string();
    assert!(err.contains("given 10 input values, expected 960"), "{err}");
    std::fs::remove_file(&path).unwrap();
}
