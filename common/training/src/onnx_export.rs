//! The networks written out as ONNX graphs, by hand, through `tract_onnx::pb` (the ONNX
//! protobuf structs) and prost: burn has no ONNX exporter, and the graphs are small enough to
//! spell out.
//!
//! The graph takes raw sensor windows `windows: [batch, length, channels]` and applies the
//! training normalisation itself, then the eval-mode network (dropout is the identity; every
//! BatchNorm uses its running statistics, folded into a multiply and an add). Outputs:
//! `probabilities` and `logits` `[batch, classes]`, and with the MAL `modality_weights`
//! `[batch, length, modalities]`. The file's `metadata_props` carry the [`ModelMetadata`] as
//! JSON. Opset 17 (ReduceMean takes its axes as an attribute there).

use burn::nn::{BatchNorm, LayerNorm, Linear};
use burn::prelude::*;
use common::dataset::ChannelStats;
use common::dataset::DatasetInfo;
use common::model::ModelMetadata;
use prost::Message;
use tract_onnx::pb::{
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto,
    TensorProto, TensorShapeProto, TypeProto, ValueInfoProto, attribute_proto::AttributeType,
    tensor_proto::DataType, tensor_shape_proto, type_proto,
};

use crate::cnn_rnn::{CnnRnn, ConvNorm};
use crate::haptr2::{Haptr2, ModalityAttention, NORM_EPSILON};
use crate::network::{Network, NetworkConfig};
use crate::tcn::{Tcn, WeightNormConv1d};

pub const INPUT: &str = "windows";
pub const PROBABILITIES: &str = "probabilities";
pub const LOGITS: &str = "logits";
pub const MODALITY_WEIGHTS: &str = "modality_weights";
const OPSET: i64 = 17;

/// The metadata a network trained on `info` (normalised with `normalisation`) carries.
pub fn network_metadata(
    config: &NetworkConfig,
    model: &Network,
    info: &DatasetInfo,
    normalisation: &ChannelStats,
) -> ModelMetadata {
    ModelMetadata::for_data(
        config.model_name(),
        config.variant_name(),
        model.has_modality_attention(),
        model.parameter_count(),
        info,
        normalisation,
    )
}

/// Encodes `model` (switched to eval mode here) with its metadata as ONNX bytes.
pub fn export_network(model: &Network, metadata: &ModelMetadata) -> Vec<u8> {
    let model = model.valid();
    let mut g = GraphBuilder::default();
    let stats = &metadata.normalisation;
    let channels = metadata.channel_count();
    let mean = g.constant("input_mean", &[channels], &stats.mean);
    let std = g.constant("input_std", &[channels], &stats.std);
    let centred = g.op("Sub", &[INPUT, &mean], vec![]);
    let z = g.op("Div", &[&centred, &std], vec![]);

    let mut outputs = vec![];
    let logits = match &model {
        Network::Haptr(haptr) => haptr_graph(&mut g, haptr, &z, metadata, &mut outputs),
        Network::Tcn(tcn) => tcn_graph(&mut g, tcn, &z),
        Network::CnnRnn(cnn_rnn) => cnn_rnn_graph(&mut g, cnn_rnn, &z),
    };
    g.rename(&logits, LOGITS);
    let probabilities = g.op("Softmax", &[LOGITS], vec![int("axis", -1)]);
    g.rename(&probabilities, PROBABILITIES);
    let classes = metadata.class_count();
    outputs.insert(0, (LOGITS, vec![classes]));
    outputs.insert(0, (PROBABILITIES, vec![classes]));
    encode(g, metadata, &outputs)
}

