//! Reads a TCN or a CNN-RNN out of its ONNX graph, node by node in the order the training
//! tool's exporter writes them, with the same checks as for HAPTR (see [`super::graph`]):
//! operators, data inputs, attributes, initializer names and shapes, nothing left over.

use common::model::ModelMetadata;
use tract_onnx::pb::{GraphProto, NodeProto};

use super::cnn_rnn::{CnnRnnBlock, CnnRnnWeights};
use super::conv::Conv1d;
use super::graph::{GraphReader, Misfit, out};
use super::gru::{BidirectionalGru, GruDirection};
use super::tcn::{TcnBlock, TcnWeights};
use super::weights::Linear;

/// Reads the TCN of `graph`, whose model file declares `metadata`.
pub fn read_tcn(graph: &GraphProto, metadata: &ModelMetadata) -> Result<TcnWeights, Misfit> {
    let mut reader = GraphReader::new(graph);
    let (length, channels) = (metadata.window_length, metadata.channel_count());
    let (input_mean, input_std, z) = reader.normalisation(channels)?;
    let mut x = reader.transpose(&z, &[0, 2, 1])?;
    let mut width = channels;
    let mut blocks = Vec::new();
    while reader.peek_op() == Some("Conv") {
        let (first, inner) = reader.conv(&x, "conv", width, length)?;
        let inner = out(reader.node("Relu", &inner)?);
        let (second, y) = reader.conv(&inner, "conv", first.outputs(), length)?;
        let y = out(reader.node("Relu", &y)?);
        let (skip, skipped) = if reader.peek_op() == Some("Conv") {
            let (skip, skipped) = reader.conv(&x, "skip", width, length)?;
            (Some(skip), skipped)
        } else {
            (None, x.clone())
        };
        let outputs = second.outputs();
        if skip.as_ref().map_or(width, Conv1d::outputs) != outputs || first.outputs() != outputs {
            return Err(format!(
                "TCN block {} widens {width} channels to {} then {outputs} with a skip path of {}",
                blocks.len(),
                first.outputs(),
                skip.as_ref().map_or(width, Conv1d::outputs)
            ));
        }
        let sum = reader.node("Add", &y)?;
        GraphReader::second_input_is(sum, &skipped)?;
        x = out(reader.node("Relu", &out(sum))?);
        blocks.push(TcnBlock { first, second, skip });
        width = outputs;
    }
    if blocks.is_empty() {
        return Err("no TCN block".into());
    }
    let flat = reader.node("Reshape", &x)?;
    let shape = reader.int_constant(flat, 1, "flat_shape")?;
    if shape != [0, -1] {
        return Err(format!("Reshape {:?} to {shape:?}, expected [0, -1]", flat.name));
    }
    let (hidden, h) = reader.linear(&out(flat), length * width)?;
    let h = out(reader.node("Relu", &h)?);
    let classifier = reader.head(&h, hidden.outputs(), metadata)?;
    Ok(TcnWeights {
        length,
        channels,
        input_mean,
        input_std,
        blocks,
        hidden: time_major_rows(hidden, width, length),
        classifier,
    })
}

/// A Linear over `[width, length]` flattened channel-major, reordered to take the same values
/// flattened time-major: row `c * length + t` becomes row `t * width + c`.
fn time_major_rows(linear: Linear, width: usize, length: usize) -> Linear {
    let outputs = linear.outputs();
    let mut weight = vec![0f32; linear.weight.len()];
    for c in 0..width {
        for t in 0..length {
            let (from, to) = ((c * length + t) * outputs, (t * width + c) * outputs);
            weight[to..to + outputs].copy_from_slice(&linear.weight[from..from + outputs]);
        }
    }
    Linear { weight, ..linear }
}

