//! Reads a HAPTR2 / HAPTR network out of its ONNX graph (and holds the reader the other
//! architectures' readers use), node by node, in the order the
//! training tool's exporter writes it, and refuses any graph that is not exactly that
//! architecture: each node's operator, its data input (the previous node's output), its
//! attributes and its initializers' names and shapes are checked, and nothing may be left over.
//! The weights come from the same file tract runs; there is no second format.

use std::collections::HashMap;

use common::model::ModelMetadata;
use tract_onnx::pb::{AttributeProto, GraphProto, NodeProto, TensorProto, tensor_proto::DataType};

use super::kernels::HEAD_WIDTHS;
use super::weights::{
    EncoderLayer, FoldedBatchNorm, HaptrWeights, LayerNorm, Linear, ModalityAttention, ModalitySqueeze,
};
use crate::{INPUT, MODALITY_WEIGHTS, PROBABILITIES};

const LOGITS: &str = "logits";

/// Why a graph is not one the native engine implements (the message says where it departs).
pub type Misfit = String;

/// Reads the network of `graph`, whose model file declares `metadata`.
pub fn read_haptr(graph: &GraphProto, metadata: &ModelMetadata) -> Result<HaptrWeights, Misfit> {
    let mut reader = GraphReader::new(graph);
    let (length, channels) = (metadata.window_length, metadata.channel_count());
    let (input_mean, input_std, z) = reader.normalisation(channels)?;

    let (attention, encoder_input, encoder_width) = if metadata.modality_attention {
        let (attention, attended) = reader.modality_attention(&z, metadata)?;
        let concat = reader.node("Concat", &z)?;
        reader.expect_int(concat, "axis", 2)?;
        if concat.input.get(1) != Some(&attended) || concat.input.len() != 2 {
            return Err(format!(
                "Concat {} does not join the input and the attended values",
                concat.name
            ));
        }
        let width = channels + attention.squeeze.len();
        (Some(attention), out(concat), width)
    } else {
        (None, z, channels)
    };

    let (embedding, x) = reader.linear(&encoder_input, encoder_width)?;
    let width = embedding.outputs();
    let (embedding_norm, x) = reader.layer_norm(&x, width)?;
    let add = reader.node("Add", &x)?;
    let positions = reader.constant(add, 1, "positions", &[1, length, width])?;
    let mut x = out(add);

    let mut layers = Vec::new();
    // Encoder layers until the final LayerNorm, which follows the last layer directly.
    while reader.peek_op() == Some("MatMul") {
        let (layer, next) = reader.encoder_layer(&x, width)?;
        layers.push(layer);
        x = next;
    }
    if layers.is_empty() {
        return Err("no transformer encoder layer".into());
    }
    let (final_norm, x) = reader.layer_norm(&x, width)?;
    let pooled = reader.node("ReduceMean", &x)?;
    reader.expect_ints(pooled, "axes", &[2])?;
    reader.expect_int(pooled, "keepdims", 0)?;
    let mut x = out(pooled);
    let head_norm = if reader.peek_op() == Some("Mul") {
        let (norm, next) = reader.batch_norm(&x, length)?;
        x = next;
        Some(norm)
    } else {
        None
    };
    if (metadata.model == "haptr2") != head_norm.is_some() {
        return Err(format!(
            "a {} model {} a BatchNorm before its head",
            metadata.model,
            if head_norm.is_some() { "has" } else { "lacks" }
        ));
    }
    let classifier = reader.head(&x, length, metadata)?;
    Ok(HaptrWeights {
        length,
        channels,
        input_mean,
        input_std,
        attention,
        embedding,
        embedding_norm,
        positions,
        layers,
        final_norm,
        head_norm,
        classifier,
    })
}

pub(super) fn out(node: &NodeProto) -> String {
    node.output[0].clone()
}

pub(super) struct GraphReader<'a> {
    nodes: &'a [NodeProto],
    next: usize,
    initializers: HashMap<&'a str, &'a TensorProto>,
}

