//! The native engine on the shipped HAPTR2 Light file: chosen by `auto`, the same answers as
//! tract on the whole synthetic test split, the same on every instruction set, and refused
//! (by name, with `auto` falling back to tract) for a graph it does not implement.

use std::path::{Path, PathBuf};

use prost::Message;
use terrain_data::dataset_files::load_dataset;
use terrain_inference::native::Isa;
use terrain_inference::{Engine, EngineChoice, ModelError, TerrainModel};

fn shipped() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/haptr2-light.onnx")
}

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn native_gives_tracts_answers_on_the_whole_synthetic_test_split() {
    let native = TerrainModel::load(&shipped(), 1).unwrap();
    assert_eq!(native.engine(), Engine::Native, "{:?}", native.fallback());
    let tract = TerrainModel::load_with(&shipped(), 1, EngineChoice::Tract).unwrap();
    assert_eq!(tract.engine(), Engine::Tract);
    let test = load_dataset("synthetic:0").unwrap().dataset.test;
    assert!(test.len() > 500, "{} test windows", test.len());
    let (mut probabilities, mut weights) = (0f32, 0f32);
    let mut buffers = native.buffers();
    for i in 0..test.len() {
        let window = test.window(i);
        let window = window.as_slice().unwrap();
        let want = tract.infer(window).unwrap();
        let got = native.infer_into(window, &mut buffers).unwrap();
        assert_eq!(
            got.classes, want.classes,
            "window {i}: {:?} vs {:?}",
            got.probabilities, want.probabilities
        );
        probabilities = probabilities.max(max_difference(&got.probabilities, &want.probabilities));
        weights = weights.max(max_difference(
            got.modality_weights.as_ref().unwrap(),
            want.modality_weights.as_ref().unwrap(),
        ));
    }
    assert!(
        probabilities <= 1e-5,
        "probabilities differ by up to {probabilities:e}"
    );
    assert!(weights <= 1e-5, "modality weights differ by up to {weights:e}");
}

#[test]
fn a_batch_gives_what_its_windows_give_one_by_one() {
    let test = load_dataset("synthetic:0").unwrap().dataset.test;
    let single = TerrainModel::load_with(&shipped(), 1, EngineChoice::Native).unwrap();
    let batched = TerrainModel::load_with(&shipped(), 3, EngineChoice::Native).unwrap();
    let windows: Vec<f32> = (0..3)
        .flat_map(|i| test.window(i * 7).iter().copied().collect::<Vec<_>>())
        .collect();
    let together = batched.infer(&windows).unwrap();
    for (i, window) in windows.chunks_exact(single.input_len()).enumerate() {
        let alone = single.infer(window).unwrap();
        assert_eq!(together.classes[i], alone.classes[0]);
        assert_eq!(
            &together.probabilities[i * 8..(i + 1) * 8],
            &alone.probabilities[..]
        );
        let step = 160 * 2;
        assert_eq!(
            &together.modality_weights.as_ref().unwrap()[i * step..(i + 1) * step],
            &alone.modality_weights.as_ref().unwrap()[..]
        );
    }
}

#[test]
fn every_instruction_set_gives_what_the_portable_path_gives() {
    let model = TerrainModel::load_with(&shipped(), 1, EngineChoice::Native).unwrap();
    let portable = model.native().unwrap().clone().with_isa(Isa::Portable);
    let test = load_dataset("synthetic:0").unwrap().dataset.test;
    let isas = Isa::available();
    if isas.len() == 1 {
        eprintln!("this CPU has neither AVX2 + FMA nor AVX-512; only the portable path ran");
    }
    for isa in isas {
        let fast = portable.clone().with_isa(isa);
        let (mut a, mut b) = (fast.scratch(), portable.scratch());
        let (mut pa, mut pb) = ([0f32; 8], [0f32; 8]);
        let (mut wa, mut wb) = (vec![0f32; 320], vec![0f32; 320]);
        let mut worst = 0f32;
        for i in (0..test.len()).step_by(5) {
            let window = test.window(i);
            let window = window.as_slice().unwrap();
            fast.run(window, &mut a, &mut pa, &mut wa);
            portable.run(window, &mut b, &mut pb, &mut wb);
            worst = worst.max(max_difference(&pa, &pb)).max(max_difference(&wa, &wb));
        }
        assert!(
            worst <= 1e-5,
            "{} and the portable path differ by {worst:e}",
            isa.name()
        );
    }
}

fn tampered(name: &str, change: impl FnOnce(&mut tract_onnx::pb::ModelProto)) -> PathBuf {
    let mut proto = tract_onnx::pb::ModelProto::decode(&std::fs::read(shipped()).unwrap()[..]).unwrap();
    change(&mut proto);
    let path = std::env::temp_dir().join(format!("native-{name}-{}.onnx", std::process::id()));
    std::fs::write(&path, proto.encode_to_vec()).unwrap();
    path
}