/// Reads the CNN-RNN of `graph`, whose model file declares `metadata`.
pub fn read_cnn_rnn(graph: &GraphProto, metadata: &ModelMetadata) -> Result<CnnRnnWeights, Misfit> {
    let mut reader = GraphReader::new(graph);
    let (length, channels) = (metadata.window_length, metadata.channel_count());
    let (input_mean, input_std, z) = reader.normalisation(channels)?;
    let x = reader.transpose(&z, &[0, 2, 1])?;
    let (stem, x) = reader.conv(&x, "conv", channels, length)?;
    let mut x = out(reader.node("Relu", &x)?);
    let width = stem.outputs();
    let mut steps = length;
    let mut blocks = Vec::new();
    while reader.peek_op() == Some("Conv") {
        let (first, inner) = reader.conv(&x, "conv", width, steps)?;
        let inner = out(reader.node("Relu", &inner)?);
        let (second, y) = reader.conv(&inner, "conv", width, steps)?;
        if first.outputs() != width || second.outputs() != width {
            return Err(format!(
                "CNN-RNN block {} changes the width {width} (to {} then {}); the residual needs it kept",
                blocks.len(),
                first.outputs(),
                second.outputs()
            ));
        }
        let sum = reader.node("Add", &y)?;
        GraphReader::second_input_is(sum, &x)?;
        let y = out(reader.node("Relu", &out(sum))?);
        let pool = reader.node("MaxPool", &y)?;
        reader.expect_ints(pool, "kernel_shape", &[2])?;
        reader.expect_ints(pool, "strides", &[2])?;
        only_attributes(pool, &["kernel_shape", "strides"])?;
        x = out(pool);
        steps /= 2;
        blocks.push(CnnRnnBlock { first, second });
    }
    if blocks.is_empty() || steps == 0 {
        return Err(format!(
            "{} residual blocks leave {steps} of {length} steps for the recurrent layers",
            blocks.len()
        ));
    }
    let mut x = reader.transpose(&x, &[2, 0, 1])?;
    let mut features = width;
    let mut recurrent = Vec::new();
    while reader.peek_op() == Some("GRU") {
        let (gru, y) = reader.bidirectional_gru(&x, features)?;
        features = 2 * gru.hidden;
        recurrent.push(gru);
        x = y;
    }
    if recurrent.is_empty() {
        return Err("no GRU layer".into());
    }
    let mean = reader.node("ReduceMean", &x)?;
    reader.expect_ints(mean, "axes", &[0])?;
    reader.expect_int(mean, "keepdims", 0)?;
    let classifier = reader.head(&out(mean), features, metadata)?;
    Ok(CnnRnnWeights {
        length,
        channels,
        input_mean,
        input_std,
        stem,
        blocks,
        recurrent,
        classifier,
    })
}

/// Refuses attributes other than `known` (an `auto_pad`, `group` or `ceil_mode` would change
/// what the node computes).
fn only_attributes(node: &NodeProto, known: &[&str]) -> Result<(), Misfit> {
    match node.attribute.iter().find(|a| !known.contains(&a.name.as_str())) {
        Some(a) => Err(format!(
            "{} {:?} has attribute {}, which the native engine does not implement",
            node.op_type, node.name, a.name
        )),
        None => Ok(()),
    }
}

