//! `terrain import`: an ONNX network exported elsewhere (the HAPTR2 authors' `HAPTR_ModAtt`
//! through `torch.onnx.export`, say) turned into a model file the classifier runs unchanged.
//!
//! The foreign graph takes one input per modality, z-scored outside the graph, and gives logits.
//! A small TOML mapping file ([`ImportMapping`]) says which input takes which channels, how to
//! normalise them, which outputs are the logits and the modality weights, and what the model
//! names (classes, channels, window, windowing). The import wraps the graph, unchanged, into the
//! project's interface (see [`crate::onnx_export`]):
//!
//! ```text
//! windows [B, L, C] -> (x - mean) / std -> Slice channels a..b -> the graph's input "force"
//!                                        -> Slice channels c..d -> the graph's input "torque"
//! the graph's logits  -> Softmax -> probabilities [B, classes]   (and logits itself)
//! the graph's weights -> modality_weights [B, L, M]
//! ```
//!
//! and adds the [`ModelMetadata`]. The written file is then loaded as the classifier loads it,
//! so a graph that does not take or give what the mapping says is refused here, not on a robot.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use common::dataset::{ChannelStats, Modality, Windowing};
use common::model::ModelMetadata;
use prost::Message;
use serde::Deserialize;
use tract_onnx::pb::{
    GraphProto, ModelProto, StringStringEntryProto, ValueInfoProto, tensor_proto::DataType,
    tensor_shape_proto::dimension::Value as Dim, type_proto,
};

use crate::onnx_export::{GraphBuilder, INPUT, LOGITS, MODALITY_WEIGHTS, PROBABILITIES, int, value_info};

/// The oldest default-domain opset the wrapper's nodes are written for (Slice with its bounds
/// as inputs).
const MIN_OPSET: i64 = 10;

/// What `terrain import` adds to a foreign graph.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImportMapping {
    /// Architecture, for example `haptr2`.
    pub model: String,
    /// Size variant, for example `light`.
    pub variant: String,
    /// Trainable parameters, as the exporting code counts them.
    pub parameters: usize,
    /// Where the model was trained, for its model card.
    pub dataset: String,
    pub class_names: Vec<String>,
    pub channel_names: Vec<String>,
    pub window_length: usize,
    pub sample_rate_hz: f64,
    /// How the classifier cuts the stream: `kind = "contact"`, or `kind = "sliding"` with `hop`.
    pub segmentation: Windowing,
    /// Per-channel mean and std of the raw reading, applied before the graph's inputs.
    pub normalisation: ChannelStats,
    /// The graph's inputs, one per modality, in the order of the modality weights.
    pub inputs: Vec<InputMapping>,
    pub outputs: OutputMapping,
}

/// One graph input: a modality and its channels of the raw reading.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputMapping {
    /// The graph input's name.
    pub name: String,
    pub modality: String,
    /// `[first, end)` of the raw reading's channels.
    pub channels: [usize; 2],
}

/// Which graph outputs are which.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputMapping {
    /// `[batch, classes]`, before the softmax.
    pub logits: String,
    /// `[batch, length, modalities]`, for a model with a Modality Attention Layer.
    pub modality_weights: Option<String>,
}

impl ImportMapping {
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let text =
            common::input_file::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The metadata the imported file carries, checked as every model file's is.
    pub fn metadata(&self) -> Result<ModelMetadata, String> {
        let metadata = ModelMetadata {
            format_version: ModelMetadata::FORMAT_VERSION,
            model: self.model.clone(),
            variant: self.variant.clone(),
            modality_attention: self.outputs.modality_weights.is_some(),
            parameters: self.parameters,
            class_names: self.class_names.clone(),
            channel_names: self.channel_names.clone(),
            modalities: self
                .inputs
                .iter()
                .map(|i| Modality::new(&i.modality, i.channels[0]..i.channels[1]))
                .collect(),
            window_length: self.window_length,
            sample_rate_hz: self.sample_rate_hz,
            windowing: self.segmentation,
            normalisation: self.normalisation.clone(),
            dataset: self.dataset.clone(),
        };
        metadata.validate()?;
        Ok(metadata)
    }
}

/// Why a graph cannot be imported with a mapping.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{0}")]
    Mapping(String),
    #[error("{path}: {reason}")]
    Graph { path: PathBuf, reason: String },
    #[error("{path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("the imported model does not load as the classifier loads it: {0}")]
    Load(#[from] terrain_inference::ModelError),
}

