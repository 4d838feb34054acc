//! What loading checks before a network is used: finite weights, and the windows on which the
//! native engine must give tract's answers.

use std::path::Path;

use common::model::ModelMetadata;

use crate::ModelError;

/// The largest difference from tract, on probabilities and modality weights, with which the
/// native engine is used.
pub const PARITY_TOLERANCE: f32 = 1e-4;

/// Refuses a network whose float initializers hold a NaN or an infinity: it could only give
/// NaN probabilities.
#[expect(clippy::expect_used, reason = "`parse` refuses a model without a graph")]
pub(crate) fn check_weights_finite(
    path: &Path,
    proto: &tract_onnx::pb::ModelProto,
) -> Result<(), ModelError> {
    use tract_onnx::pb::tensor_proto::DataType;
    let graph = proto.graph.as_ref().expect("parse checked the graph");
    for tensor in graph
        .initializer
        .iter()
        .filter(|t| t.data_type == DataType::Float as i32)
    {
        let raw = tensor
            .raw_data
            .as_chunks::<4>()
            .0
            .iter()
            .map(|b| f32::from_le_bytes(*b));
        let values = raw.chain(tensor.float_data.iter().copied());
        if let Some((index, value)) = values.enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteWeight {
                path: path.to_owned(),
                name: tensor.name.clone(),
                index,
                value,
            });
        }
    }
    Ok(())
}

/// The most dimensions a tensor of a terrain model has (batch, time, channels, and one more
/// inside the attention); an axis beyond it is a corrupt or hostile file.
pub const MAX_RANK: i64 = 8;

/// Refuses a network with an axis attribute (`axis`, `axes`, `perm`) outside
/// [-[`MAX_RANK`], [`MAX_RANK`]): tract's shape inference loops up to such a value, so a
/// corrupt file could hang the load (the fuzzer found `axis = -2^62` on a LayerNormalization).
#[expect(clippy::expect_used, reason = "`parse` refuses a model without a graph")]
pub(crate) fn check_axes(path: &Path, proto: &tract_onnx::pb::ModelProto) -> Result<(), ModelError> {
    let graph = proto.graph.as_ref().expect("parse checked the graph");
    for node in &graph.node {
        for attribute in &node.attribute {
            if !matches!(attribute.name.as_str(), "axis" | "axes" | "perm") {
                continue;
            }
            let values = std::iter::once(attribute.i).chain(attribute.ints.iter().copied());
            if let Some(value) = values.into_iter().find(|v| !(-MAX_RANK..MAX_RANK).contains(v)) {
                return Err(ModelError::AxisOutOfRange {
                    path: path.to_owned(),
                    node: node.name.clone(),
                    op: node.op_type.clone(),
                    attribute: attribute.name.clone(),
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Refuses a network whose graph names an output that nothing produces (no node's output,
/// graph input or initializer): tract indexes its map of names with it and panics (found by
/// the fuzzer).
#[expect(clippy::expect_used, reason = "`parse` refuses a model without a graph")]
pub(crate) fn check_outputs_produced(
    path: &Path,
    proto: &tract_onnx::pb::ModelProto,
) -> Result<(), ModelError> {
    let graph = proto.graph.as_ref().expect("parse checked the graph");
    let produced = |name: &str| {
        graph.node.iter().any(|n| n.output.iter().any(|o| o == name))
            || graph.input.iter().any(|i| i.name == name)
            || graph.initializer.iter().any(|t| t.name == name)
    };
    match graph.output.iter().find(|o| !produced(&o.name)) {
        Some(output) => Err(ModelError::GraphMismatch {
            path: path.to_owned(),
            reason: format!(
                "the graph's output {:?} is produced by no node, input or initializer",
                output.name
            ),
        }),
        None => Ok(()),
    }
}

/// Windows for the load-time check: raw values around the training statistics (each channel
/// its mean plus up to three standard deviations of a fixed pseudo-random walk), and one window
/// of the means; at least four windows, a whole number of batches.
pub(crate) fn check_windows(metadata: &ModelMetadata, batch: usize) -> Vec<f32> {
    let (length, channels) = (metadata.window_length, metadata.channel_count());
    let count = 4usize.div_ceil(batch) * batch;
    let stats = &metadata.normalisation;
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        // SplitMix64: a fixed sequence, the same on every machine.
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let mut windows = Vec::with_capacity(count * length * channels);
    for w in 0..count {
        let mut walk = vec![0f32; channels];
        for _ in 0..length {
            for (c, z) in walk.iter_mut().enumerate() {
                if w > 0 {
                    *z = (*z * 0.9 + 0.5 * uniform()).clamp(-3.0, 3.0);
                }
                windows.push(stats.mean[c] + *z * stats.std[c]);
            }
        }
    }
    windows
}
