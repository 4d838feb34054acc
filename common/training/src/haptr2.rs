//! HAPTR2 (Bednarek et al., 2022; the authors' `HAPTR_ModAtt`) in burn, exactly as SPEC 4.1:
//! the Modality Attention Layer, a sinusoidal-position transformer encoder, feature-wise average
//! pooling and a BatchNorm head. Its predecessor HAPTR (v1, SPEC 4.2) is the same encoder with a
//! learned positional embedding and a head of Dropout(0.2) and Linear, no BatchNorm and no MAL:
//! one struct serves both, [`HaptrVersion`] says which.

use std::ops::Range;

use burn::module::Param;
use burn::nn::activation::Activation;
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig};
use burn::nn::{
    BatchNorm, BatchNormConfig, Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig,
};
use burn::prelude::*;
use burn::tensor::activation::softmax;

use crate::dropout::dropout;
use crate::fused_attention::fused_attention;
use crate::fused_gelu::gelu;

/// Width of the signal encoder and transformer in every variant.
pub const MODEL_WIDTH: usize = 16;
/// Width of the transformer's feed-forward layer in every variant.
pub const FEED_FORWARD: usize = 128;
/// Dropout of the transformer, the head and the MAL.
pub const DROPOUT: f64 = 0.1;
/// Epsilon of every LayerNorm and BatchNorm (PyTorch's default).
pub const NORM_EPSILON: f64 = 1e-5;

/// The three sizes of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    Light,
    Base,
    Large,
}

impl Variant {
    /// (encoder layers, attention heads).
    pub fn layers_and_heads(self) -> (usize, usize) {
        match self {
            Variant::Light => (2, 4),
            Variant::Base => (4, 8),
            Variant::Large => (8, 8),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Variant::Light => "light",
            Variant::Base => "base",
            Variant::Large => "large",
        }
    }

    pub fn from_name(name: &str) -> Option<Variant> {
        [Variant::Light, Variant::Base, Variant::Large]
            .into_iter()
            .find(|v| v.name() == name)
    }
}

/// HAPTR (2021) or HAPTR2 (2022).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HaptrVersion {
    V1,
    V2,
}

impl HaptrVersion {
    /// The architecture name in a model file's metadata.
    pub fn model_name(self) -> &'static str {
        match self {
            HaptrVersion::V1 => "haptr",
            HaptrVersion::V2 => "haptr2",
        }
    }
}

/// Dropout before HAPTR v1's classifier.
pub const V1_HEAD_DROPOUT: f64 = 0.2;

/// The shape of the data and the choices that make one HAPTR2 (or HAPTR).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Haptr2Config {
    pub version: HaptrVersion,
    pub variant: Variant,
    /// With the Modality Attention Layer (the paper's default) or without (its ablation).
    pub modality_attention: bool,
    pub window_length: usize,
    pub channels: usize,
    /// Channel ranges of the modalities, which the MAL attends over.
    pub modalities: Vec<Range<usize>>,
    pub classes: usize,
}

impl Haptr2Config {
    /// The model for a data set's windows, classes and modalities.
    pub fn for_data(variant: Variant, modality_attention: bool, info: &common::dataset::DatasetInfo) -> Self {
        Self {
            version: HaptrVersion::V2,
            variant,
            modality_attention,
            window_length: info.window_length,
            channels: info.channel_count(),
            modalities: info.modalities.iter().map(|m| m.channels.clone()).collect(),
            classes: info.class_count(),
        }
    }

    /// The architecture a model file declares, to build it again (for benchmarks).
    pub fn from_metadata(meta: &common::model::ModelMetadata) -> Result<Self, String> {
        let version = [HaptrVersion::V1, HaptrVersion::V2]
            .into_iter()
            .find(|v| v.model_name() == meta.model);
        let (version, variant) = version
            .zip(Variant::from_name(&meta.variant))
            .ok_or_else(|| format!("not a HAPTR model: {} {}", meta.model, meta.variant))?;
        Ok(Self {
            version,
            variant,
            modality_attention: meta.modality_attention,
            window_length: meta.window_length,
            channels: meta.channel_count(),
            modalities: meta.modalities.iter().map(|m| m.channels.clone()).collect(),
            classes: meta.class_count(),
        })
    }