fn graph(proto: &mut tract_onnx::pb::ModelProto) -> &mut tract_onnx::pb::GraphProto {
    proto.graph.as_mut().unwrap()
}

fn refused(path: &Path) -> String {
    let err = TerrainModel::load_with(path, 1, EngineChoice::Native).unwrap_err();
    assert!(matches!(err, ModelError::NativeUnsupported { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains(path.to_str().unwrap()), "{text}");
    let auto = TerrainModel::load(path, 1).unwrap();
    assert_eq!(auto.engine(), Engine::Tract);
    assert_eq!(auto.fallback(), Some(text.as_str()));
    text
}

#[test]
fn a_graph_that_is_not_the_architecture_is_refused_by_name_and_auto_runs_tract() {
    // The first encoder layer's GELU computed with tanh instead of erf: tract runs it, the
    // native engine does not implement it.
    let path = tampered("tanh", |p| {
        let erf = graph(p)
            .node
            .iter_mut()
            .filter(|n| n.op_type == "Erf")
            .nth(2)
            .unwrap();
        erf.op_type = "Tanh".into();
    });
    let text = refused(&path);
    assert!(
        text.contains("is Tanh") && text.contains("expected Erf"),
        "{text}"
    );
    std::fs::remove_file(&path).unwrap();

    // A feed-forward weight of another width than the layer's.
    let path = tampered("shape", |p| {
        let g = graph(p);
        let last_norm = g
            .node
            .iter()
            .rposition(|n| n.op_type == "LayerNormalization")
            .unwrap();
        let scale = g.node[last_norm].input[1].clone();
        let tensor = g.initializer.iter_mut().find(|t| t.name == scale).unwrap();
        tensor.dims = vec![8, 2];
    });
    let err = TerrainModel::load_with(&path, 1, EngineChoice::Native)
        .unwrap_err()
        .to_string();
    // tract refuses this one too: the file contradicts itself.
    assert!(err.contains(path.to_str().unwrap()), "{err}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_model_with_a_nan_weight_is_refused_at_load() {
    let path = tampered("nan", |p| {
        let g = graph(p);
        let tensor = g
            .initializer
            .iter_mut()
            .find(|t| t.name.starts_with("weight_"))
            .unwrap();
        tensor.raw_data[..4].copy_from_slice(&f32::NAN.to_le_bytes());
    });
    for choice in [EngineChoice::Auto, EngineChoice::Native, EngineChoice::Tract] {
        let err = TerrainModel::load_with(&path, 1, choice).unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, ModelError::NonFiniteWeight { .. }),
            "{choice}: {text}"
        );
        assert!(
            text.contains(path.to_str().unwrap()) && text.contains("weight_"),
            "{text}"
        );
    }
    std::fs::remove_file(&path).unwrap();
}

/// Found by the fuzzer: a LayerNormalization axis of -2^62 made tract's shape inference loop
/// for ever; the load now refuses it first, naming the node.
#[test]
fn an_axis_beyond_any_tensors_rank_is_refused_before_tract_sees_it() {
    let path = tampered("axis", |p| {
        let g = graph(p);
        let norm = g
            .node
            .iter_mut()
            .find(|n| n.op_type == "LayerNormalization")
            .unwrap();
        let axis = norm.attribute.iter_mut().find(|a| a.name == "axis").unwrap();
        axis.i = -(1 << 62);
    });
    for choice in [EngineChoice::Auto, EngineChoice::Tract] {
        let err = TerrainModel::load_with(&path, 1, choice).unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, ModelError::AxisOutOfRange { .. }),
            "{choice}: {text}"
        );
        assert!(
            text.contains("(LayerNormalization) has axis = -4611686018427387904, outside [-8, 8)"),
            "{text}"
        );
    }
    std::fs::remove_file(&path).unwrap();
}

/// Found by the fuzzer: a graph output that no node produces made tract panic ("no entry
/// found for key") while it parsed the graph.
#[test]
fn a_graph_output_that_nothing_produces_is_refused_before_tract_sees_it() {
    let path = tampered("output", |p| graph(p).output[0].name = "nowhere".into());
    for choice in [EngineChoice::Auto, EngineChoice::Tract] {
        let text = TerrainModel::load_with(&path, 1, choice).unwrap_err().to_string();
        assert!(
            text.contains("the graph's output \"nowhere\" is produced by no node, input or initializer"),
            "{choice}: {text}"
        );
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_window_with_a_nan_is_refused_and_names_the_value() {
    let model = TerrainModel::load(&shipped(), 1).unwrap();
    let mut window = vec![1.0f32; model.input_len()];
    window[100] = f32::NAN;
    let err = model.infer(&window).unwrap_err().to_string();
    assert!(err.contains("input value 100 is NaN"), "{err}");
}