/// HAPTR2 or HAPTR on the z-scored input; returns the logits (and adds the MAL's weights to
/// `outputs`).
fn haptr_graph(
    g: &mut GraphBuilder,
    model: &Haptr2,
    z: &str,
    metadata: &ModelMetadata,
    outputs: &mut Vec<(&'static str, Vec<usize>)>,
) -> String {
    let encoder_input = match &model.attention {
        Some(mal) => {
            let (attended, weights) = modality_attention(g, mal, z);
            g.rename(&weights, MODALITY_WEIGHTS);
            outputs.push((
                MODALITY_WEIGHTS,
                vec![metadata.window_length, mal.modality_start.len()],
            ));
            g.op("Concat", &[z, &attended], vec![int("axis", 2)])
        }
        None => z.to_owned(),
    };
    let embedded = linear(g, &model.embedding, &encoder_input);
    let embedded = layer_norm(g, &model.embedding_norm, &embedded);
    let positions = model.positions.value();
    let dims = positions.dims();
    let positions = g.constant("positions", &dims, &values(positions));
    let mut x = g.op("Add", &[&embedded, &positions], vec![]);

    for layer in &model.encoder.layers {
        let attended = self_attention(g, &layer.mha, &x);
        let residual = g.op("Add", &[&x, &attended], vec![]);
        x = layer_norm(g, &layer.norm_1, &residual);
        let inner = linear(g, &layer.pwff.linear_inner, &x);
        let inner = gelu(g, &inner);
        let outer = linear(g, &layer.pwff.linear_outer, &inner);
        let residual = g.op("Add", &[&x, &outer], vec![]);
        x = layer_norm(g, &layer.norm_2, &residual);
    }
    let x = layer_norm(g, &model.final_norm, &x);
    let pooled = g.op("ReduceMean", &[&x], vec![ints("axes", &[2]), int("keepdims", 0)]);
    let normed = match &model.head_norm {
        Some(norm) => batch_norm_last_axis(g, norm, &pooled),
        None => pooled,
    };
    linear(g, &model.classifier, &normed)
}

/// The TCN on the z-scored input; returns the logits.
fn tcn_graph(g: &mut GraphBuilder, model: &Tcn, z: &str) -> String {
    // [batch, channels, length], as the convolutions take it.
    let mut x = g.op("Transpose", &[z], vec![ints("perm", &[0, 2, 1])]);
    for block in &model.blocks {
        let y = causal_conv(g, &block.first, &x);
        let y = g.op("Relu", &[&y], vec![]);
        let y = causal_conv(g, &block.second, &y);
        let y = g.op("Relu", &[&y], vec![]);
        let skip = match &block.downsample {
            // The skip path's Linear over channels is a kernel-1 convolution: W[o, i, 0] =
            // weight[i, o] (burn stores [in, out]).
            Some(layer) => {
                let weight = layer.weight.val();
                let [inputs, outs] = weight.dims();
                let weight = values(weight.swap_dims(0, 1));
                let weight = g.constant("skip_weight", &[outs, inputs, 1], &weight);
                let bias = layer
                    .bias
                    .as_ref()
                    .map(|b| values(b.val()))
                    .unwrap_or_else(|| vec![0.0; outs]);
                let bias = g.constant("skip_bias", &[outs], &bias);
                g.op("Conv", &[&x, &weight, &bias], vec![ints("kernel_shape", &[1])])
            }
            None => x.clone(),
        };
        let sum = g.op("Add", &[&y, &skip], vec![]);
        x = g.op("Relu", &[&sum], vec![]);
    }
    // Flattened channel-major, as burn (and PyTorch) reshape [batch, channels, length].
    let shape = g.int_constant("flat_shape", &[0, -1]);
    let flat = g.op("Reshape", &[&x, &shape], vec![]);
    let hidden = linear(g, &model.hidden, &flat);
    let hidden = g.op("Relu", &[&hidden], vec![]);
    linear(g, &model.classifier, &hidden)
}

/// The CNN-RNN on the z-scored input; returns the logits.
fn cnn_rnn_graph(g: &mut GraphBuilder, model: &CnnRnn, z: &str) -> String {
    let x = g.op("Transpose", &[z], vec![ints("perm", &[0, 2, 1])]);
    let x = conv_norm(g, &model.stem, &x);
    let mut x = g.op("Relu", &[&x], vec![]);
    for block in &model.blocks {
        let y = conv_norm(g, &block.first, &x);
        let y = g.op("Relu", &[&y], vec![]);
        let y = conv_norm(g, &block.second, &y);
        let sum = g.op("Add", &[&y, &x], vec![]);
        let y = g.op("Relu", &[&sum], vec![]);
        x = g.op(
            "MaxPool",
            &[&y],
            vec![ints("kernel_shape", &[2]), ints("strides", &[2])],
        );
    }
    // ONNX's GRU takes [steps, batch, features].
    let mut x = g.op("Transpose", &[&x], vec![ints("perm", &[2, 0, 1])]);
    for gru in &model.recurrent {
        x = bidirectional_gru(g, gru, &x);
    }
    let pooled = g.op("ReduceMean", &[&x], vec![ints("axes", &[0]), int("keepdims", 0)]);
    linear(g, &model.classifier, &pooled)
}

/// Conv1d with its eval-mode BatchNorm folded into the weights and bias.
fn conv_norm(g: &mut GraphBuilder, layer: &ConvNorm, x: &str) -> String {
    let weight = values(layer.conv.weight.val());
    let [outs, inputs, kernel] = layer.conv.weight.dims();
    let bias = layer
        .conv
        .bias
        .as_ref()
        .map(|b| values(b.val()))
        .unwrap_or_else(|| vec![0.0; outs]);
    let (scale, shift) = folded_batch_norm(&layer.norm);
    let per_out = inputs * kernel;
    let weight: Vec<f32> = weight
        .iter()
        .enumerate()
        .map(|(i, w)| (f64::from(*w) * f64::from(scale[i / per_out])) as f32)
        .collect();
    let bias: Vec<f32> = (0..outs)
        .map(|o| (f64::from(bias[o]) * f64::from(scale[o]) + f64::from(shift[o])) as f32)
        .collect();
    let weight = g.constant("conv_weight", &[outs, inputs, kernel], &weight);
    let bias = g.constant("conv_bias", &[outs], &bias);
    let pad = (kernel / 2) as i64;
    g.op(
        "Conv",
        &[x, &weight, &bias],
        vec![ints("kernel_shape", &[kernel as i64]), ints("pads", &[pad, pad])],
    )
}

/// burn's BiGru (reset after, gates update / reset / new) as ONNX's GRU (gates z, r, h,
/// `linear_before_reset = 1`): `x` and the result are `[steps, batch, features]`, the result's
/// features the forward direction's then the reverse's, as burn concatenates them.
fn bidirectional_gru(g: &mut GraphBuilder, gru: &burn::nn::gru::BiGru, x: &str) -> String {
    let hidden = gru.d_hidden;
    let (mut w, mut r, mut b) = (Vec::new(), Vec::new(), Vec::new());
    let mut input_width = 0;
    for direction in [&gru.forward, &gru.reverse] {
        let gates = [&direction.update_gate, &direction.reset_gate, &direction.new_gate];
        // burn's Linear weights are [in, out]; ONNX wants [out, in] per gate.
        for gate in gates {
            let weight = gate.input_transform.weight.val();
            input_width = weight.dims()[0];
            w.extend(values(weight.swap_dims(0, 1)));
            r.extend(values(gate.hidden_transform.weight.val().swap_dims(0, 1)));
        }
        let bias = |l: &Linear| {
            l.bias
                .as_ref()
                .map(|b| values(b.val()))
                .unwrap_or_else(|| vec![0.0; hidden])
        };
        for gate in gates {
            b.extend(bias(&gate.input_transform));
        }
        for gate in gates {
            b.extend(bias(&gate.hidden_transform));
        }
    }
    let w = g.constant("gru_w", &[2, 3 * hidden, input_width], &w);
    let r = g.constant("gru_r", &[2, 3 * hidden, hidden], &r);
    let b = g.constant("gru_b", &[2, 6 * hidden], &b);
    let y = g.op(
        "GRU",
        &[x, &w, &r, &b],
        vec![
            int("hidden_size", hidden as i64),
            int("linear_before_reset", 1),
            string("direction", "bidirectional"),
        ],
    );
    // Y: [steps, directions, batch, hidden] -> [steps, batch, directions x hidden].
    let y = g.op("Transpose", &[&y], vec![ints("perm", &[0, 2, 1, 3])]);
    let shape = g.int_constant("gru_out_shape", &[0, 0, 2 * hidden as i64]);
    g.op("Reshape", &[&y, &shape], vec![])
}

/// A weight-normalised causal convolution, its weight computed once: `g v / |v|`.
fn causal_conv(g: &mut GraphBuilder, conv: &WeightNormConv1d, x: &str) -> String {
    let weight = conv.weight();
    let dims = weight.dims();
    let weight = g.constant("conv_weight", &dims, &values(weight));
    let bias = conv.bias.val();
    let bias = g.constant("conv_bias", &[dims[0]], &values(bias));
    let padding = conv.causal_padding() as i64;
    g.op(
        "Conv",
        &[x, &weight, &bias],
        vec![
            ints("kernel_shape", &[dims[2] as i64]),
            ints("dilations", &[conv.dilation as i64]),
            ints("pads", &[padding, 0]),
        ],
    )
}

/// The model proto around the graph `g` built, with its input, outputs and metadata.
fn encode(g: GraphBuilder, metadata: &ModelMetadata, outputs: &[(&str, Vec<usize>)]) -> Vec<u8> {
    let channels = metadata.channel_count();

    let graph = GraphProto {
        name: metadata.display_name(),
        node: g.nodes,
        initializer: g.initializers,
        input: vec![value_info(INPUT, &[metadata.window_length, channels])],
        output: outputs
            .iter()
            .map(|(name, dims)| value_info(name, dims))
            .collect(),
        ..Default::default()
    };
    let proto = ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: "terrain-training".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        graph: Some(graph),
        metadata_props: vec![StringStringEntryProto {
            key: ModelMetadata::KEY.into(),
            value: serde_json::to_string(metadata).expect("metadata serialises"),
        }],
        ..Default::default()
    };
    proto.encode_to_vec()
}

