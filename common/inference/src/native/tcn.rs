//! The TCN natively (SPEC 4.3): residual blocks of two dilated causal convolutions with ReLU,
//! a 1x1 convolution on the skip path where the widths differ, then an MLP over the whole
//! flattened sequence.

use pulp::{Simd, WithSimd};

use super::conv::Conv1d;
use super::kernels::{add_in_place, affine, normalise, relu_in_place, softmax_in_place};
use super::weights::Linear;

/// One residual block.
#[derive(Debug, Clone, PartialEq)]
pub struct TcnBlock {
    pub first: Conv1d,
    pub second: Conv1d,
    /// The 1x1 convolution of the skip path, where the block changes the width.
    pub skip: Option<Conv1d>,
}

/// A whole TCN for windows of `length x channels` raw values.
#[derive(Debug, Clone, PartialEq)]
pub struct TcnWeights {
    pub length: usize,
    pub channels: usize,
    pub input_mean: Vec<f32>,
    pub input_std: Vec<f32>,
    pub blocks: Vec<TcnBlock>,
    /// Over the last block's `length x width` values, rows in time-major order (the graph
    /// flattens channel-major; the rows were reordered at load so no transpose runs per call).
    pub hidden: Linear,
    pub classifier: Linear,
}

impl TcnWeights {
    /// The same network with every block's width rounded up to a multiple of `lanes`, the new
    /// channels zero throughout (zero weights and bias in, ReLU keeps them zero, zero rows
    /// out): a product whose width no vector divides would run in scalar code (TCN Large is
    /// 25 wide), and the extra zero columns cost less than that.
    pub fn widened_to(mut self, lanes: usize) -> Self {
        // A first block without a skip path adds its input, the window's channels as they
        // are, to its output: widening it would need the window widened too.
        let unskipped_input = self.blocks.first().is_some_and(|b| b.skip.is_none());
        if unskipped_input && !self.channels.is_multiple_of(lanes) {
            return self;
        }
        let mut width = self.channels;
        for block in &mut self.blocks {
            let outputs = block.second.outputs().next_multiple_of(lanes);
            block.first = block.first.widened(width, outputs);
            block.second = block.second.widened(outputs, outputs);
            block.skip = block.skip.as_ref().map(|skip| skip.widened(width, outputs));
            width = outputs;
        }
        let old = self.hidden.inputs / self.length;
        let hidden = self.hidden.outputs().next_multiple_of(lanes);
        self.hidden = self
            .hidden
            .widened(self.length * width, |r| r / old * width + r % old, hidden);
        self.classifier = self.classifier.widened(hidden, |r| r, self.classifier.outputs());
        self
    }

    /// The widest activation (input channels or a block's width).
    fn widest(&self) -> usize {
        self.blocks
            .iter()
            .map(|b| b.first.outputs())
            .fold(self.channels, usize::max)
    }
}

/// The intermediate values of one window, allocated at load.
#[derive(Debug, Clone)]
pub struct TcnScratch {
    /// `length x width` each: the block's input, the inner activation, the block's output, and
    /// the skip path's projection.
    x: Vec<f32>,
    inner: Vec<f32>,
    y: Vec<f32>,
    skip: Vec<f32>,
    columns: Vec<f32>,
    hidden: Vec<f32>,
}

impl TcnScratch {
    pub fn new(w: &TcnWeights) -> Self {
        let values = w.length * w.widest();
        let columns = w
            .blocks
            .iter()
            .flat_map(|b| [&b.first, &b.second])
            .map(|c| c.columns_len(w.length))
            .max()
            .unwrap_or(0);
        Self {
            x: vec![0.0; values],
            inner: vec![0.0; values],
            y: vec![0.0; values],
            skip: vec![0.0; values],
            columns: vec![0.0; columns],
            hidden: vec![0.0; w.hidden.outputs()],
        }
    }
}

/// One window through the TCN: `window` raw `L x C` to `probabilities`.
pub struct TcnForward<'a> {
    pub weights: &'a TcnWeights,
    pub scratch: &'a mut TcnScratch,
    pub window: &'a [f32],
    pub probabilities: &'a mut [f32],
}