    pub fn init(&self, device: &Device) -> Haptr2 {
        let (layers, heads) = self.variant.layers_and_heads();
        let v2 = self.version == HaptrVersion::V2;
        let modality_attention = self.modality_attention && v2;
        let attention = modality_attention.then(|| ModalityAttention::new(self, device));
        let attended = if modality_attention {
            self.modalities.len()
        } else {
            0
        };
        let positions = if v2 {
            Positions::Sinusoidal(Tensor::from_data(
                TensorData::new(
                    sinusoidal_positions(self.window_length, MODEL_WIDTH),
                    [1, self.window_length, MODEL_WIDTH],
                ),
                device,
            ))
        } else {
            // PyTorch's nn.Parameter(torch.randn(...)) for a learned embedding.
            Positions::Learned(Param::from_tensor(Tensor::random(
                [1, self.window_length, MODEL_WIDTH],
                burn::tensor::Distribution::Normal(0.0, 1.0),
                device,
            )))
        };
        Haptr2 {
            attention,
            embedding: LinearConfig::new(self.channels + attended, MODEL_WIDTH).init(device),
            embedding_norm: LayerNormConfig::new(MODEL_WIDTH)
                .with_epsilon(NORM_EPSILON)
                .init(device),
            positions,
            encoder: TransformerEncoderConfig::new(MODEL_WIDTH, FEED_FORWARD, heads, layers)
                .with_dropout(DROPOUT)
                .with_layer_norm_eps(NORM_EPSILON)
                .init(device),
            final_norm: LayerNormConfig::new(MODEL_WIDTH)
                .with_epsilon(NORM_EPSILON)
                .init(device),
            head_norm: v2.then(|| {
                BatchNormConfig::new(self.window_length)
                    .with_epsilon(NORM_EPSILON)
                    .init(device)
            }),
            head_dropout: DropoutConfig::new(if v2 { DROPOUT } else { V1_HEAD_DROPOUT }).init(),
            classifier: LinearConfig::new(self.window_length, self.classes).init(device),
        }
    }
}

/// The fixed sinusoidal positional encoding, row-major `length x width`: even features
/// `sin(pos f)`, odd features `cos(pos f)`, `f = exp(-ln(10000) 2i / width)` for the pair `i`.
pub fn sinusoidal_positions(length: usize, width: usize) -> Vec<f32> {
    let mut table = vec![0f32; length * width];
    for pos in 0..length {
        for pair in 0..width.div_ceil(2) {
            let frequency = (-(10000f64.ln()) * (2 * pair) as f64 / width as f64).exp();
            let angle = pos as f64 * frequency;
            table[pos * width + 2 * pair] = angle.sin() as f32;
            if 2 * pair + 1 < width {
                table[pos * width + 2 * pair + 1] = angle.cos() as f32;
            }
        }
    }
    table
}

/// The Modality Attention Layer: every time step asks which modality to trust.
///
/// Each modality is squeezed to one value per time step (a kernel-1 convolution over its
/// channels, BatchNorm, GELU, dropout). Then one-head attention: every time step is a query
/// (its M values, projected M -> M), every modality a key and a value (its whole series,
/// projected L -> M), softmax over the M modalities with scale 1/sqrt(M), output projection
/// M -> M. This is PyTorch's `MultiheadAttention(M, 1, kdim=L, vdim=L)`, which burn's attention
/// cannot express (its key width must equal the model width), so it is written out here.
#[derive(Module, Debug)]
pub struct ModalityAttention {
    /// Kernel-1 Conv1d per modality (`d_m -> 1`), as a Linear over the modality's channels.
    pub squeeze: Vec<Linear>,
    /// BatchNorm1d(1) per modality.
    pub squeeze_norm: Vec<BatchNorm>,
    pub dropout: Dropout,
    pub query: Linear,
    pub key: Linear,
    pub value: Linear,
    pub output: Linear,
    /// First channel and width of each modality.
    pub modality_start: Vec<usize>,
    pub modality_width: Vec<usize>,
}

impl ModalityAttention {
    fn new(config: &Haptr2Config, device: &Device) -> Self {
        let m = config.modalities.len();
        Self {
            squeeze: config
                .modalities
                .iter()
                .map(|r| LinearConfig::new(r.len(), 1).init(device))
                .collect(),
            squeeze_norm: config
                .modalities
                .iter()
                .map(|_| BatchNormConfig::new(1).with_epsilon(NORM_EPSILON).init(device))
                .collect(),
            dropout: DropoutConfig::new(DROPOUT).init(),
            query: LinearConfig::new(m, m).init(device),
            key: LinearConfig::new(config.window_length, m).init(device),
            value: LinearConfig::new(config.window_length, m).init(device),
            output: LinearConfig::new(m, m).init(device),
            modality_start: config.modalities.iter().map(|r| r.start).collect(),
            modality_width: config.modalities.iter().map(|r| r.len()).collect(),
        }
    }