/// The MAL; returns (attended values, weights), both `[batch, length, modalities]`.
fn modality_attention(g: &mut GraphBuilder, mal: &ModalityAttention, z: &str) -> (String, String) {
    let mut series = Vec::new();
    for ((squeeze, norm), (&start, &width)) in mal
        .squeeze
        .iter()
        .zip(&mal.squeeze_norm)
        .zip(mal.modality_start.iter().zip(&mal.modality_width))
    {
        let starts = g.int_constant("slice_start", &[start as i64]);
        let ends = g.int_constant("slice_end", &[(start + width) as i64]);
        let axes = g.int_constant("slice_axis", &[2]);
        let channels = g.op("Slice", &[z, &starts, &ends, &axes], vec![]);
        let one = linear(g, squeeze, &channels);
        let one = batch_norm_last_axis(g, norm, &one);
        series.push(gelu(g, &one));
    }
    let series_refs: Vec<&str> = series.iter().map(String::as_str).collect();
    // [batch, length, modalities]: each time step's M values, the queries.
    let steps = g.op("Concat", &series_refs, vec![int("axis", 2)]);
    // [batch, modalities, length]: each modality's series, the keys and values.
    let per_modality = g.op("Transpose", &[&steps], vec![ints("perm", &[0, 2, 1])]);
    let query = linear(g, &mal.query, &steps);
    let key = linear(g, &mal.key, &per_modality);
    let value = linear(g, &mal.value, &per_modality);
    let key_t = g.op("Transpose", &[&key], vec![ints("perm", &[0, 2, 1])]);
    let scores = g.op("MatMul", &[&query, &key_t], vec![]);
    let scale = g.constant("scale", &[], &[(mal.modality_start.len() as f32).sqrt()]);
    let scores = g.op("Div", &[&scores, &scale], vec![]);
    let weights = g.op("Softmax", &[&scores], vec![int("axis", -1)]);
    let context = g.op("MatMul", &[&weights, &value], vec![]);
    (linear(g, &mal.output, &context), weights)
}