/// Imports the ONNX file `onnx` with the mapping file `mapping` into `out`; returns the model
/// as the classifier loads it.
pub fn import(
    onnx: &Path,
    mapping: &Path,
    out: &Path,
) -> Result<terrain_inference::TerrainModel, ImportError> {
    let spec = ImportMapping::from_file(mapping).map_err(ImportError::Mapping)?;
    let metadata = spec
        .metadata()
        .map_err(|e| ImportError::Mapping(format!("{}: {e}", mapping.display())))?;
    let bytes = common::input_file::read(onnx).map_err(|e| ImportError::Graph {
        path: onnx.to_owned(),
        reason: e.to_string(),
    })?;
    let wrapped = wrap(&bytes, &spec, &metadata).map_err(|reason| ImportError::Graph {
        path: onnx.to_owned(),
        reason: format!("{reason} (mapping {})", mapping.display()),
    })?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| ImportError::Write {
            path: dir.to_owned(),
            source,
        })?;
    }
    std::fs::write(out, &wrapped).map_err(|source| ImportError::Write {
        path: out.to_owned(),
        source,
    })?;
    match terrain_inference::TerrainModel::load(out, 1) {
        Ok(model) => Ok(model),
        Err(err) => {
            // A file the classifier cannot run is not left behind to be shipped.
            let _ = std::fs::remove_file(out);
            Err(err.into())
        }
    }
}

/// The wrapped model proto of the ONNX `bytes`, as bytes.
pub fn wrap(bytes: &[u8], spec: &ImportMapping, metadata: &ModelMetadata) -> Result<Vec<u8>, String> {
    let mut proto = ModelProto::decode(bytes).map_err(|e| format!("not an ONNX model: {e}"))?;
    let opset = proto
        .opset_import
        .iter()
        .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
        .map_or(1, |o| o.version);
    if opset < MIN_OPSET {
        return Err(format!(
            "opset {opset}, expected {MIN_OPSET} or later (export with a newer opset_version)"
        ));
    }
    let mut graph = proto.graph.take().ok_or("the file holds no graph")?;
    check_interface(&graph, spec)?;

    let (length, channels) = (metadata.window_length, metadata.channel_count());
    let classes = metadata.class_count();
    let mut g = GraphBuilder::default();
    let mean = g.constant("import_mean", &[channels], &metadata.normalisation.mean);
    let std = g.constant("import_std", &[channels], &metadata.normalisation.std);
    let centred = g.op("Sub", &[INPUT, &mean], vec![]);
    let z = g.op("Div", &[&centred, &std], vec![]);
    let axis = g.int_constant("import_axis", &[2]);
    for input in &spec.inputs {
        let [first, end] = input.channels.map(|c| c as i64);
        let starts = g.int_constant("import_start", &[first]);
        let ends = g.int_constant("import_end", &[end]);
        let slice = g.op("Slice", &[&z, &starts, &ends, &axis], vec![]);
        // The slice feeds the graph under its input's own name.
        g.rename(&slice, &input.name);
    }
    // The nodes so far come before the graph's, the ones below after it (ONNX wants the
    // nodes in topological order).
    let head = g.nodes.len();
    let probabilities = g.op("Softmax", &[&spec.outputs.logits], vec![int("axis", 1)]);
    g.rename(&probabilities, PROBABILITIES);
    let mut outputs = vec![value_info(PROBABILITIES, &[classes])];
    if spec.outputs.logits != LOGITS {
        let logits = g.op("Identity", &[&spec.outputs.logits], vec![]);
        g.rename(&logits, LOGITS);
    }
    outputs.push(value_info(LOGITS, &[classes]));
    if let Some(weights) = &spec.outputs.modality_weights {
        if weights != MODALITY_WEIGHTS {
            let copy = g.op("Identity", &[weights], vec![]);
            g.rename(&copy, MODALITY_WEIGHTS);
        }
        outputs.push(value_info(MODALITY_WEIGHTS, &[length, spec.inputs.len()]));
    }
    check_fresh_names(&graph, &g)?;

    let initializers: HashSet<String> = graph.initializer.iter().map(|t| t.name.clone()).collect();
    // An older exporter lists the initializers among the inputs too: those stay.
    graph.input.retain(|i| initializers.contains(&i.name));
    graph.input.insert(0, value_info(INPUT, &[length, channels]));
    graph.output = outputs;
    let tail = g.nodes.split_off(head);
    let foreign = std::mem::replace(&mut graph.node, g.nodes);
    graph.node.extend(foreign);
    graph.node.extend(tail);
    graph.initializer.extend(g.initializers);
    proto.graph = Some(graph);
    proto.metadata_props.retain(|p| p.key != ModelMetadata::KEY);
    proto.metadata_props.push(StringStringEntryProto {
        key: ModelMetadata::KEY.into(),
        value: serde_json::to_string(metadata).map_err(|e| e.to_string())?,
    });
    Ok(proto.encode_to_vec())
}

