//! The exported ONNX file, run by tract, gives what burn's eval-mode forward pass gives.

use std::path::PathBuf;

use burn::prelude::*;
use burn::tensor::activation::softmax;
use common::model::ModelMetadata;
use common::model_file::ModelFileError;
use terrain_data::dataset_files::LoadedDataset;
use terrain_data::synthetic::{SyntheticConfig, synthetic_dataset};
use terrain_inference::{Engine, EngineChoice, ModelError, TerrainModel};
use terrain_training::haptr2::Variant;
use terrain_training::network::{Architecture, Network, NetworkConfig};
use terrain_training::onnx_export::{export_network, network_metadata};
use terrain_training::train::{Progress, TrainConfig, train_network};

fn small_data() -> LoadedDataset {
    let mut config = SyntheticConfig::with_seed(21);
    config.walks_per_terrain = [3, 0, 3, 0, 0, 0, 3, 0];
    config.walk_duration_s = (6.0, 8.0);
    LoadedDataset::from_dataset(synthetic_dataset(&config).unwrap().dataset)
}

fn metadata(data: &LoadedDataset, config: &NetworkConfig, model: &Network) -> ModelMetadata {
    network_metadata(config, model, &data.dataset.info, &data.normalisation)
}

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("terrain-parity-{name}-{}.onnx", std::process::id()))
}

/// Trains briefly (so BatchNorm statistics and weights are not at their initial values), exports,
/// and compares tract with burn on real windows at batch 1 and 16.
fn check_parity(architecture: Architecture, mal: bool, parameters: usize) {
    let data = small_data();
    let info = &data.dataset.info;
    let config = NetworkConfig::for_data(architecture, Variant::Light, mal, info);
    let train = TrainConfig {
        epochs: 1,
        ..TrainConfig::default()
    };
    let model = train_network(&config, &data, &train, None, false, Progress::Hidden)
        .unwrap()
        .model;
    let path = scratch(&format!("{}-{mal}", architecture.model_name()));
    std::fs::write(&path, export_network(&model, &metadata(&data, &config, &model))).unwrap();

    let test = &data.dataset.test;
    let device = Device::flex();
    for batch in [1usize, 16] {
        let onnx = TerrainModel::load_with(&path, batch, EngineChoice::Tract).unwrap();
        assert_eq!(onnx.metadata().parameters, parameters);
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
        check_native_against_tract(&path, &onnx, &raw, batch);
    }
    std::fs::remove_file(&path).unwrap();
}

/// The native engine on the same file and windows gives tract's classes, and its
/// probabilities and MAL weights within 1e-5.
fn check_native_against_tract(path: &std::path::Path, tract: &TerrainModel, raw: &[f32], batch: usize) {
    let native = TerrainModel::load_with(path, batch, EngineChoice::Native).unwrap();
    assert_eq!(native.engine(), Engine::Native);
    let want = tract.infer(raw).unwrap();
    let got = native.infer(raw).unwrap();
    assert_eq!(got.classes, want.classes);
    let max_diff = |a: &[f32], b: &[f32]| {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max)
    };
    let diff = max_diff(&got.probabilities, &want.probabilities);
    assert!(
        diff <= 1e-5,
        "batch {batch}: native and tract probabilities differ by {diff}"
    );
    if let (Some(a), Some(b)) = (&got.modality_weights, &want.modality_weights) {
        let diff = max_diff(a, b);
        assert!(
            diff <= 1e-5,
            "batch {batch}: native and tract MAL weights differ by {diff}"
        );
    }
    assert_eq!(got.modality_weights.is_some(), want.modality_weights.is_some());
}