/// Multi-head self-attention as burn computes it.
fn self_attention(g: &mut GraphBuilder, mha: &burn::nn::attention::MultiHeadAttention, x: &str) -> String {
    let (heads, d_k) = (mha.n_heads as i64, mha.d_k as i64);
    let split = g.int_constant("heads_shape", &[0, 0, heads, d_k]);
    let project = |g: &mut GraphBuilder, linear_layer: &Linear, perm: &[i64]| {
        let projected = linear(g, linear_layer, x);
        let split_heads = g.op("Reshape", &[&projected, &split], vec![]);
        g.op("Transpose", &[&split_heads], vec![ints("perm", perm)])
    };
    // [batch, heads, length, d_k], and keys as [batch, heads, d_k, length].
    let query = project(g, &mha.query, &[0, 2, 1, 3]);
    let key = project(g, &mha.key, &[0, 2, 3, 1]);
    let value = project(g, &mha.value, &[0, 2, 1, 3]);
    let scores = g.op("MatMul", &[&query, &key], vec![]);
    let scale = g.constant("scale", &[], &[(mha.d_k as f32).sqrt()]);
    let scores = g.op("Div", &[&scores, &scale], vec![]);
    let weights = g.op("Softmax", &[&scores], vec![int("axis", -1)]);
    let context = g.op("MatMul", &[&weights, &value], vec![]);
    let context = g.op("Transpose", &[&context], vec![ints("perm", &[0, 2, 1, 3])]);
    let merged_shape = g.int_constant("merged_shape", &[0, 0, mha.d_model as i64]);
    let merged = g.op("Reshape", &[&context, &merged_shape], vec![]);
    linear(g, &mha.output, &merged)
}

