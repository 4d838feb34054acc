//! The CNN-RNN baseline, SPEC 4.4: convolutional residual blocks, then two bidirectional GRU
//! layers, then a linear head on the GRU's outputs averaged over time.
//!
//! The paper gives no exact layout; this one follows the description at a comparable size
//! (313,160 parameters for PUTany's shape; the comparable published model has 395,106): a
//! stem Conv1d(C -> 64, kernel 3) with BatchNorm and ReLU, two residual blocks of two
//! Conv1d(64 -> 64, kernel 3) with BatchNorm, each followed by max pooling by 2 (160 steps ->
//! 40, which keeps the recurrent part short), two BiGRU layers of 96 units per direction
//! (burn's and ONNX's "reset after" GRU), the mean over time, Linear(192 -> classes).

use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::gru::{BiGru, BiGruConfig};
use burn::nn::pool::{MaxPool1d, MaxPool1dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::haptr2::NORM_EPSILON;

pub const CONV_WIDTH: usize = 64;
pub const KERNEL: usize = 3;
pub const GRU_HIDDEN: usize = 96;
/// Residual blocks, each halving the sequence.
pub const BLOCKS: usize = 2;

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CnnRnnConfig {
    pub window_length: usize,
    pub channels: usize,
    pub classes: usize,
}

/// Conv1d (same padding) followed by BatchNorm.
#[derive(Module, Debug)]
pub struct ConvNorm {
    pub conv: Conv1d,
    pub norm: BatchNorm,
}

impl ConvNorm {
    fn new(channels_in: usize, device: &Device) -> Self {
        Self {
            conv: Conv1dConfig::new(channels_in, CONV_WIDTH, KERNEL)
                .with_padding(PaddingConfig1d::Explicit(KERNEL / 2, KERNEL / 2))
                .init(device),
            norm: BatchNormConfig::new(CONV_WIDTH)
                .with_epsilon(NORM_EPSILON)
                .init(device),
        }
    }

    /// `[batch, channels, length]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.norm.forward(self.conv.forward(x))
    }
}

#[derive(Module, Debug)]
pub struct ResidualBlock {
    pub first: ConvNorm,
    pub second: ConvNorm,
}

impl ResidualBlock {
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let y = relu(self.first.forward(x.clone()));
        relu(self.second.forward(y) + x)
    }
}

#[derive(Module, Debug)]
pub struct CnnRnn {
    pub stem: ConvNorm,
    pub blocks: Vec<ResidualBlock>,
    pub pool: MaxPool1d,
    pub recurrent: Vec<BiGru>,
    pub classifier: Linear,
}

impl CnnRnnConfig {
    pub fn init(&self, device: &Device) -> CnnRnn {
        CnnRnn {
            stem: ConvNorm::new(self.channels, device),
            blocks: (0..BLOCKS)
                .map(|_| ResidualBlock {
                    first: ConvNorm::new(CONV_WIDTH, device),
                    second: ConvNorm::new(CONV_WIDTH, device),
                })
                .collect(),
            pool: MaxPool1dConfig::new(2).with_stride(2).init(),
            recurrent: vec![
                BiGruConfig::new(CONV_WIDTH, GRU_HIDDEN, true).init(device),
                BiGruConfig::new(2 * GRU_HIDDEN, GRU_HIDDEN, true).init(device),
            ],
            classifier: LinearConfig::new(2 * GRU_HIDDEN, self.classes).init(device),
        }
    }
}

impl CnnRnn {
    /// Trainable parameters as PyTorch counts them (BatchNorm running statistics are buffers).
    pub fn parameter_count(&self) -> usize {
        let running: usize = std::iter::once(&self.stem)
            .chain(self.blocks.iter().flat_map(|b| [&b.first, &b.second]))
            .map(|c| 2 * c.norm.gamma.shape().num_elements())
            .sum();
        self.num_params() - running
    }

    /// `x`: z-scored windows `[batch, length, channels]` -> logits `[batch, classes]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let mut y = relu(self.stem.forward(x.swap_dims(1, 2)));
        for block in &self.blocks {
            y = self.pool.forward(block.forward(y));
        }
        // [batch, steps, features] for the GRUs.
        let mut y = y.swap_dims(1, 2);
        for gru in &self.recurrent {
            y = gru.forward(y, None).0;
        }
        let pooled: Tensor<2> = y.mean_dim(1).squeeze_dim(1);
        self.classifier.forward(pooled)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameter_count_for_putany() {
        let model = CnnRnnConfig {
            window_length: 160,
            channels: 6,
            classes: 8,
        }
        .init(&Device::flex());
        let conv = |cin: usize| cin * CONV_WIDTH * KERNEL + CONV_WIDTH + 2 * CONV_WIDTH;
        // Per direction and gate: input and hidden weights, both with a bias.
        let gru = |input: usize| 2 * 3 * (input * GRU_HIDDEN + GRU_HIDDEN * GRU_HIDDEN + 2 * GRU_HIDDEN);
        let expected = conv(6) + 4 * conv(64) + gru(64) + gru(192) + 192 * 8 + 8;
        assert_eq!(model.parameter_count(), expected);
        assert_eq!(expected, 313_160);
        let out = model.forward(Tensor::zeros([2, 160, 6], &Device::flex()));
        assert_eq!(out.dims(), [2, 8]);
    }
}
