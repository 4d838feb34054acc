//! The CNN-RNN natively (SPEC 4.4): a stem convolution, residual blocks of two same-padded
//! convolutions (BatchNorm folded in by the exporter) each followed by max pooling by 2, two
//! bidirectional GRU layers, the mean over time and a linear head.

use pulp::{Simd, WithSimd};

use super::conv::Conv1d;
use super::gru::{BidirectionalGru, GruScratch};
use super::kernels::{add_in_place, affine, normalise, relu_in_place, softmax_in_place};
use super::weights::Linear;

/// A residual block: `relu(second(relu(first(x))) + x)`, then max pooling by 2.
#[derive(Debug, Clone, PartialEq)]
pub struct CnnRnnBlock {
    pub first: Conv1d,
    pub second: Conv1d,
}

/// A whole CNN-RNN for windows of `length x channels` raw values.
#[derive(Debug, Clone, PartialEq)]
pub struct CnnRnnWeights {
    pub length: usize,
    pub channels: usize,
    pub input_mean: Vec<f32>,
    pub input_std: Vec<f32>,
    pub stem: Conv1d,
    pub blocks: Vec<CnnRnnBlock>,
    pub recurrent: Vec<BidirectionalGru>,
    pub classifier: Linear,
}

impl CnnRnnWeights {
    /// Steps left for the recurrent layers (each block halves them, rounding down).
    pub fn steps(&self) -> usize {
        self.blocks.iter().fold(self.length, |l, _| l / 2)
    }

    fn width(&self) -> usize {
        self.stem.outputs()
    }

    fn widest_recurrent(&self) -> usize {
        self.recurrent.iter().map(|g| 2 * g.hidden).max().unwrap_or(0)
    }
}

/// The intermediate values of one window, allocated at load.
#[derive(Debug, Clone)]
pub struct CnnRnnScratch {
    z: Vec<f32>,
    /// `length x width` each: a block's input, its inner activation and its output.
    x: Vec<f32>,
    inner: Vec<f32>,
    y: Vec<f32>,
    columns: Vec<f32>,
    /// `steps x 2H`, the GRU layers' outputs in turn.
    sequence: Vec<f32>,
    next_sequence: Vec<f32>,
    gru: GruScratch,
    pooled: Vec<f32>,
}

impl CnnRnnScratch {
    pub fn new(w: &CnnRnnWeights) -> Self {
        let values = w.length * w.width();
        let columns = std::iter::once(&w.stem)
            .chain(w.blocks.iter().flat_map(|b| [&b.first, &b.second]))
            .map(|c| c.columns_len(w.length))
            .max()
            .unwrap_or(0);
        let steps = w.steps();
        let sequence = steps * w.widest_recurrent().max(w.width());
        let hidden = w.recurrent.iter().map(|g| g.hidden).max().unwrap_or(0);
        Self {
            z: vec![0.0; w.length * w.channels],
            x: vec![0.0; values],
            inner: vec![0.0; values],
            y: vec![0.0; values],
            columns: vec![0.0; columns],
            sequence: vec![0.0; sequence],
            next_sequence: vec![0.0; sequence],
            gru: GruScratch::new(steps, hidden),
            pooled: vec![0.0; w.widest_recurrent()],
        }
    }
}

/// One window through the CNN-RNN: `window` raw `L x C` to `probabilities`.
pub struct CnnRnnForward<'a> {
    pub weights: &'a CnnRnnWeights,
    pub scratch: &'a mut CnnRnnScratch,
    pub window: &'a [f32],
    pub probabilities: &'a mut [f32],
}

impl WithSimd for CnnRnnForward<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let CnnRnnForward {
            weights: w,
            scratch: t,
            window,
            probabilities,
        } = self;
        let width = w.width();
        let mut length = w.length;
        normalise(window, &w.input_mean, &w.input_std, &mut t.z);
        w.stem.apply(s, &t.z, &mut t.columns, &mut t.x[..length * width]);
        relu_in_place(s, &mut t.x[..length * width]);
        for (b, block) in w.blocks.iter().enumerate() {
            let values = length * width;
            let (x, inner, y) = (&t.x[..values], &mut t.inner[..values], &mut t.y[..values]);
            block.first.apply(s, x, &mut t.columns, inner);
            relu_in_place(s, inner);
            block.second.apply(s, inner, &mut t.columns, y);
            add_in_place(s, y, x);
            relu_in_place(s, y);
            // The last block pools straight into the recurrent layers' input.
            let pooled = if b + 1 == w.blocks.len() {
                &mut t.sequence[..]
            } else {
                &mut t.x[..]
            };
            length /= 2;
            max_pool_pairs(s, y, width, &mut pooled[..length * width]);
        }
        let mut features = width;
        for gru in &w.recurrent {
            let out = &mut t.next_sequence[..length * 2 * gru.hidden];
            gru.apply(s, &t.sequence[..length * features], &mut t.gru, out);
            std::mem::swap(&mut t.sequence, &mut t.next_sequence);
            features = 2 * gru.hidden;
        }
        let pooled = &mut t.pooled[..features];
        pooled.fill(0.0);
        for row in t.sequence[..length * features].chunks_exact(features) {
            add_in_place(s, pooled, row);
        }
        let inverse = 1.0 / length as f32;
        pooled.iter_mut().for_each(|p| *p *= inverse);
        affine(s, pooled, &w.classifier, probabilities);
        softmax_in_place(probabilities);
    }
}

/// ONNX's `MaxPool` over time with kernel 2 and stride 2 (an odd last step is dropped):
/// `out[t] = max(x[2t], x[2t + 1])` per feature of `width`.
#[inline(always)]
fn max_pool_pairs<S: Simd>(s: S, x: &[f32], width: usize, out: &mut [f32]) {
    for (out, pair) in out.chunks_exact_mut(width).zip(x.chunks_exact(2 * width)) {
        let (a, b) = pair.split_at(width);
        let (oh, ot) = S::as_mut_simd_f32s(out);
        let ((ah, at), (bh, bt)) = (S::as_simd_f32s(a), S::as_simd_f32s(b));
        for ((o, &a), &b) in oh.iter_mut().zip(ah).zip(bh) {
            *o = s.max_f32s(a, b);
        }
        for ((o, &a), &b) in ot.iter_mut().zip(at).zip(bt) {
            *o = a.max(b);
        }
    }
}