fn linear(g: &mut GraphBuilder, layer: &Linear, x: &str) -> String {
    // burn stores Linear weights as [in, out]: exactly MatMul's right operand.
    let weight = layer.weight.val();
    let dims = weight.dims();
    let weight = g.constant("weight", &dims, &values(weight));
    let product = g.op("MatMul", &[x, &weight], vec![]);
    match &layer.bias {
        Some(bias) => {
            let bias = bias.val();
            let dims = bias.dims();
            let bias = g.constant("bias", &dims, &values(bias));
            g.op("Add", &[&product, &bias], vec![])
        }
        None => product,
    }
}

fn layer_norm(g: &mut GraphBuilder, norm: &LayerNorm, x: &str) -> String {
    let gamma = norm.gamma.val();
    let dims = gamma.dims();
    let gamma = g.constant("ln_scale", &dims, &values(gamma));
    let beta = match &norm.beta {
        Some(beta) => values(beta.val()),
        None => vec![0.0; dims[0]],
    };
    let beta = g.constant("ln_bias", &dims, &beta);
    g.op(
        "LayerNormalization",
        &[x, &gamma, &beta],
        vec![int("axis", -1), float("epsilon", NORM_EPSILON as f32)],
    )
}

/// Eval-mode BatchNorm over features on the last axis, folded: `x * s + t`.
fn batch_norm_last_axis(g: &mut GraphBuilder, norm: &BatchNorm, x: &str) -> String {
    let (scale, shift) = folded_batch_norm(norm);
    let scale = g.constant("bn_scale", &[scale.len()], &scale);
    let shift = g.constant("bn_shift", &[shift.len()], &shift);
    let scaled = g.op("Mul", &[x, &scale], vec![]);
    g.op("Add", &[&scaled, &shift], vec![])
}

/// An eval-mode BatchNorm as a scale and a shift per feature: `s = gamma / sqrt(var + eps)`,
/// `t = beta - mean * s`.
fn folded_batch_norm(norm: &BatchNorm) -> (Vec<f32>, Vec<f32>) {
    let gamma = values(norm.gamma.val());
    let beta = values(norm.beta.val());
    let mean = values(norm.running_mean.value());
    let var = values(norm.running_var.value());
    let scale: Vec<f32> = gamma
        .iter()
        .zip(&var)
        .map(|(g, v)| (f64::from(*g) / (f64::from(*v) + NORM_EPSILON).sqrt()) as f32)
        .collect();
    let shift: Vec<f32> = beta
        .iter()
        .zip(mean.iter().zip(&scale))
        .map(|(b, (m, s))| (f64::from(*b) - f64::from(*m) * f64::from(*s)) as f32)
        .collect();
    (scale, shift)
}