    /// `x`: `[batch, length, channels]` -> (attended values, attention weights), both
    /// `[batch, length, modalities]`.
    pub fn forward(&self, x: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let series: Vec<Tensor<3>> = self
            .squeeze
            .iter()
            .zip(&self.squeeze_norm)
            .zip(self.modality_start.iter().zip(&self.modality_width))
            .map(|((squeeze, norm), (&start, &width))| {
                let one = squeeze.forward(x.clone().narrow(2, start, width)).swap_dims(1, 2);
                dropout(gelu(norm.forward(one)), &self.dropout)
            })
            .collect();
        // [batch, modalities, length]
        let series = Tensor::cat(series, 1);
        let m = self.modality_start.len();
        let query = self.query.forward(series.clone().swap_dims(1, 2));
        let key = self.key.forward(series.clone());
        let value = self.value.forward(series);
        let scores = query.matmul(key.swap_dims(1, 2)).div_scalar((m as f64).sqrt());
        let weights = softmax(scores, 2);
        let attended = self.output.forward(weights.clone().matmul(value));
        (attended, weights)
    }
}

/// The positional encoding added after the signal encoder, `[1, length, width]`.
#[derive(Module, Debug)]
pub enum Positions {
    /// HAPTR2's fixed sinusoids (a constant, not a parameter).
    Sinusoidal(Tensor<3>),
    /// HAPTR's learned embedding.
    Learned(Param<Tensor<3>>),
}

impl Positions {
    pub fn value(&self) -> Tensor<3> {
        match self {
            Positions::Sinusoidal(table) => table.clone(),
            Positions::Learned(table) => table.val(),
        }
    }
}

/// HAPTR2 or HAPTR; see the module documentation.
#[derive(Module, Debug)]
pub struct Haptr2 {
    pub attention: Option<ModalityAttention>,
    pub embedding: Linear,
    pub embedding_norm: LayerNorm,
    pub positions: Positions,
    pub encoder: TransformerEncoder,
    pub final_norm: LayerNorm,
    /// HAPTR2 only.
    pub head_norm: Option<BatchNorm>,
    pub head_dropout: Dropout,
    pub classifier: Linear,
}

/// What one forward pass gives.
#[derive(Debug)]
pub struct Haptr2Output {
    /// `[batch, classes]`
    pub logits: Tensor<2>,
    /// The MAL's weights, `[batch, length, modalities]`, when the model has one.
    pub modality_weights: Option<Tensor<3>>,
}

impl Haptr2 {
    /// Trainable parameters, counted as PyTorch and the paper count them: burn's `num_params`
    /// also counts the BatchNorm running mean and variance, which PyTorch keeps as buffers.
    pub fn parameter_count(&self) -> usize {
        let running = |norm: &BatchNorm| 2 * norm.gamma.shape().num_elements();
        let mal_running: usize = self
            .attention
            .iter()
            .flat_map(|a| &a.squeeze_norm)
            .map(running)
            .sum();
        self.num_params() - self.head_norm.as_ref().map_or(0, running) - mal_running
    }

    /// `x`: z-scored windows `[batch, length, channels]`.
    pub fn forward(&self, x: Tensor<3>) -> Haptr2Output {
        let (input, modality_weights) = match &self.attention {
            Some(attention) => {
                let (attended, weights) = attention.forward(x.clone());
                (Tensor::cat(vec![x, attended], 2), Some(weights))
            }
            None => (x, None),
        };
        let encoded = self.embedding_norm.forward(self.embedding.forward(input)) + self.positions.value();
        let encoded = self.final_norm.forward(encode(&self.encoder, encoded));
        // Feature-wise average pooling: one value per time step.
        let pooled: Tensor<2> = encoded.mean_dim(2).squeeze_dim(2);
        let pooled = match &self.head_norm {
            Some(norm) => norm.forward(pooled),
            None => pooled,
        };
        let logits = self.classifier.forward(dropout(pooled, &self.head_dropout));
        Haptr2Output {
            logits,
            modality_weights,
        }
    }
}

