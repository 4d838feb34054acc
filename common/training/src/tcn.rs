//! The temporal convolutional network baseline (Bai et al., 2018; the `TemporalConvNet` the
//! HAPTR2 authors compared against), SPEC 4.3: residual blocks of two dilated causal
//! convolutions (kernel 2, dilation 2^level, weight normalisation, ReLU, dropout), a 1x1
//! convolution on the skip path where the widths differ, then flatten -> Linear -> ReLU ->
//! Dropout -> Linear.
//!
//! burn has no weight normalisation, so [`WeightNormConv1d`] keeps PyTorch's parametrisation
//! (`w = g v / |v|`, the norm over each output channel's inputs and taps) and convolves with the
//! weight it computes; the parameter count is PyTorch's (`v`, `g` and the bias).

use burn::module::Param;
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use burn::tensor::module::conv1d;
use burn::tensor::ops::ConvOptions;

use crate::dropout::dropout;

/// Kernel width of every convolution.
pub const KERNEL: usize = 2;
pub const DROPOUT: f64 = 0.2;

/// The three sizes (levels, channels per level, width of the MLP head).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TcnSize {
    pub levels: usize,
    pub channels: usize,
    pub mlp: usize,
}

impl TcnSize {
    pub fn of(variant: crate::haptr2::Variant) -> Self {
        use crate::haptr2::Variant::*;
        let (levels, channels, mlp) = match variant {
            Light => (4, 8, 128),
            Base => (8, 16, 256),
            Large => (16, 25, 256),
        };
        Self {
            levels,
            channels,
            mlp,
        }
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TcnConfig {
    pub variant: crate::haptr2::Variant,
    pub window_length: usize,
    pub channels: usize,
    pub classes: usize,
}

/// A causal, dilated, weight-normalised Conv1d.
#[derive(Module, Debug)]
pub struct WeightNormConv1d {
    /// Direction `[out, in, kernel]`.
    pub v: Param<Tensor<3>>,
    /// Length per output channel.
    pub g: Param<Tensor<1>>,
    pub bias: Param<Tensor<1>>,
    pub dilation: usize,
}

impl WeightNormConv1d {
    fn new(channels_in: usize, channels_out: usize, kernel: usize, dilation: usize, device: &Device) -> Self {
        // PyTorch's Conv1d default: uniform in +-1/sqrt(fan_in) for weights and bias; then
        // weight_norm sets g = |v|.
        let bound = 1.0 / ((channels_in * kernel) as f64).sqrt();
        let v = Tensor::<3>::random(
            [channels_out, channels_in, kernel],
            burn::tensor::Distribution::Uniform(-bound, bound),
            device,
        );
        let g = v
            .clone()
            .powi_scalar(2)
            .sum_dim(2)
            .sum_dim(1)
            .sqrt()
            .reshape([channels_out]);
        let bias = Tensor::<1>::random(
            [channels_out],
            burn::tensor::Distribution::Uniform(-bound, bound),
            device,
        );
        Self {
            v: Param::from_tensor(v),
            g: Param::from_tensor(g),
            bias: Param::from_tensor(bias),
            dilation,
        }
    }

    /// The convolution weight `g v / |v|`.
    pub fn weight(&self) -> Tensor<3> {
        let v = self.v.val();
        let [out, _, _] = v.dims();
        let norm = v.clone().powi_scalar(2).sum_dim(2).sum_dim(1).sqrt();
        v * (self.g.val().reshape([out, 1, 1]) / norm)
    }

    /// Left padding that keeps the output as long as the input and every output causal.
    pub fn causal_padding(&self) -> usize {
        (self.v.dims()[2] - 1) * self.dilation
    }

    /// `x`: `[batch, channels, length]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        conv1d(
            x,
            self.weight(),
            Some(self.bias.val()),
            ConvOptions::new_with_padding([1], [(self.causal_padding(), 0)], [self.dilation], 1),
        )
    }
}

