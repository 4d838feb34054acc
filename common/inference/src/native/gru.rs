//! A bidirectional GRU layer, as ONNX's `GRU` with `linear_before_reset = 1` (burn's and
//! PyTorch's form) defines it, gates in ONNX's order z (update), r (reset), h (new):
//!
//! ```text
//! z = σ(x Wz + Wbz + h Rz + Rbz)      r = σ(x Wr + Wbr + h Rr + Rbr)
//! n = tanh(x Wh + Wbh + r ⊙ (h Rh + Rbh))      h' = (1 - z) ⊙ n + z ⊙ h
//! ```
//!
//! The input's share of every step is one product over the whole sequence before the
//! recurrence; each step then multiplies only the state (`H x 3H`, a matrix-vector product)
//! and applies the gates in vectors.

use pulp::Simd;

use super::kernels::{affine, exp, lanes};
use super::weights::Linear;

/// One direction: the input's and the state's projections to the three gates side by side
/// (`inputs x 3H` and `H x 3H`), each with its ONNX bias.
#[derive(Debug, Clone, PartialEq)]
pub struct GruDirection {
    pub input: Linear,
    pub recurrent: Linear,
}

/// Forward then reverse; the output's features are the forward state's then the reverse's.
#[derive(Debug, Clone, PartialEq)]
pub struct BidirectionalGru {
    pub hidden: usize,
    pub directions: [GruDirection; 2],
}

/// The buffers one layer's pass needs, for up to `steps` steps.
#[derive(Debug, Clone)]
pub struct GruScratch {
    /// `steps x 3H`: the input's share of each step's gates.
    projected: Vec<f32>,
    /// `3H`: the state's share.
    gates: Vec<f32>,
    /// `H`.
    state: Vec<f32>,
}

impl GruScratch {
    pub fn new(steps: usize, hidden: usize) -> Self {
        Self {
            projected: vec![0.0; steps * 3 * hidden],
            gates: vec![0.0; 3 * hidden],
            state: vec![0.0; hidden],
        }
    }
}

impl BidirectionalGru {
    pub fn inputs(&self) -> usize {
        self.directions[0].input.inputs
    }

    /// `x` (`steps x inputs`) to `out` (`steps x 2H`), from a zero initial state.
    #[inline(always)]
    pub fn apply<S: Simd>(&self, s: S, x: &[f32], scratch: &mut GruScratch, out: &mut [f32]) {
        let h = self.hidden;
        let steps = x.len() / self.inputs();
        for (d, direction) in self.directions.iter().enumerate() {
            let projected = &mut scratch.projected[..steps * 3 * h];
            affine(s, x, &direction.input, projected);
            scratch.state.fill(0.0);
            for i in 0..steps {
                let t = if d == 0 { i } else { steps - 1 - i };
                affine(s, &scratch.state, &direction.recurrent, &mut scratch.gates);
                step(
                    s,
                    &projected[t * 3 * h..(t + 1) * 3 * h],
                    &scratch.gates,
                    &mut scratch.state,
                );
                out[t * 2 * h + d * h..t * 2 * h + (d + 1) * h].copy_from_slice(&scratch.state);
            }
        }
    }
}

/// One step's gates: `x` and `r` are the input's and the state's shares (`3H` each, biases
/// included); updates `state` (`H`).
#[inline(always)]
fn step<S: Simd>(s: S, x: &[f32], r: &[f32], state: &mut [f32]) {
    let h = state.len();
    let (xz, xr, xh) = (&x[..h], &x[h..2 * h], &x[2 * h..]);
    let (rz, rr, rh) = (&r[..h], &r[h..2 * h], &r[2 * h..]);
    if !h.is_multiple_of(lanes::<S>()) {
        // The same code on single lanes (the scalar "vectors" divide every width).
        return step(pulp::Scalar::new(), x, r, state);
    }
    let [xz, xr, xh, rz, rr, rh] = [xz, xr, xh, rz, rr, rh].map(|a| S::as_simd_f32s(a).0);
    let (state, _) = S::as_mut_simd_f32s(state);
    for (i, h) in state.iter_mut().enumerate() {
        let z = sigmoid(s, s.add_f32s(xz[i], rz[i]));
        let reset = sigmoid(s, s.add_f32s(xr[i], rr[i]));
        let n = tanh(s, s.mul_add_e_f32s(reset, rh[i], xh[i]));
        // (1 - z) n + z h = n + z (h - n).
        *h = s.mul_add_e_f32s(z, s.sub_f32s(*h, n), n);
    }
}

/// `1 / (1 + e^-x)` (e^-x clamped by [`exp`], so the extremes give 0 and 1).
#[inline(always)]
fn sigmoid<S: Simd>(s: S, x: S::f32s) -> S::f32s {
    let one = s.splat_f32s(1.0);
    s.div_f32s(one, s.add_f32s(one, exp(s, s.neg_f32s(x))))
}

/// `tanh x = 2 σ(2x) - 1`: absolute error near one ulp of 1 (1.2e-7) around 0, which the
/// 1e-5 parity bound leaves room for.
#[inline(always)]
fn tanh<S: Simd>(s: S, x: S::f32s) -> S::f32s {
    let two = s.splat_f32s(2.0);
    s.mul_add_e_f32s(two, sigmoid(s, s.mul_f32s(two, x)), s.splat_f32s(-1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_unit_steps_by_the_onnx_equations() {
        // H = 1, one input: gates z, r, h with input weights (0.5, -1, 2), state weights
        // (1, 0.5, -0.5), input biases (0.1, 0.2, 0.3), state biases (0, 0.1, -0.2).
        let direction = || GruDirection {
            input: Linear {
                inputs: 1,
                weight: vec![0.5, -1.0, 2.0],
                bias: vec![0.1, 0.2, 0.3],
            },
            recurrent: Linear {
                inputs: 1,
                weight: vec![1.0, 0.5, -0.5],
                bias: vec![0.0, 0.1, -0.2],
            },
        };
        let gru = BidirectionalGru {
            hidden: 1,
            directions: [direction(), direction()],
        };
        let x = [1.0f32, -2.0];
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        let reference = |inputs: &[f32]| {
            let mut h = 0f64;
            let mut states = vec![];
            for &x in inputs {
                let x = f64::from(x);
                let z = sig(0.5 * x + 0.1 + h);
                let r = sig(-x + 0.2 + 0.5 * h + 0.1);
                let n = (2.0 * x + 0.3 + r * (-0.5 * h - 0.2)).tanh();
                h = (1.0 - z) * n + z * h;
                states.push(h);
            }
            states
        };
        let forward = reference(&x);
        let reverse: Vec<f64> = reference(&[x[1], x[0]]).into_iter().rev().collect();
        let mut scratch = GruScratch::new(2, 1);
        let mut out = [f32::NAN; 4];
        gru.apply(pulp::Scalar::new(), &x, &mut scratch, &mut out);
        let want = [forward[0], reverse[0], forward[1], reverse[1]];
        for (got, want) in out.iter().zip(want) {
            assert!((f64::from(*got) - want).abs() < 1e-6, "{out:?} vs {want:?}");
        }
    }
}