impl<'a> GraphReader<'a> {
    pub(super) fn new(graph: &'a GraphProto) -> Self {
        Self {
            nodes: &graph.node,
            next: 0,
            initializers: graph.initializer.iter().map(|t| (t.name.as_str(), t)).collect(),
        }
    }

    pub(super) fn peek_op(&self) -> Option<&'a str> {
        self.nodes.get(self.next).map(|n| n.op_type.as_str())
    }

    /// The next node, which must be a one-output `op` whose first input is `input`.
    pub(super) fn node(&mut self, op: &str, input: &str) -> Result<&'a NodeProto, Misfit> {
        let index = self.next;
        let node = self
            .nodes
            .get(index)
            .ok_or_else(|| format!("the graph ends where a {op} node of {input:?} was expected"))?;
        if node.op_type != op
            || node.input.first().map(String::as_str) != Some(input)
            || node.output.len() != 1
        {
            return Err(format!(
                "node {index} is {} {:?} of {:?}, expected {op} of {input:?}",
                node.op_type, node.name, node.input
            ));
        }
        self.next += 1;
        Ok(node)
    }

    /// Input `index` of `node`: an f32 initializer named `prefix_N` of shape `dims`.
    pub(super) fn constant(
        &self,
        node: &NodeProto,
        index: usize,
        prefix: &str,
        dims: &[usize],
    ) -> Result<Vec<f32>, Misfit> {
        let tensor = self.initializer(node, index, prefix)?;
        let shape: Vec<i64> = dims.iter().map(|&d| d as i64).collect();
        if tensor.dims != shape {
            return Err(format!(
                "{} has shape {:?}, expected {dims:?}",
                tensor.name, tensor.dims
            ));
        }
        floats(tensor)
    }

    /// Input `index` of `node`: an f32 initializer named `prefix_N` of rank `rank`; returns its
    /// dimensions and values.
    pub(super) fn constant_of_rank(
        &self,
        node: &NodeProto,
        index: usize,
        prefix: &str,
        rank: usize,
    ) -> Result<(Vec<usize>, Vec<f32>), Misfit> {
        let tensor = self.initializer(node, index, prefix)?;
        if tensor.dims.len() != rank || tensor.dims.iter().any(|&d| d <= 0) {
            return Err(format!(
                "{} has shape {:?}, expected rank {rank}",
                tensor.name, tensor.dims
            ));
        }
        Ok((tensor.dims.iter().map(|&d| d as usize).collect(), floats(tensor)?))
    }

    pub(super) fn scalar(&self, node: &NodeProto, index: usize, prefix: &str) -> Result<f32, Misfit> {
        Ok(self.constant(node, index, prefix, &[])?[0])
    }

    pub(super) fn int_constant(
        &self,
        node: &NodeProto,
        index: usize,
        prefix: &str,
    ) -> Result<Vec<i64>, Misfit> {
        let tensor = self.initializer(node, index, prefix)?;
        if tensor.data_type != DataType::Int64 as i32 || tensor.dims.len() != 1 {
            return Err(format!("{} is not a list of int64", tensor.name));
        }
        if !tensor.int64_data.is_empty() {
            return Ok(tensor.int64_data.clone());
        }
        if tensor.raw_data.len() != 8 * tensor.dims[0] as usize {
            return Err(format!(
                "{} holds {} bytes for {} int64",
                tensor.name,
                tensor.raw_data.len(),
                tensor.dims[0]
            ));
        }
        Ok(tensor
            .raw_data
            .as_chunks::<8>()
            .0
            .iter()
            .map(|b| i64::from_le_bytes(*b))
            .collect())
    }

    fn initializer(&self, node: &NodeProto, index: usize, prefix: &str) -> Result<&'a TensorProto, Misfit> {
        let name = node
            .input
            .get(index)
            .ok_or_else(|| format!("{} {:?} has no input {index}", node.op_type, node.name))?;
        let tensor = self.initializers.get(name.as_str()).ok_or_else(|| {
            format!(
                "input {index} of {} {:?} is {name:?}, not an initializer",
                node.op_type, node.name
            )
        })?;
        let named = name
            .strip_prefix(prefix)
            .is_some_and(|rest| rest.starts_with('_') && rest[1..].bytes().all(|b| b.is_ascii_digit()));
        if !named {
            return Err(format!(
                "{} {:?} takes {name:?} where a {prefix}_N initializer was expected",
                node.op_type, node.name
            ));
        }
        Ok(tensor)
    }

    pub(super) fn attribute(&self, node: &'a NodeProto, name: &str) -> Result<&'a AttributeProto, Misfit> {
        node.attribute
            .iter()
            .find(|a| a.name == name)
            .ok_or_else(|| format!("{} {:?} has no attribute {name}", node.op_type, node.name))
    }

    pub(super) fn expect_int(&self, node: &'a NodeProto, name: &str, value: i64) -> Result<(), Misfit> {
        let found = self.attribute(node, name)?.i;
        if found != value {
            return Err(format!(
                "{} {:?} has {name} = {found}, expected {value}",
                node.op_type, node.name
            ));
        }
        Ok(())
    }

    pub(super) fn expect_ints(&self, node: &'a NodeProto, name: &str, value: &[i64]) -> Result<(), Misfit> {
        let found = &self.attribute(node, name)?.ints;
        if found != value {
            return Err(format!(
                "{} {:?} has {name} = {found:?}, expected {value:?}",
                node.op_type, node.name
            ));
        }
        Ok(())
    }

    pub(super) fn finish(&self) -> Result<(), Misfit> {
        match self.nodes.get(self.next) {
            None => Ok(()),
            Some(node) => Err(format!(
                "{} nodes follow the output, from {} {:?}",
                self.nodes.len() - self.next,
                node.op_type,
                node.name
            )),
        }
    }

    /// The graph's first two nodes, `Sub(windows, input_mean)` and `Div(., input_std)`;
    /// returns the mean, the standard deviation and the z-scored value.
    pub(super) fn normalisation(&mut self, channels: usize) -> Result<(Vec<f32>, Vec<f32>, String), Misfit> {
        let centred = self.node("Sub", INPUT)?;
        let mean = self.constant(centred, 1, "input_mean", &[channels])?;
        let z = self.node("Div", &out(centred))?;
        let std = self.constant(z, 1, "input_std", &[channels])?;
        Ok((mean, std, out(z)))
    }

    /// The graph's last nodes: the classifier (a Linear of `x`'s `inputs` values to the
    /// metadata's classes, named `logits`) and its Softmax, named `probabilities`.
    pub(super) fn head(
        &mut self,
        x: &str,
        inputs: usize,
        metadata: &ModelMetadata,
    ) -> Result<Linear, Misfit> {
        let (classifier, logits) = self.linear(x, inputs)?;
        if logits != LOGITS || classifier.outputs() != metadata.class_count() {
            return Err(format!(
                "the head gives {} values as {logits:?}, expected {} classes as {LOGITS:?}",
                classifier.outputs(),
                metadata.class_count()
            ));
        }
        let softmax = self.node("Softmax", LOGITS)?;
        self.expect_int(softmax, "axis", -1)?;
        if out(softmax) != PROBABILITIES {
            return Err(format!(
                "the last Softmax gives {:?}, expected {PROBABILITIES:?}",
                out(softmax)
            ));
        }
        self.finish()?;
        Ok(classifier)
    }

    /// `MatMul(x, weight)` and, if the next node adds a bias to it, `Add(., bias)`.
    pub(super) fn linear(&mut self, x: &str, inputs: usize) -> Result<(Linear, String), Misfit> {
        let product = self.node("MatMul", x)?;
        let (dims, weight) = self.constant_of_rank(product, 1, "weight", 2)?;
        if dims[0] != inputs {
            return Err(format!(
                "{} takes {} inputs, the value before it has {inputs}",
                product.input[1], dims[0]
            ));
        }
        let outputs = dims[1];
        let mut result = out(product);
        let next = self.nodes.get(self.next);
        let bias = match next {
            Some(add) if add.op_type == "Add" && add.input.first() == Some(&result) => {
                let add = self.node("Add", &result)?;
                result = out(add);
                self.constant(add, 1, "bias", &[outputs])?
            }
            _ => vec![0.0; outputs],
        };
        Ok((Linear { inputs, weight, bias }, result))
    }

    fn layer_norm(&mut self, x: &str, width: usize) -> Result<(LayerNorm, String), Misfit> {
        let node = self.node("LayerNormalization", x)?;
        self.expect_int(node, "axis", -1)?;
        let epsilon = self.attribute(node, "epsilon")?.f;
        if !(epsilon.is_finite() && epsilon > 0.0) {
            return Err(format!(
                "LayerNormalization {:?} has epsilon {epsilon}",
                node.name
            ));
        }
        let gamma = self.constant(node, 1, "ln_scale", &[width])?;
        let beta = self.constant(node, 2, "ln_bias", &[width])?;
        Ok((LayerNorm { gamma, beta, epsilon }, out(node)))
    }

    /// `Mul(x, bn_scale)`, `Add(., bn_shift)` over the last axis of `width` features.
    fn batch_norm(&mut self, x: &str, width: usize) -> Result<(FoldedBatchNorm, String), Misfit> {
        let scaled = self.node("Mul", x)?;
        let scale = self.constant(scaled, 1, "bn_scale", &[width])?;
        let shifted = self.node("Add", &out(scaled))?;
        let shift = self.constant(shifted, 1, "bn_shift", &[width])?;
        Ok((FoldedBatchNorm { scale, shift }, out(shifted)))
    }

    /// `x / 2 (1 + erf(x / sqrt 2))` in five nodes.
    fn gelu(&mut self, x: &str) -> Result<String, Misfit> {
        let scaled = self.node("Div", x)?;
        let sqrt2 = self.scalar(scaled, 1, "sqrt2")?;
        let erf = self.node("Erf", &out(scaled))?;
        let shifted = self.node("Add", &out(erf))?;
        let one = self.scalar(shifted, 1, "one")?;
        let product = self.node("Mul", x)?;
        if product.input.get(1) != Some(&out(shifted)) {
            return Err(format!("Mul {:?} is not x (1 + erf)", product.name));
        }
        let halved = self.node("Mul", &out(product))?;
        let half = self.scalar(halved, 1, "half")?;
        if (sqrt2, one, half) != (std::f32::consts::SQRT_2, 1.0, 0.5) {
            return Err(format!(
                "GELU with constants {sqrt2}, {one}, {half}, expected sqrt 2, 1, 1/2"
            ));
        }
        Ok(out(halved))
    }

    /// `Div(scores, scale)`, `Softmax(axis -1)`; returns the scale and the weights.
    fn scaled_softmax(&mut self, scores: &str) -> Result<(f32, String), Misfit> {
        let divided = self.node("Div", scores)?;
        let scale = self.scalar(divided, 1, "scale")?;
        let softmax = self.node("Softmax", &out(divided))?;
        self.expect_int(softmax, "axis", -1)?;
        if !(scale.is_finite() && scale > 0.0) {
            return Err(format!("attention scale {scale}"));
        }
        Ok((scale, out(softmax)))
    }

    pub(super) fn second_input_is(node: &NodeProto, value: &str) -> Result<(), Misfit> {
        if node.input.get(1).map(String::as_str) != Some(value) || node.input.len() != 2 {
            return Err(format!(
                "{} {:?} takes {:?}, expected {value:?} second",
                node.op_type, node.name, node.input
            ));
        }
        Ok(())
    }

    fn modality_attention(
        &mut self,
        z: &str,
        metadata: &ModelMetadata,
    ) -> Result<(ModalityAttention, String), Misfit> {
        let length = metadata.window_length;
        let mut squeeze = Vec::new();
        let mut series = Vec::new();
        for modality in &metadata.modalities {
            let slice = self.node("Slice", z)?;
            let bounds = (
                self.int_constant(slice, 1, "slice_start")?,
                self.int_constant(slice, 2, "slice_end")?,
                self.int_constant(slice, 3, "slice_axis")?,
            );
            let (start, end) = (modality.channels.start as i64, modality.channels.end as i64);
            if bounds != (vec![start], vec![end], vec![2]) {
                return Err(format!(
                    "Slice {:?} takes channels {:?}, the metadata's {} is {start}..{end}",
                    slice.name, bounds, modality.name
                ));
            }
            let width = modality.channels.len();
            let (linear, x) = self.linear(&out(slice), width)?;
            if linear.outputs() != 1 {
                return Err(format!(
                    "modality {} is squeezed to {} values, not 1",
                    modality.name,
                    linear.outputs()
                ));
            }
            let (norm, x) = self.batch_norm(&x, 1)?;
            series.push(self.gelu(&x)?);
            squeeze.push(ModalitySqueeze {
                start: modality.channels.start,
                width,
                linear,
                norm,
            });
        }
        let modalities = squeeze.len();
        let steps = self.node("Concat", &series[0])?;
        self.expect_int(steps, "axis", 2)?;
        if steps.input != series {
            return Err(format!(
                "Concat {:?} does not join the {modalities} modality series",
                steps.name
            ));
        }
        let steps = out(steps);
        let per_modality = self.node("Transpose", &steps)?;
        self.expect_ints(per_modality, "perm", &[0, 2, 1])?;
        let per_modality = out(per_modality);
        let (query, q) = self.linear(&steps, modalities)?;
        let (key, k) = self.linear(&per_modality, length)?;
        let (value, v) = self.linear(&per_modality, length)?;
        for (name, linear) in [("query", &query), ("key", &key), ("value", &value)] {
            if linear.outputs() != modalities {
                return Err(format!(
                    "the MAL's {name} projection gives {} values, not {modalities}",
                    linear.outputs()
                ));
            }
        }
        let key_t = self.node("Transpose", &k)?;
        self.expect_ints(key_t, "perm", &[0, 2, 1])?;
        let scores = self.node("MatMul", &q)?;
        Self::second_input_is(scores, &out(key_t))?;
        let (scale, weights) = self.scaled_softmax(&out(scores))?;
        if weights != MODALITY_WEIGHTS {
            return Err(format!(
                "the MAL's weights are {weights:?}, expected the output {MODALITY_WEIGHTS:?}"
            ));
        }
        let context = self.node("MatMul", &weights)?;
        Self::second_input_is(context, &v)?;
        let (output, attended) = self.linear(&out(context), modalities)?;
        let attention = ModalityAttention {
            squeeze,
            query,
            key,
            value,
            output,
            scale,
        };
        Ok((attention, attended))
    }

    /// One projection of the self-attention, split into heads: `MatMul`, `Add`, `Reshape`,
    /// `Transpose(perm)`; returns it, the heads and the width of a head.
    fn head_projection(
        &mut self,
        x: &str,
        width: usize,
        perm: &[i64],
    ) -> Result<(Linear, usize, usize, String), Misfit> {
        let (linear, projected) = self.linear(x, width)?;
        let split = self.node("Reshape", &projected)?;
        let shape = self.int_constant(split, 1, "heads_shape")?;
        let [0, 0, heads, head_width] = shape[..] else {
            return Err(format!(
                "Reshape {:?} to {shape:?}, expected [0, 0, heads, width]",
                split.name
            ));
        };
        if heads <= 0
            || head_width <= 0
            || (heads * head_width) as usize != width
            || linear.outputs() != width
        {
            return Err(format!("{heads} heads of {head_width} for a width of {width}"));
        }
        if !HEAD_WIDTHS.contains(&(head_width as usize)) {
            return Err(format!(
                "heads of {head_width} features; the native engine runs heads of {HEAD_WIDTHS:?}"
            ));
        }
        let transposed = self.node("Transpose", &out(split))?;
        self.expect_ints(transposed, "perm", perm)?;
        Ok((linear, heads as usize, head_width as usize, out(transposed)))
    }

    fn encoder_layer(&mut self, x: &str, width: usize) -> Result<(EncoderLayer, String), Misfit> {
        let (query, heads, head_width, q) = self.head_projection(x, width, &[0, 2, 1, 3])?;
        let (key, _, _, k) = self.head_projection(x, width, &[0, 2, 3, 1])?;
        let (value, _, _, v) = self.head_projection(x, width, &[0, 2, 1, 3])?;
        let scores = self.node("MatMul", &q)?;
        Self::second_input_is(scores, &k)?;
        let (scale, weights) = self.scaled_softmax(&out(scores))?;
        if (scale - (head_width as f32).sqrt()).abs() > 1e-6 * scale {
            return Err(format!("attention scale {scale}, expected sqrt({head_width})"));
        }
        let context = self.node("MatMul", &weights)?;
        Self::second_input_is(context, &v)?;
        let merged = self.node("Transpose", &out(context))?;
        self.expect_ints(merged, "perm", &[0, 2, 1, 3])?;
        let reshaped = self.node("Reshape", &out(merged))?;
        let shape = self.int_constant(reshaped, 1, "merged_shape")?;
        if shape != [0, 0, width as i64] {
            return Err(format!(
                "Reshape {:?} to {shape:?}, expected [0, 0, {width}]",
                reshaped.name
            ));
        }
        let (output, attended) = self.linear(&out(reshaped), width)?;
        let residual = self.node("Add", x)?;
        Self::second_input_is(residual, &attended)?;
        let (norm_1, x1) = self.layer_norm(&out(residual), width)?;
        let (inner, hidden) = self.linear(&x1, width)?;
        let hidden = self.gelu(&hidden)?;
        let (outer, y) = self.linear(&hidden, inner.outputs())?;
        if outer.outputs() != width {
            return Err(format!(
                "the feed-forward gives {} values, the width is {width}",
                outer.outputs()
            ));
        }
        let residual = self.node("Add", &x1)?;
        Self::second_input_is(residual, &y)?;
        let (norm_2, x2) = self.layer_norm(&out(residual), width)?;

        // Query, key and value side by side, head-major as the Reshape splits them, the
        // query's columns divided by sqrt(d_k) so that the scores need no division.
        let mut qkv = Linear {
            inputs: width,
            weight: Vec::with_capacity(width * 3 * width),
            bias: Vec::with_capacity(3 * width),
        };
        for i in 0..width {
            let row = |l: &Linear| l.weight[i * width..(i + 1) * width].to_vec();
            qkv.weight.extend(row(&query).iter().map(|w| w / scale));
            qkv.weight.extend(row(&key));
            qkv.weight.extend(row(&value));
        }
        qkv.bias.extend(query.bias.iter().map(|b| b / scale));
        qkv.bias.extend(&key.bias);
        qkv.bias.extend(&value.bias);
        let layer = EncoderLayer {
            heads,
            qkv,
            output,
            norm_1,
            inner,
            outer,
            norm_2,
        };
        Ok((layer, x2))
    }
}

/// An f32 initializer's values, from `raw_data` (little-endian) or `float_data` (the loader has
/// already refused non-finite weights, for every engine).
fn floats(tensor: &TensorProto) -> Result<Vec<f32>, Misfit> {
    if tensor.data_type != DataType::Float as i32 {
        return Err(format!("{} is not float32", tensor.name));
    }
    let count: usize = tensor.dims.iter().map(|&d| d as usize).product();
    let values: Vec<f32> = if tensor.raw_data.is_empty() {
        tensor.float_data.clone()
    } else {
        tensor
            .raw_data
            .as_chunks::<4>()
            .0
            .iter()
            .map(|b| f32::from_le_bytes(*b))
            .collect()
    };
    if values.len() != count || (!tensor.raw_data.is_empty() && tensor.raw_data.len() != 4 * count) {
        return Err(format!(
            "{} holds {} values for shape {:?}",
            tensor.name,
            values.len(),
            tensor.dims
        ));
    }
    Ok(values)
}
