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