/// The graph's inputs and outputs against the mapping: every input mapped, each of the shape
/// its channels say, and the named outputs present with the shapes the metadata implies.
fn check_interface(graph: &GraphProto, spec: &ImportMapping) -> Result<(), String> {
    let initializers: HashSet<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let inputs: Vec<&ValueInfoProto> = graph
        .input
        .iter()
        .filter(|i| !initializers.contains(i.name.as_str()))
        .collect();
    let names = |list: &[&ValueInfoProto]| {
        list.iter()
            .map(|i| i.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let find = |name: &str| {
        inputs
            .iter()
            .find(|i| i.name == name)
            .ok_or_else(|| format!("no input named {name:?} (the graph's inputs: {})", names(&inputs)))
    };
    for mapped in &spec.inputs {
        find(&mapped.name)?;
    }
    for input in &inputs {
        if !spec.inputs.iter().any(|m| m.name == input.name) {
            return Err(format!(
                "input {:?} is not in the mapping's [[inputs]] (the graph's inputs: {})",
                input.name,
                names(&inputs)
            ));
        }
    }
    for mapped in &spec.inputs {
        let [first, end] = mapped.channels;
        let wanted = [None, Some(spec.window_length), Some(end - first)];
        check_value(find(&mapped.name)?, &wanted).map_err(|found| {
            format!(
                "input {:?} is {found}, the mapping says [batch, {}, {}] (channels {first}..{end})",
                mapped.name,
                spec.window_length,
                end - first
            )
        })?;
    }
    let outputs: Vec<&ValueInfoProto> = graph.output.iter().collect();
    let output = |name: &str| {
        outputs.iter().find(|o| o.name == name).copied().ok_or_else(|| {
            format!(
                "no output named {name:?} (the graph's outputs: {})",
                names(&outputs)
            )
        })
    };
    let classes = spec.class_names.len();
    check_value(output(&spec.outputs.logits)?, &[None, Some(classes)]).map_err(|found| {
        format!(
            "output {:?} is {found}, the mapping names {classes} classes: expected [batch, {classes}]",
            spec.outputs.logits
        )
    })?;
    if let Some(weights) = &spec.outputs.modality_weights {
        let m = spec.inputs.len();
        check_value(output(weights)?, &[None, Some(spec.window_length), Some(m)]).map_err(|found| {
            format!(
                "output {weights:?} is {found}, expected [batch, {}, {m}] (a weight per time step and modality)",
                spec.window_length
            )
        })?;
    }
    Ok(())
}

/// Whether `value` is a float tensor whose dimensions agree with `wanted` (`None`: any; a
/// symbolic dimension agrees with every size). The error describes what it is.
fn check_value(value: &ValueInfoProto, wanted: &[Option<usize>]) -> Result<(), String> {
    let Some(type_proto::Value::TensorType(tensor)) = value.r#type.as_ref().and_then(|t| t.value.as_ref())
    else {
        return Err("not a tensor".into());
    };
    let dims: Vec<Option<i64>> = tensor
        .shape
        .as_ref()
        .map(|s| {
            s.dim
                .iter()
                .map(|d| match d.value {
                    Some(Dim::DimValue(v)) => Some(v),
                    _ => None,
                })
                .collect()
        })
        .unwrap_or_default();
    let shown: Vec<String> = dims
        .iter()
        .map(|d| d.map_or_else(|| "?".to_owned(), |v| v.to_string()))
        .collect();
    let found = format!("[{}] of {}", shown.join(", "), element_type(tensor.elem_type));
    let fits = tensor.elem_type == DataType::Float as i32
        && dims.len() == wanted.len()
        && dims.iter().zip(wanted).all(|(d, w)| {
            matches!((d, w), (Some(d), Some(w)) if *d == *w as i64) || d.is_none() || w.is_none()
        });
    if fits { Ok(()) } else { Err(found) }
}

fn element_type(code: i32) -> String {
    DataType::try_from(code).map_or_else(|_| format!("type {code}"), |t| t.as_str_name().to_lowercase())
}

/// Refuses a wrapper name that the foreign graph already uses, which would join two values.
fn check_fresh_names(graph: &GraphProto, g: &GraphBuilder) -> Result<(), String> {
    let mut taken: HashSet<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    taken.extend(
        graph
            .node
            .iter()
            .flat_map(|n| n.output.iter().map(String::as_str)),
    );
    taken.extend(graph.input.iter().map(|i| i.name.as_str()));
    let produced = g
        .initializers
        .iter()
        .map(|t| t.name.as_str())
        .chain(g.nodes.iter().flat_map(|n| n.output.iter().map(String::as_str)));
    for name in produced.chain([INPUT]) {
        // The slices produce the graph's inputs by their names, which the graph lists as inputs.
        let is_input = name != INPUT && graph.input.iter().any(|i| i.name == name);
        if taken.contains(name) && !is_input {
            return Err(format!(
                "the graph already has a value named {name:?}, which the import needs for its own"
            ));
        }
    }
    Ok(())
}