/// HAPTR2 Base and Large (4 and 8 layers of 8 heads of 2 features), with and without the MAL,
/// TCN Base and Large (8 levels of 16 channels, 16 of 25), and a shape of another data set (QCAT: 22 channels,
/// window 662, 6 classes, two modalities of 12 and 10 channels) for HAPTR2, the TCN and the
/// CNN-RNN: the native engine reads each from its file and agrees with tract.
#[test]
fn the_native_engine_matches_tract_for_every_variant_and_shape() {
    use common::dataset::{ChannelStats, DatasetInfo, Modality, Windowing};
    let putany = small_data().dataset.info;
    let qcat = DatasetInfo {
        name: "qcat-shaped".into(),
        class_names: (0..6).map(|i| format!("class{i}")).collect(),
        channel_names: (0..22).map(|i| format!("c{i}")).collect(),
        modalities: vec![Modality::new("forces", 0..12), Modality::new("imu", 12..22)],
        window_length: 662,
        sample_rate_hz: 100.0,
        windowing: Windowing::Contact,
    };
    let cases = [
        (Architecture::Haptr2, Variant::Base, true, &putany),
        (Architecture::Haptr2, Variant::Large, false, &putany),
        (Architecture::Haptr2, Variant::Large, true, &putany),
        (Architecture::Haptr2, Variant::Light, true, &qcat),
        (Architecture::Tcn, Variant::Base, false, &putany),
        (Architecture::Tcn, Variant::Large, false, &putany),
        (Architecture::Tcn, Variant::Light, false, &qcat),
        (Architecture::CnnRnn, Variant::Light, false, &qcat),
    ];
    for (architecture, variant, mal, info) in cases {
        let config = NetworkConfig::for_data(architecture, variant, mal, info);
        let model = config.init(&Device::flex());
        let channels = info.channel_names.len();
        let normalisation = ChannelStats {
            mean: (0..channels).map(|c| c as f32 * 0.5 - 3.0).collect(),
            std: (0..channels).map(|c| 1.0 + c as f32 * 0.25).collect(),
        };
        let meta = ModelMetadata::for_data(
            config.model_name(),
            config.variant_name(),
            mal,
            model.parameter_count(),
            info,
            &normalisation,
        );
        let path = scratch(&format!(
            "{}-{}-{mal}-{}",
            architecture.model_name(),
            variant.name(),
            info.window_length
        ));
        std::fs::write(&path, export_network(&model, &meta)).unwrap();
        let tract = TerrainModel::load_with(&path, 2, EngineChoice::Tract).unwrap();
        let raw: Vec<f32> = (0..tract.input_len())
            .map(|i| ((i * 7919) % 1000) as f32 / 100.0 - 5.0)
            .collect();
        check_native_against_tract(&path, &tract, &raw, 2);
        // TCN Large's 25 channels, which no vector width divides, are widened to 32 at load,
        // so auto runs it natively too; the CNN-RNN runs on tract without AVX-512, which is
        // as fast there, and says so.
        let auto = TerrainModel::load(&path, 2).unwrap();
        let cnn_rnn_without_avx512 = architecture == Architecture::CnnRnn
            && !terrain_inference::native::Isa::available()
                .iter()
                .any(|isa| isa.lanes() == 16);
        if cnn_rnn_without_avx512 {
            assert_eq!(auto.engine(), Engine::Tract);
            assert!(
                auto.fallback().unwrap().contains("faster than the native engine"),
                "{:?}",
                auto.fallback()
            );
        } else {
            assert_eq!(auto.engine(), Engine::Native, "{:?}", auto.fallback());
        }
        std::fs::remove_file(&path).unwrap();
    }
}

#[test]
fn tract_matches_burn_with_modality_attention() {
    check_parity(Architecture::Haptr2, true, 13_268);
}

#[test]
fn tract_matches_burn_without_modality_attention() {
    check_parity(Architecture::Haptr2, false, 12_568);
}

#[test]
fn tract_matches_burn_for_haptr_v1() {
    check_parity(Architecture::HaptrV1, false, 12_568 - 320 + 2_560);
}

#[test]
fn tract_matches_burn_for_the_cnn_rnn() {
    check_parity(Architecture::CnnRnn, false, 313_160);
}

#[test]
fn tract_matches_burn_for_the_tcn() {
    // Light: 4 levels of 8 channels, an MLP of 128 over 8 x 160 values, 8 classes.
    check_parity(Architecture::Tcn, false, 312 + 3 * 288 + 163_968 + 1_032);
}

#[test]
fn files_that_are_not_terrain_models_are_refused_by_name() {
    let path = scratch("garbage");
    std::fs::write(&path, b"\x07\x08 this is not protobuf").unwrap();
    let err = TerrainModel::load(&path, 1).unwrap_err();
    assert!(
        matches!(err, ModelError::File(ModelFileError::NotOnnx { .. })),
        "{err}"
    );
    assert!(err.to_string().contains(path.to_str().unwrap()), "{err}");

    // Valid ONNX, but without the metadata.
    let model = tract_onnx::pb::ModelProto {
        graph: Some(tract_onnx::pb::GraphProto::default()),
        ..Default::default()
    };
    std::fs::write(&path, prost::Message::encode_to_vec(&model)).unwrap();
    let err = TerrainModel::load(&path, 1).unwrap_err();
    assert!(
        matches!(err, ModelError::File(ModelFileError::MissingMetadata { .. })),
        "{err}"
    );
    std::fs::remove_file(&path).unwrap();

    let missing = TerrainModel::load(&scratch("missing"), 1).unwrap_err();
    assert!(
        matches!(missing, ModelError::File(ModelFileError::Read { .. })),
        "{missing}"
    );
}

#[test]
fn a_graph_that_does_not_fit_its_metadata_is_refused() {
    let data = small_data();
    let config = NetworkConfig::for_data(Architecture::Haptr2, Variant::Light, true, &data.dataset.info);
    let model = config.init(&Device::flex());
    let mut meta = metadata(&data, &config, &model);
    // The metadata claims a longer window than the graph takes.
    meta.window_length = 200;
    let path = scratch("misfit");
    std::fs::write(&path, export_network(&model, &meta)).unwrap();
    let err = TerrainModel::load(&path, 1).unwrap_err();
    assert!(matches!(err, ModelError::GraphMismatch { .. }), "{err}");
    std::fs::remove_file(&path).unwrap();

    // And a fitting model refuses input of the wrong size.
    let path = scratch("fit");
    std::fs::write(&path, export_network(&model, &metadata(&data, &config, &model))).unwrap();
    let onnx = TerrainModel::load(&path, 1).unwrap();
    let err = onnx.infer(&[0.0; 10]).unwrap_err().to_string();
    assert!(err.contains("given 10 input values, expected 960"), "{err}");
    std::fs::remove_file(&path).unwrap();
}