impl GraphReader<'_> {
    fn transpose(&mut self, x: &str, perm: &[i64]) -> Result<String, Misfit> {
        let node = self.node("Transpose", x)?;
        self.expect_ints(node, "perm", perm)?;
        Ok(out(node))
    }

    /// `Conv(x, prefix_weight, prefix_bias)` over `inputs` channels of `length` steps, stride
    /// 1, one group; returns the layer and its output.
    fn conv(
        &mut self,
        x: &str,
        prefix: &str,
        inputs: usize,
        length: usize,
    ) -> Result<(Conv1d, String), Misfit> {
        let node = self.node("Conv", x)?;
        only_attributes(node, &["kernel_shape", "dilations", "pads", "strides"])?;
        let (dims, weight) = self.constant_of_rank(node, 1, &format!("{prefix}_weight"), 3)?;
        let (outputs, kernel) = (dims[0], dims[2]);
        if dims[1] != inputs {
            return Err(format!(
                "Conv {:?} takes {} channels, the value before it has {inputs}",
                node.name, dims[1]
            ));
        }
        let bias = self.constant(node, 2, &format!("{prefix}_bias"), &[outputs])?;
        self.expect_ints(node, "kernel_shape", &[kernel as i64])?;
        let ints_or = |name: &str, default: Vec<i64>| {
            node.attribute
                .iter()
                .find(|a| a.name == name)
                .map_or(default, |a| a.ints.clone())
        };
        let (dilations, pads, strides) = (
            ints_or("dilations", vec![1]),
            ints_or("pads", vec![0, 0]),
            ints_or("strides", vec![1]),
        );
        let valid =
            |v: &[i64], n: usize| v.len() == n && v.iter().all(|&d| (0..=i64::from(u16::MAX)).contains(&d));
        if !valid(&dilations, 1) || dilations[0] == 0 || !valid(&pads, 2) || strides != [1] {
            return Err(format!(
                "Conv {:?} has dilations {dilations:?}, pads {pads:?}, strides {strides:?}; the native engine implements one dilation, two pads and stride 1",
                node.name
            ));
        }
        let conv = Conv1d::from_onnx(
            [outputs, inputs, kernel],
            &weight,
            bias,
            dilations[0] as usize,
            [pads[0] as usize, pads[1] as usize],
        );
        if conv.output_length(length) != Some(length) {
            return Err(format!(
                "Conv {:?} turns {length} steps into {:?}; the architecture keeps the length",
                node.name,
                conv.output_length(length)
            ));
        }
        Ok((conv, out(node)))
    }

    /// ONNX's bidirectional `GRU(x, gru_w, gru_r, gru_b)` (`linear_before_reset = 1`, no
    /// sequence lengths or initial state) over `[steps, batch, inputs]`, then the
    /// `Transpose` and `Reshape` that put the two directions side by side.
    fn bidirectional_gru(&mut self, x: &str, inputs: usize) -> Result<(BidirectionalGru, String), Misfit> {
        let node = self.node("GRU", x)?;
        only_attributes(node, &["hidden_size", "linear_before_reset", "direction"])?;
        if node.input.len() != 4 {
            return Err(format!(
                "GRU {:?} has {} inputs; the native engine implements X, W, R and B only",
                node.name,
                node.input.len()
            ));
        }
        self.expect_int(node, "linear_before_reset", 1)?;
        let direction = &self.attribute(node, "direction")?.s;
        if direction != b"bidirectional" {
            return Err(format!(
                "GRU {:?} runs {:?}, expected bidirectional",
                node.name,
                String::from_utf8_lossy(direction)
            ));
        }
        let hidden = self.attribute(node, "hidden_size")?.i;
        let hidden = usize::try_from(hidden)
            .ok()
            .filter(|&h| (1..=4096).contains(&h))
            .ok_or_else(|| format!("GRU {:?} has hidden_size {hidden}", node.name))?;
        let w = self.constant(node, 1, "gru_w", &[2, 3 * hidden, inputs])?;
        let r = self.constant(node, 2, "gru_r", &[2, 3 * hidden, hidden])?;
        let b = self.constant(node, 3, "gru_b", &[2, 6 * hidden])?;
        let direction = |d: usize| {
            let bias = &b[d * 6 * hidden..(d + 1) * 6 * hidden];
            GruDirection {
                input: transposed(
                    &w[d * 3 * hidden * inputs..(d + 1) * 3 * hidden * inputs],
                    inputs,
                    &bias[..3 * hidden],
                ),
                recurrent: transposed(
                    &r[d * 3 * hidden * hidden..(d + 1) * 3 * hidden * hidden],
                    hidden,
                    &bias[3 * hidden..],
                ),
            }
        };
        let gru = BidirectionalGru {
            hidden,
            directions: [direction(0), direction(1)],
        };
        let y = self.transpose(&out(node), &[0, 2, 1, 3])?;
        let reshape = self.node("Reshape", &y)?;
        let shape = self.int_constant(reshape, 1, "gru_out_shape")?;
        if shape != [0, 0, 2 * hidden as i64] {
            return Err(format!(
                "Reshape {:?} to {shape:?}, expected [0, 0, {}]",
                reshape.name,
                2 * hidden
            ));
        }
        Ok((gru, out(reshape)))
    }
}

/// ONNX's `[outputs, inputs]` gate weights as a Linear (`inputs x outputs`) with `bias`.
fn transposed(weight: &[f32], inputs: usize, bias: &[f32]) -> Linear {
    let outputs = bias.len();
    let mut rearranged = vec![0f32; weight.len()];
    for o in 0..outputs {
        for i in 0..inputs {
            rearranged[i * outputs + o] = weight[o * inputs + i];
        }
    }
    Linear {
        inputs,
        weight: rearranged,
        bias: bias.to_vec(),
    }
}
