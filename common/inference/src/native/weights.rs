//! The parameters of a HAPTR2 or HAPTR network, as the native forward pass uses them: every
//! shape known, eval-mode BatchNorms already folded into a scale and a shift (as in the ONNX
//! graph), the attention scale folded into the query projection.

/// `y = x W + b` with `W` row-major `inputs x outputs`.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    pub inputs: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Linear {
    pub fn outputs(&self) -> usize {
        self.bias.len()
    }

    /// The same product on wider vectors: `inputs` rows, row `row_of(r)` holding row `r`, and
    /// `outputs` columns, the new rows and columns zero (so are the new outputs, and the new
    /// inputs weigh nothing).
    pub fn widened(&self, inputs: usize, row_of: impl Fn(usize) -> usize, outputs: usize) -> Linear {
        let old = self.outputs();
        let mut weight = vec![0f32; inputs * outputs];
        for (r, row) in self.weight.chunks_exact(old).enumerate() {
            let to = row_of(r) * outputs;
            weight[to..to + old].copy_from_slice(row);
        }
        let mut bias = self.bias.clone();
        bias.resize(outputs, 0.0);
        Linear { inputs, weight, bias }
    }
}

/// A LayerNorm over the last axis.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerNorm {
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
    pub epsilon: f32,
}

/// An eval-mode BatchNorm, folded: `x * scale + shift` per feature.
#[derive(Debug, Clone, PartialEq)]
pub struct FoldedBatchNorm {
    pub scale: Vec<f32>,
    pub shift: Vec<f32>,
}

/// One modality's squeeze to a single series: its channels `start..start + width` through a
/// Linear to one value, a folded BatchNorm and GELU.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalitySqueeze {
    pub start: usize,
    pub width: usize,
    pub linear: Linear,
    pub norm: FoldedBatchNorm,
}

/// The Modality Attention Layer: every time step's `M` squeezed values query every modality's
/// whole series.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalityAttention {
    pub squeeze: Vec<ModalitySqueeze>,
    /// `M -> M`, over each time step.
    pub query: Linear,
    /// `L -> M`, over each modality's series.
    pub key: Linear,
    pub value: Linear,
    pub output: Linear,
    /// The scores are divided by this (sqrt M).
    pub scale: f32,
}

/// A post-norm transformer encoder layer.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderLayer {
    pub heads: usize,
    /// Query, key and value projections side by side (`D -> 3 D`, head-major within each),
    /// the query's columns already divided by sqrt(d_k).
    pub qkv: Linear,
    pub output: Linear,
    pub norm_1: LayerNorm,
    pub inner: Linear,
    pub outer: Linear,
    pub norm_2: LayerNorm,
}

/// A whole HAPTR2 (or HAPTR v1) network for windows of `length x channels` raw values.
#[derive(Debug, Clone, PartialEq)]
pub struct HaptrWeights {
    pub length: usize,
    pub channels: usize,
    pub input_mean: Vec<f32>,
    pub input_std: Vec<f32>,
    pub attention: Option<ModalityAttention>,
    pub embedding: Linear,
    pub embedding_norm: LayerNorm,
    /// `length x width`, added after the embedding's LayerNorm.
    pub positions: Vec<f32>,
    pub layers: Vec<EncoderLayer>,
    pub final_norm: LayerNorm,
    /// HAPTR2's BatchNorm over the pooled time steps (HAPTR v1 has none).
    pub head_norm: Option<FoldedBatchNorm>,
    pub classifier: Linear,
}

impl HaptrWeights {
    /// The encoder's width (16 in every published variant).
    pub fn width(&self) -> usize {
        self.embedding.outputs()
    }

    pub fn modalities(&self) -> usize {
        self.attention.as_ref().map_or(0, |a| a.squeeze.len())
    }

    pub fn feed_forward(&self) -> usize {
        self.layers.first().map_or(0, |l| l.inner.outputs())
    }
}