/// A plain 1x1 convolution on the skip path, as a Linear over channels.
#[derive(Module, Debug)]
pub struct TemporalBlock {
    pub first: WeightNormConv1d,
    pub second: WeightNormConv1d,
    pub dropout: Dropout,
    /// `[in] -> [out]` per time step where the widths differ.
    pub downsample: Option<Linear>,
}

impl TemporalBlock {
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let y = dropout(relu(self.first.forward(x.clone())), &self.dropout);
        let y = dropout(relu(self.second.forward(y)), &self.dropout);
        let skip = match &self.downsample {
            Some(linear) => linear.forward(x.swap_dims(1, 2)).swap_dims(1, 2),
            None => x,
        };
        relu(y + skip)
    }
}

#[derive(Module, Debug)]
pub struct Tcn {
    pub blocks: Vec<TemporalBlock>,
    pub hidden: Linear,
    pub dropout: Dropout,
    pub classifier: Linear,
}

impl TcnConfig {
    pub fn init(&self, device: &Device) -> Tcn {
        let size = TcnSize::of(self.variant);
        let blocks = (0..size.levels)
            .map(|level| {
                let width_in = if level == 0 { self.channels } else { size.channels };
                let dilation = 1 << level;
                TemporalBlock {
                    first: WeightNormConv1d::new(width_in, size.channels, KERNEL, dilation, device),
                    second: WeightNormConv1d::new(size.channels, size.channels, KERNEL, dilation, device),
                    dropout: DropoutConfig::new(DROPOUT).init(),
                    downsample: (width_in != size.channels)
                        .then(|| LinearConfig::new(width_in, size.channels).init(device)),
                }
            })
            .collect();
        Tcn {
            blocks,
            hidden: LinearConfig::new(size.channels * self.window_length, size.mlp).init(device),
            dropout: DropoutConfig::new(DROPOUT).init(),
            classifier: LinearConfig::new(size.mlp, self.classes).init(device),
        }
    }
}

impl Tcn {
    /// `x`: z-scored windows `[batch, length, channels]` -> logits `[batch, classes]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let mut y = x.swap_dims(1, 2);
        for block in &self.blocks {
            y = block.forward(y);
        }
        // Flattened channel-major, as PyTorch flattens `[batch, channels, length]`.
        let [batch, channels, length] = y.dims();
        let flat = y.reshape([batch, channels * length]);
        self.classifier
            .forward(dropout(relu(self.hidden.forward(flat)), &self.dropout))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::haptr2::Variant;

    #[test]
    fn parameter_count_of_the_light_tcn() {
        let model = TcnConfig {
            variant: Variant::Light,
            window_length: 160,
            channels: 6,
            classes: 8,
        }
        .init(&Device::flex());
        // Block 0: two weight-normed convs (v + g + bias) 6->8 and 8->8, a 1x1 skip 6->8;
        // blocks 1-3: two 8->8 convs; head 1280 -> 128 -> 8.
        let block0 = (8 * 6 * 2 + 8 + 8) + (8 * 8 * 2 + 8 + 8) + (6 * 8 + 8);
        let block = 2 * (8 * 8 * 2 + 8 + 8);
        let head = (8 * 160 * 128 + 128) + (128 * 8 + 8);
        assert_eq!(model.num_params(), block0 + 3 * block + head);
    }

    #[test]
    fn convolutions_are_causal() {
        let device = Device::flex();
        let model = TcnConfig {
            variant: Variant::Light,
            window_length: 32,
            channels: 2,
            classes: 3,
        }
        .init(&device);
        // Changing the last time step must not change any earlier output of the blocks.
        let x = Tensor::<3>::random([1, 32, 2], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let mut changed: Vec<f32> = x.clone().into_data().try_to_vec().unwrap();
        changed[31 * 2] += 5.0;
        let changed = Tensor::<3>::from_data(TensorData::new(changed, [1, 32, 2]), &device);
        let through = |x: Tensor<3>| {
            let mut y = x.swap_dims(1, 2);
            for block in &model.blocks {
                y = block.forward(y);
            }
            y.slice([0..1, 0..8, 0..31])
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        assert_eq!(through(x), through(changed));
    }
}