impl WithSimd for TcnForward<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let TcnForward {
            weights: w,
            scratch: t,
            window,
            probabilities,
        } = self;
        let l = w.length;
        let mut width = w.channels;
        normalise(window, &w.input_mean, &w.input_std, &mut t.x[..l * width]);
        for block in &w.blocks {
            let outputs = block.first.outputs();
            let (x, inner, y) = (
                &t.x[..l * width],
                &mut t.inner[..l * outputs],
                &mut t.y[..l * outputs],
            );
            block.first.apply(s, x, &mut t.columns, inner);
            relu_in_place(s, inner);
            block.second.apply(s, inner, &mut t.columns, y);
            relu_in_place(s, y);
            match &block.skip {
                Some(skip) => {
                    let projected = &mut t.skip[..l * outputs];
                    skip.apply(s, x, &mut t.columns, projected);
                    add_in_place(s, y, projected);
                }
                None => add_in_place(s, y, x),
            }
            relu_in_place(s, y);
            std::mem::swap(&mut t.x, &mut t.y);
            width = outputs;
        }
        affine(s, &t.x[..l * width], &w.hidden, &mut t.hidden);
        relu_in_place(s, &mut t.hidden);
        affine(s, &t.hidden, &w.classifier, probabilities);
        softmax_in_place(probabilities);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: usize) -> Vec<f32> {
        (0..n).map(|i| ((i * 7 + seed) % 13) as f32 / 6.0 - 1.0).collect()
    }

    fn conv(outputs: usize, inputs: usize, kernel: usize, seed: usize) -> Conv1d {
        let pads = [kernel - 1, 0];
        Conv1d::from_onnx(
            [outputs, inputs, kernel],
            &values(outputs * inputs * kernel, seed),
            values(outputs, seed + 1),
            1,
            pads,
        )
    }

    /// Three channels, a block widening them to 5 (with its skip path), a block keeping 5,
    /// an MLP of 6 over 4 steps, 3 classes.
    fn tcn() -> TcnWeights {
        let (length, channels) = (4, 3);
        let linear = |inputs: usize, outputs: usize, seed: usize| Linear {
            inputs,
            weight: values(inputs * outputs, seed),
            bias: values(outputs, seed + 2),
        };
        TcnWeights {
            length,
            channels,
            input_mean: vec![0.5; channels],
            input_std: vec![2.0; channels],
            blocks: vec![
                TcnBlock {
                    first: conv(5, 3, 2, 1),
                    second: conv(5, 5, 2, 2),
                    skip: Some(conv(5, 3, 1, 3)),
                },
                TcnBlock {
                    first: conv(5, 5, 2, 4),
                    second: conv(5, 5, 2, 5),
                    skip: None,
                },
            ],
            hidden: linear(length * 5, 6, 6),
            classifier: linear(6, 3, 7),
        }
    }

    fn run(weights: &TcnWeights, window: &[f32]) -> Vec<f32> {
        let mut probabilities = vec![0f32; 3];
        TcnForward {
            weights,
            scratch: &mut TcnScratch::new(weights),
            window,
            probabilities: &mut probabilities,
        }
        .with_simd(pulp::Scalar::new());
        probabilities
    }

    #[test]
    fn a_widened_tcn_gives_the_same_probabilities() {
        let (narrow, window) = (tcn(), values(4 * 3, 9));
        let wide = tcn().widened_to(8);
        assert_eq!(wide.widest(), 8);
        assert_eq!((wide.hidden.inputs, wide.hidden.outputs()), (4 * 8, 8));
        let (want, got) = (run(&narrow, &window), run(&wide, &window));
        for (w, g) in want.iter().zip(&got) {
            assert!((w - g).abs() <= 1e-6, "{want:?} against {got:?}");
        }
        assert!((want.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn a_first_block_that_adds_the_window_itself_stays_as_it_is() {
        let mut unskipped = tcn();
        unskipped.blocks[0] = TcnBlock {
            first: conv(3, 3, 2, 1),
            second: conv(3, 3, 2, 2),
            skip: None,
        };
        unskipped.blocks[1] = TcnBlock {
            first: conv(3, 3, 2, 4),
            second: conv(3, 3, 2, 5),
            skip: None,
        };
        unskipped.hidden = Linear {
            inputs: 4 * 3,
            weight: values(4 * 3 * 6, 6),
            bias: values(6, 8),
        };
        assert_eq!(unskipped.clone().widened_to(8), unskipped);
    }
}
