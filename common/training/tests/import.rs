//! `terrain import` of the authors' HAPTR2 as torch exported it (the fixture
//! `tests/fixtures/haptr2-authors`, see its make_fixture.py): the imported file, run by tract as
//! the classifier runs it, gives onnxruntime's logits and modality weights on the export, and a
//! graph that does not match its mapping is refused by name.

use std::path::{Path, PathBuf};

use prost::Message;
use terrain_inference::Engine;
use terrain_training::onnx_import::{ImportMapping, import};
use tract_onnx::pb::ModelProto;
use tract_onnx::prelude::*;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/haptr2-authors")
        .join(name)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("terrain-import-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// onnxruntime's side, written by make_fixture.py.
struct Parity {
    windows: Vec<f32>,
    logits: Vec<f32>,
    modality_weights: Vec<f32>,
}

fn parity() -> Parity {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("parity.json")).unwrap()).unwrap();
    let flat = |key: &str| -> Vec<f32> {
        json[key]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32))
            .collect()
    };
    Parity {
        windows: flat("windows"),
        logits: flat("logits"),
        modality_weights: flat("modality_weights"),
    }
}

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn the_imported_authors_model_gives_onnxruntimes_logits_on_their_export() {
    let dir = scratch("parity");
    let out = dir.join("haptr2-authors.onnx");
    let model = import(&fixture("haptr2-authors.onnx"), &fixture("mapping.toml"), &out).unwrap();
    let metadata = model.metadata();
    assert_eq!(metadata.display_name(), "haptr2-light");
    assert_eq!((metadata.parameters, metadata.class_count()), (13_268, 8));
    assert_eq!(metadata.modalities[1].channels, 3..6);
    // The native engine reads only the project's own graphs; the classifier runs this on tract.
    assert_eq!(model.engine(), Engine::Tract);
    assert!(
        model
            .fallback()
            .unwrap()
            .contains("native engine cannot run this file")
    );

    // The file as the classifier's tract plan runs it, all four windows in one batch: raw
    // readings in, the normalisation inside the graph.
    let expected = parity();
    let plan = tract_onnx::onnx()
        .model_for_path(&out)
        .unwrap()
        .with_input_fact(0, f32::fact([4, 160, 6]).into())
        .unwrap()
        .into_optimized()
        .unwrap()
        .into_runnable()
        .unwrap();
    let input = Tensor::from_shape(&[4, 160, 6], &expected.windows).unwrap();
    let outputs = plan.run(tvec!(input.into())).unwrap();
    let output = |i: usize| {
        outputs[i]
            .to_plain_array_view::<f32>()
            .unwrap()
            .iter()
            .copied()
            .collect::<Vec<f32>>()
    };
    // Outputs: probabilities, logits, modality_weights.
    let (logits, weights) = (output(1), output(2));
    let logit_difference = max_difference(&logits, &expected.logits);
    let weight_difference = max_difference(&weights, &expected.modality_weights);
    println!(
        "tract vs onnxruntime: max |logit difference| {logit_difference:e}, max |weight difference| {weight_difference:e}"
    );
    assert!(logit_difference <= 1e-4, "{logit_difference}");
    assert!(weight_difference <= 1e-4, "{weight_difference}");

    // Through the classifier's own runtime, window by window: the softmax of those logits.
    for (w, window) in expected.windows.chunks(160 * 6).enumerate() {
        let inference = model.infer(window).unwrap();
        let row = &expected.logits[w * 8..(w + 1) * 8];
        let top = row.iter().fold(f32::MIN, |a, &b| a.max(b));
        let sum: f32 = row.iter().map(|l| (l - top).exp()).sum();
        let softmax: Vec<f32> = row.iter().map(|l| (l - top).exp() / sum).collect();
        assert!(
            max_difference(&inference.probabilities, &softmax) <= 1e-5,
            "window {w}"
        );
        let weights = inference.modality_weights.unwrap();
        let expected_weights = &expected.modality_weights[w * 320..(w + 1) * 320];
        assert!(max_difference(&weights, expected_weights) <= 1e-4, "window {w}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The fixture's mapping with `edit` applied to its text, written into `dir`.
fn edited_mapping(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let path = dir.join("mapping.toml");
    std::fs::write(
        &path,
        edit(std::fs::read_to_string(fixture("mapping.toml")).unwrap()),
    )
    .unwrap();
    path
}

#[test]
fn a_graph_that_does_not_match_its_mapping_is_refused_by_name_and_nothing_is_written() {
    let dir = scratch("refused");
    let out = dir.join("model.onnx");
    let onnx = fixture("haptr2-authors.onnx");
    let refusal = |edit: &dyn Fn(String) -> String| {
        let mapping = edited_mapping(&dir, edit);
        let message = import(&onnx, &mapping, &out).err().unwrap().to_string();
        assert!(!out.exists(), "{message}");
        message
    };
    let cases: [(&dyn Fn(String) -> String, &str); 6] = [
        (
            &|m| m.replace("name = \"force\"", "name = \"forces\""),
            "no input named \"forces\" (the graph's inputs: force, torque)",
        ),
        (
            &|m| {
                let force_only = m.replace("channels = [0, 3]", "channels = [0, 6]");
                force_only[..force_only.find("[[inputs]]\nname = \"torque\"").unwrap()].to_owned()
                    + "[outputs]\nlogits = \"logits\"\n"
            },
            "input \"torque\" is not in the mapping's [[inputs]] (the graph's inputs: force, torque)",
        ),
        (
            &|m| {
                m.replace("channels = [0, 3]", "channels = [0, 2]")
                    .replace("channels = [3, 6]", "channels = [2, 6]")
            },
            "input \"force\" is [?, 160, 3] of float, the mapping says [batch, 160, 2] (channels 0..2)",
        ),
        (
            &|m| m.replace("window_length = 160", "window_length = 200"),
            "the mapping says [batch, 200, 3]",
        ),
        (
            &|m| m.replace("logits = \"logits\"", "logits = \"scores\""),
            "no output named \"scores\" (the graph's outputs: logits, weights)",
        ),
        (
            &|m| m.replace(", \"pvc\"]", "]"),
            "output \"logits\" is [?, 8] of float, the mapping names 7 classes",
        ),
    ];
    for (edit, expected) in cases {
        let message = refusal(edit);
        assert!(
            message.contains(expected) && message.contains("haptr2-authors.onnx"),
            "{message}"
        );
    }
    // A graph whose input is named as the wrapper's own input, which would feed itself.
    let mut proto = ModelProto::decode(&*std::fs::read(&onnx).unwrap()).unwrap();
    let graph = proto.graph.as_mut().unwrap();
    graph.input[0].name = "windows".into();
    for input in graph.node.iter_mut().flat_map(|n| n.input.iter_mut()) {
        if input == "force" {
            *input = "windows".into();
        }
    }
    let renamed = dir.join("renamed.onnx");
    std::fs::write(&renamed, proto.encode_to_vec()).unwrap();
    let mapping = edited_mapping(&dir, |m| m.replace("name = \"force\"", "name = \"windows\""));
    let message = import(&renamed, &mapping, &out).err().unwrap().to_string();
    assert!(
        message.contains("renamed.onnx: the graph already has a value named \"windows\""),
        "{message}"
    );
    assert!(!out.exists());
    // The mapping itself: an unknown key, and metadata that contradicts itself.
    let message = refusal(&|m| m.replace("variant =", "size ="));
    assert!(
        message.contains("mapping.toml") && message.contains("unknown field `size`"),
        "{message}"
    );
    let message = refusal(&|m| m.replace("std = [", "std = [0.0, "));
    assert!(message.contains("mapping.toml"), "{message}");
    // Not ONNX at all.
    let mapping = edited_mapping(&dir, |m| m);
    let message = import(&fixture("mapping.toml"), &mapping, &out)
        .err()
        .unwrap()
        .to_string();
    assert!(message.contains("mapping.toml: not an ONNX model"), "{message}");
    assert!(!out.exists());
    assert!(ImportMapping::from_file(&mapping).unwrap().metadata().is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}