/// burn's post-norm `TransformerEncoder::forward`, layer for layer on its own weights, with
/// the self-attention core (scores, softmax, dropout on the weights, values) as one fused
/// operation and the other dropouts drawn by hash ([`crate::dropout`]): those were most of a
/// training step (profiled: the weights' dropout mask alone a third), and the GELU in vectors
/// ([`crate::fused_gelu`]); the weights, checkpoints and ONNX export stay burn's.
fn encode(encoder: &TransformerEncoder, mut x: Tensor<3>) -> Tensor<3> {
    for layer in &encoder.layers {
        debug_assert!(!layer.norm_first, "HAPTR's encoder is post-norm");
        let mha = &layer.mha;
        let context = fused_attention(
            mha.query.forward(x.clone()),
            mha.key.forward(x.clone()),
            mha.value.forward(x.clone()),
            mha.n_heads,
            &mha.dropout,
        );
        let attended = mha.output.forward(context);
        x = layer.norm_1.forward(x + dropout(attended, &layer.dropout));
        let pwff = &layer.pwff;
        debug_assert!(
            matches!(pwff.activation, Activation::Gelu(_)),
            "HAPTR's feed-forward is GELU"
        );
        let inner = gelu(pwff.linear_inner.forward(x.clone()));
        let fed = pwff.linear_outer.forward(dropout(inner, &pwff.dropout));
        x = layer.norm_2.forward(x + dropout(fed, &layer.dropout));
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(
        variant: Variant,
        mal: bool,
        channels: usize,
        length: usize,
        modalities: Vec<Range<usize>>,
        classes: usize,
    ) -> usize {
        Haptr2Config {
            version: HaptrVersion::V2,
            variant,
            modality_attention: mal,
            window_length: length,
            channels,
            modalities,
            classes,
        }
        .init(&Device::flex())
        .parameter_count()
    }

    #[test]
    fn the_encoder_with_fused_attention_equals_burns() {
        use burn::nn::transformer::TransformerEncoderInput;
        let device = Device::flex();
        device.seed(1);
        let encoder = TransformerEncoderConfig::new(MODEL_WIDTH, FEED_FORWARD, 4, 2)
            .with_dropout(DROPOUT)
            .with_layer_norm_eps(NORM_EPSILON)
            .init(&device);
        let x = Tensor::<3>::random(
            [3, 20, MODEL_WIDTH],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let ours = encode(&encoder, x.clone());
        let burns = encoder.forward(TransformerEncoderInput::new(x));
        ours.into_data()
            .assert_approx_eq::<f32>(&burns.into_data(), burn::tensor::Tolerance::absolute(1e-5));
    }

    #[test]
    fn parameter_counts_match_the_paper() {
        let putany = || vec![0..3, 3..6];
        for (variant, with, without) in [
            (Variant::Light, 13_268, 12_568),
            (Variant::Base, 24_052, 23_352),
            (Variant::Large, 45_620, 44_920),
        ] {
            assert_eq!(
                count(variant, true, 6, 160, putany(), 8),
                with,
                "{variant:?} with MAL"
            );
            assert_eq!(
                count(variant, false, 6, 160, putany(), 8),
                without,
                "{variant:?} without MAL"
            );
        }
        // QCAT: 22 channels (12 forces, 10 IMU), 662 samples, 6 classes.
        assert_eq!(
            count(Variant::Light, true, 22, 662, vec![0..12, 12..22], 6),
            19_242
        );
    }

    #[test]
    fn haptr_v1_has_a_learned_embedding_and_no_batch_norm() {
        let config = Haptr2Config {
            version: HaptrVersion::V1,
            variant: Variant::Light,
            modality_attention: false,
            window_length: 160,
            channels: 6,
            modalities: vec![0..3, 3..6],
            classes: 8,
        };
        // HAPTR2 Light without MAL (12,568), less the head's BatchNorm (2 x 160), plus the
        // learned embedding (160 x 16).
        assert_eq!(
            config.init(&Device::flex()).parameter_count(),
            12_568 - 320 + 2_560
        );
    }

    #[test]
    fn positional_encoding_follows_the_formula() {
        let table = sinusoidal_positions(3, 16);
        assert_eq!(table[0], 0.0);
        assert_eq!(table[1], 1.0);
        // pos 2, pair 1: f = exp(-ln(10000) * 2 / 16).
        let f = (-(10000f64.ln()) * 2.0 / 16.0).exp();
        assert!((table[2 * 16 + 2] - (2.0 * f).sin() as f32).abs() < 1e-7);
        assert!((table[2 * 16 + 3] - (2.0 * f).cos() as f32).abs() < 1e-7);
    }

    #[test]
    fn forward_shapes() {
        let device = Device::flex();
        let model = Haptr2Config {
            version: HaptrVersion::V2,
            variant: Variant::Light,
            modality_attention: true,
            window_length: 160,
            channels: 6,
            modalities: vec![0..3, 3..6],
            classes: 8,
        }
        .init(&device);
        let out = model.valid().forward(Tensor::zeros([3, 160, 6], &device));
        assert_eq!(out.logits.dims(), [3, 8]);
        let weights = out.modality_weights.unwrap();
        assert_eq!(weights.dims(), [3, 160, 2]);
        // Softmax over the modalities: every time step's weights sum to 1.
        let sums: Vec<f32> = weights.sum_dim(2).into_data().try_to_vec().unwrap();
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-5));
    }
}