/// Exact GELU: `x / 2 (1 + erf(x / sqrt 2))`.
fn gelu(g: &mut GraphBuilder, x: &str) -> String {
    let sqrt2 = g.constant("sqrt2", &[], &[std::f32::consts::SQRT_2]);
    let one = g.constant("one", &[], &[1.0]);
    let half = g.constant("half", &[], &[0.5]);
    let scaled = g.op("Div", &[x, &sqrt2], vec![]);
    let erf = g.op("Erf", &[&scaled], vec![]);
    let shifted = g.op("Add", &[&erf, &one], vec![]);
    let product = g.op("Mul", &[x, &shifted], vec![]);
    g.op("Mul", &[&product, &half], vec![])
}

fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor.into_data().try_to_vec::<f32>().expect("f32 parameters")
}

/// Collects nodes and initializers, naming every value uniquely.
/// Nodes and initializers under fresh names (`sub_3`), for the exporter and for the wrapper
/// `terrain import` puts around a foreign graph.
#[derive(Default)]
pub(crate) struct GraphBuilder {
    pub(crate) nodes: Vec<NodeProto>,
    pub(crate) initializers: Vec<TensorProto>,
    next_id: usize,
}

impl GraphBuilder {
    fn fresh(&mut self, prefix: &str) -> String {
        self.next_id += 1;
        format!("{prefix}_{}", self.next_id)
    }

    pub(crate) fn constant(&mut self, prefix: &str, dims: &[usize], data: &[f32]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let name = self.fresh(prefix);
        self.initializers.push(TensorProto {
            name: name.clone(),
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: DataType::Float as i32,
            raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        });
        name
    }

    pub(crate) fn int_constant(&mut self, prefix: &str, data: &[i64]) -> String {
        let name = self.fresh(prefix);
        self.initializers.push(TensorProto {
            name: name.clone(),
            dims: vec![data.len() as i64],
            data_type: DataType::Int64 as i32,
            raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        });
        name
    }

    /// Adds a one-output node; returns the output's name.
    pub(crate) fn op(&mut self, op_type: &str, inputs: &[&str], attribute: Vec<AttributeProto>) -> String {
        let output = self.fresh(&op_type.to_lowercase());
        self.nodes.push(NodeProto {
            name: output.clone(),
            op_type: op_type.into(),
            input: inputs.iter().map(|s| (*s).to_owned()).collect(),
            output: vec![output.clone()],
            attribute,
            ..Default::default()
        });
        output
    }

    /// Gives the output `from` of the last node that produced it the public name `to`.
    pub(crate) fn rename(&mut self, from: &str, to: &str) {
        for node in self.nodes.iter_mut().rev() {
            for input in node.input.iter_mut().filter(|i| *i == from) {
                *input = to.to_owned();
            }
            if let Some(output) = node.output.iter_mut().find(|o| *o == from) {
                *output = to.to_owned();
                return;
            }
        }
    }
}

pub(crate) fn value_info(name: &str, trailing_dims: &[usize]) -> ValueInfoProto {
    use tensor_shape_proto::{Dimension, dimension::Value};
    let mut dim = vec![Dimension {
        value: Some(Value::DimParam("batch".into())),
        ..Default::default()
    }];
    dim.extend(trailing_dims.iter().map(|&d| Dimension {
        value: Some(Value::DimValue(d as i64)),
        ..Default::default()
    }));
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: DataType::Float as i32,
                shape: Some(TensorShapeProto { dim }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

pub(crate) fn int(name: &str, value: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Int as i32,
        i: value,
        ..Default::default()
    }
}

fn ints(name: &str, values: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Ints as i32,
        ints: values.to_vec(),
        ..Default::default()
    }
}

fn string(name: &str, value: &str) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::String as i32,
        s: value.as_bytes().to_vec(),
        ..Default::default()
    }
}

fn float(name: &str, value: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Float as i32,
        f: value,
        ..Default::default()
    }
}
