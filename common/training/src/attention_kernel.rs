//! The arithmetic of self-attention with dropout on its weights, forward and backward, over one
//! batch of `[batch, length, heads x head width]` rows, as [`crate::fused_attention`] runs it.
//!
//! Why by hand: burn builds this from generic operations, each a pass over a
//! `batch x heads x length x length` tensor (26 MB per layer for HAPTR2 Light at batch 64): the
//! scores, the softmax (a scalar `expf` per element), a dropout mask drawn one element at a time
//! through `rand`'s Bernoulli (a third of the whole training step, profiled), its product, and
//! as many passes again backwards. Here one (window, head) pair at a time stays in L1/L2: the
//! scores of one query are a row of `length` values that never leave registers and a small
//! buffer, the probabilities are recomputed in the backward pass from the row's log-sum-exp (as
//! flash attention does) instead of being stored, and the dropout mask is a hash of the element's
//! position and a seed ([`DropoutMask`]), so the backward pass regenerates the mask the forward
//! pass used.
//!

use pulp::{Simd, WithSimd};
use rayon::prelude::*;
use terrain_inference::native::{Isa, exp, lanes};

use crate::dropout::DropoutMask;

/// Rows are padded to a multiple of the widest vector (AVX-512's 16 lanes) so that every
/// instruction set runs whole vectors; padded keys get a score of -inf's stand-in and a mask of 0.
const PAD: usize = 16;
/// The score of a padded key: its exp is below 1e-37, nothing beside a row maximum's 1.
const PADDED_SCORE: f32 = -1.0e30;

/// The shape of one call: `batch` windows of `length` steps, `heads` heads of `head_width`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentionShape {
    pub batch: usize,
    pub length: usize,
    pub heads: usize,
    pub head_width: usize,
}

impl AttentionShape {
    /// Width of one row of `q`, `k`, `v` and the output.
    pub fn width(&self) -> usize {
        self.heads * self.head_width
    }

    /// Elements of `q`, `k`, `v` and the output.
    pub fn elements(&self) -> usize {
        self.batch * self.length * self.width()
    }

    /// Elements of the per-row log-sum-exp the backward pass needs (`[batch, heads, length]`).
    pub fn rows(&self) -> usize {
        self.batch * self.heads * self.length
    }

    fn padded(&self) -> usize {
        self.length.div_ceil(PAD) * PAD
    }
}

/// `out = dropout(softmax(q k^T / sqrt(head_width))) v` per head; `lse` gets each row's
/// log-sum-exp of the scaled scores for [`backward`]. (Window, head) pairs are shared out over
/// rayon's threads; each writes only its own rows, so the result does not depend on the
/// thread count.
pub fn forward(
    shape: AttentionShape,
    dropout: DropoutMask,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    out: &mut [f32],
    lse: &mut [f32],
) {
    assert_eq!(q.len(), shape.elements(), "attention: q holds {} values", q.len());
    assert_eq!(k.len(), shape.elements(), "attention: k holds {} values", k.len());
    assert_eq!(v.len(), shape.elements(), "attention: v holds {} values", v.len());
    assert_eq!(out.len(), shape.elements());
    assert_eq!(lse.len(), shape.rows());
    let isa = Isa::detect();
    let tiles: Vec<TileResult> = (0..shape.batch * shape.heads)
        .into_par_iter()
        .map_init(
            || Tile::new(shape),
            |tile, index| {
                tile.load(shape, index, k, v);
                isa.run(ForwardTile {
                    pair: Pair {
                        shape,
                        dropout,
                        index,
                        q,
                    },
                    tile,
                })
            },
        )
        .collect();
    for (index, result) in tiles.into_iter().enumerate() {
        let (b, h) = (index / shape.heads, index % shape.heads);
        lse[index * shape.length..(index + 1) * shape.length].copy_from_slice(&result.lse);
        scatter_rows(shape, b, h, &result.rows, out);
    }
}

/// The gradients of `q`, `k` and `v` given the output's gradient `dout`, from the forward
/// pass's inputs, output and `lse` (same dropout, so the same mask).
#[allow(clippy::too_many_arguments)]
pub fn backward(
    shape: AttentionShape,
    dropout: DropoutMask,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    out: &[f32],
    lse: &[f32],
    dout: &[f32],
) -> Gradients {
    for (name, values) in [("q", q), ("k", k), ("v", v), ("out", out), ("dout", dout)] {
        assert_eq!(
            values.len(),
            shape.elements(),
            "attention backward: {name} holds {} values",
            values.len()
        );
    }
    assert_eq!(lse.len(), shape.rows());
    let isa = Isa::detect();
    let tiles: Vec<BackwardResult> = (0..shape.batch * shape.heads)
        .into_par_iter()
        .map_init(
            || Tile::new(shape),
            |tile, index| {
                tile.load(shape, index, k, v);
                isa.run(BackwardTile {
                    pair: Pair {
                        shape,
                        dropout,
                        index,
                        q,
                    },
                    out,
                    lse,
                    dout,
                    tile,
                })
            },
        )
        .collect();
    let mut gradients = Gradients {
        q: vec![0.0; shape.elements()],
        k: vec![0.0; shape.elements()],
        v: vec![0.0; shape.elements()],
    };
    let padded = shape.padded();
    for (index, result) in tiles.into_iter().enumerate() {
        let (b, h) = (index / shape.heads, index % shape.heads);
        scatter_rows(shape, b, h, &result.dq, &mut gradients.q);
        scatter_transposed(shape, b, h, padded, &result.dk, &mut gradients.k);
        scatter_transposed(shape, b, h, padded, &result.dv, &mut gradients.v);
    }
    gradients
}

/// The gradients [`backward`] returns, each `[batch, length, width]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Gradients {
    pub q: Vec<f32>,
    pub k: Vec<f32>,
    pub v: Vec<f32>,
}

/// One (window, head) pair's keys and values, transposed to `head_width x padded` so that a
/// query's scores over all keys are whole vectors; and a row buffer.
struct Tile {
    keys: Vec<f32>,
    values: Vec<f32>,
    row: Vec<f32>,
    factors: Vec<f32>,
}

impl Tile {
    fn new(shape: AttentionShape) -> Self {
        let padded = shape.padded();
        Self {
            keys: vec![0.0; shape.head_width * padded],
            values: vec![0.0; shape.head_width * padded],
            row: vec![0.0; padded],
            factors: vec![0.0; padded],
        }
    }

    fn load(&mut self, shape: AttentionShape, index: usize, k: &[f32], v: &[f32]) {
        let (b, h) = (index / shape.heads, index % shape.heads);
        let (padded, width, d) = (shape.padded(), shape.width(), shape.head_width);
        for j in 0..shape.length {
            let at = (b * shape.length + j) * width + h * d;
            for c in 0..d {
                self.keys[c * padded + j] = k[at + c];
                self.values[c * padded + j] = v[at + c];
            }
        }
    }
}

struct TileResult {
    /// `length x head_width`
    rows: Vec<f32>,
    lse: Vec<f32>,
}

struct BackwardResult {
    /// `length x head_width`
    dq: Vec<f32>,
    /// `head_width x padded`
    dk: Vec<f32>,
    dv: Vec<f32>,
}

fn scatter_rows(shape: AttentionShape, b: usize, h: usize, rows: &[f32], into: &mut [f32]) {
    let (width, d) = (shape.width(), shape.head_width);
    for i in 0..shape.length {
        let at = (b * shape.length + i) * width + h * d;
        into[at..at + d].copy_from_slice(&rows[i * d..(i + 1) * d]);
    }
}

fn scatter_transposed(
    shape: AttentionShape,
    b: usize,
    h: usize,
    padded: usize,
    tile: &[f32],
    into: &mut [f32],
) {
    let (width, d) = (shape.width(), shape.head_width);
    for j in 0..shape.length {
        let at = (b * shape.length + j) * width + h * d;
        for c in 0..d {
            into[at + c] = tile[c * padded + j];
        }
    }
}

/// The head's queries, scaled by `1 / sqrt(head_width)`, for query `i`.
#[inline(always)]
fn scaled_query(shape: AttentionShape, index: usize, q: &[f32], i: usize, into: &mut [f32]) {
    let (b, h) = (index / shape.heads, index % shape.heads);
    let scale = 1.0 / (shape.head_width as f32).sqrt();
    let at = (b * shape.length + i) * shape.width() + h * shape.head_width;
    for (c, value) in into.iter_mut().enumerate() {
        *value = q[at + c] * scale;
    }
}

/// `row[j] = query . key_j` over whole vectors; padded keys get [`PADDED_SCORE`].
#[inline(always)]
fn scores<S: Simd>(s: S, query: &[f32], keys: &[f32], length: usize, row: &mut [f32]) {
    let padded = row.len();
    let (row_vectors, _) = S::as_mut_simd_f32s(row);
    for (chunk, score) in row_vectors.iter_mut().enumerate() {
        let mut acc = s.splat_f32s(0.0);
        for (c, &qc) in query.iter().enumerate() {
            let (key_vectors, _) = S::as_simd_f32s(&keys[c * padded..(c + 1) * padded]);
            acc = s.mul_add_e_f32s(s.splat_f32s(qc), key_vectors[chunk], acc);
        }
        *score = acc;
    }
    row[length..].fill(PADDED_SCORE);
}

/// What the forward and the backward pass of one (window, head) pair both read.
#[derive(Clone, Copy)]
struct Pair<'a> {
    shape: AttentionShape,
    dropout: DropoutMask,
    /// `window x heads + head`
    index: usize,
    q: &'a [f32],
}

impl Pair<'_> {
    /// Query `i` of the pair scaled into `query`, its scores over every key into the tile's row
    /// and its dropout factors into the tile's factors (the same in both passes).
    #[inline(always)]
    fn prepare_row<S: Simd>(&self, s: S, i: usize, stream_seed: u32, query: &mut [f32], tile: &mut Tile) {
        let length = self.shape.length;
        scaled_query(self.shape, self.index, self.q, i, query);
        scores(s, query, &tile.keys, length, &mut tile.row);
        self.dropout
            .fill_row(stream_seed, i * length, length, &mut tile.factors);
    }
}

struct ForwardTile<'a> {
    pair: Pair<'a>,
    tile: &'a mut Tile,
}

impl WithSimd for ForwardTile<'_> {
    type Output = TileResult;

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> TileResult {
        let Self { pair, tile } = self;
        let (shape, index) = (pair.shape, pair.index);
        let (length, d, padded) = (shape.length, shape.head_width, shape.padded());
        let tile_seed = pair.dropout.stream_seed(index);
        let mut result = TileResult {
            rows: vec![0.0; length * d],
            lse: vec![0.0; length],
        };
        let mut query = vec![0.0; d];
        for i in 0..length {
            pair.prepare_row(s, i, tile_seed, &mut query, tile);
            let (row, _) = S::as_mut_simd_f32s(&mut tile.row);
            let mut max = s.splat_f32s(f32::MIN);
            for &score in row.iter() {
                max = s.max_f32s(max, score);
            }
            let max = s.reduce_max_f32s(max);
            let mut sum = s.splat_f32s(0.0);
            for score in row.iter_mut() {
                *score = exp(s, s.sub_f32s(*score, s.splat_f32s(max)));
                sum = s.add_f32s(sum, *score);
            }
            let sum = s.reduce_sum_f32s(sum);
            result.lse[i] = max + sum.ln();
            // The weights after dropout, then their products with each value channel.
            let (factors, _) = S::as_simd_f32s(&tile.factors);
            let normaliser = s.splat_f32s(1.0 / sum);
            for (weight, &factor) in row.iter_mut().zip(factors) {
                *weight = s.mul_f32s(s.mul_f32s(*weight, normaliser), factor);
            }
            for c in 0..d {
                let (values, _) = S::as_simd_f32s(&tile.values[c * padded..(c + 1) * padded]);
                let mut acc = s.splat_f32s(0.0);
                for (&weight, &value) in row.iter().zip(values) {
                    acc = s.mul_add_e_f32s(weight, value, acc);
                }
                result.rows[i * d + c] = s.reduce_sum_f32s(acc);
            }
        }
        result
    }
}

struct BackwardTile<'a> {
    pair: Pair<'a>,
    out: &'a [f32],
    lse: &'a [f32],
    dout: &'a [f32],
    tile: &'a mut Tile,
}

impl WithSimd for BackwardTile<'_> {
    type Output = BackwardResult;

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> BackwardResult {
        let Self {
            pair,
            out,
            lse,
            dout,
            tile,
        } = self;
        let (shape, index) = (pair.shape, pair.index);
        let (length, d, padded) = (shape.length, shape.head_width, shape.padded());
        let (b, h) = (index / shape.heads, index % shape.heads);
        let scale = 1.0 / (d as f32).sqrt();
        let tile_seed = pair.dropout.stream_seed(index);
        let mut result = BackwardResult {
            dq: vec![0.0; length * d],
            dk: vec![0.0; d * padded],
            dv: vec![0.0; d * padded],
        };
        let mut query = vec![0.0; d];
        let mut dout_row = vec![0.0; d];
        // One accumulator per channel of the head's queries.
        let mut dq = vec![s.splat_f32s(0.0); d];
        let vectors = padded / lanes::<S>();
        for i in 0..length {
            pair.prepare_row(s, i, tile_seed, &mut query, tile);
            let at = (b * length + i) * shape.width() + h * d;
            dout_row.copy_from_slice(&dout[at..at + d]);
            // delta = sum_j p_j dP_j, which is dout . out for the row.
            let delta: f32 = (0..d).map(|c| dout_row[c] * out[at + c]).sum();
            let row_lse = s.splat_f32s(lse[index * length + i]);
            let delta = s.splat_f32s(delta);
            dq.fill(s.splat_f32s(0.0));
            let (row, _) = S::as_simd_f32s(&tile.row);
            let (factors, _) = S::as_simd_f32s(&tile.factors);
            for chunk in 0..vectors {
                let p = exp(s, s.sub_f32s(row[chunk], row_lse));
                let kept = s.mul_f32s(p, factors[chunk]);
                // dP through the mask: dout . v_j, times the factor.
                let mut dp = s.splat_f32s(0.0);
                for c in 0..d {
                    let value = S::as_simd_f32s(&tile.values[c * padded..(c + 1) * padded]).0[chunk];
                    dp = s.mul_add_e_f32s(s.splat_f32s(dout_row[c]), value, dp);
                    let dv = &mut S::as_mut_simd_f32s(&mut result.dv[c * padded..(c + 1) * padded]).0[chunk];
                    *dv = s.mul_add_e_f32s(kept, s.splat_f32s(dout_row[c]), *dv);
                }
                let ds = s.mul_f32s(p, s.sub_f32s(s.mul_f32s(dp, factors[chunk]), delta));
                for c in 0..d {
                    let key = S::as_simd_f32s(&tile.keys[c * padded..(c + 1) * padded]).0[chunk];
                    dq[c] = s.mul_add_e_f32s(ds, key, dq[c]);
                    let dk = &mut S::as_mut_simd_f32s(&mut result.dk[c * padded..(c + 1) * padded]).0[chunk];
                    *dk = s.mul_add_e_f32s(ds, s.splat_f32s(query[c]), *dk);
                }
            }
            for c in 0..d {
                result.dq[i * d + c] = scale * s.reduce_sum_f32s(dq[c]);
            }
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::ChaCha8Rng;
    use rand_chacha::rand_core::{Rng, SeedableRng};

    fn random(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..n)
            .map(|_| (rng.next_u32() as f64 / u32::MAX as f64 * 4.0 - 2.0) as f32)
            .collect()
    }

    /// The textbook computation in f64, with the kernel's mask.
    fn reference(shape: AttentionShape, dropout: DropoutMask, q: &[f32], k: &[f32], v: &[f32]) -> Vec<f64> {
        let (l, d, w) = (shape.length, shape.head_width, shape.width());
        let mut out = vec![0.0; shape.elements()];
        for b in 0..shape.batch {
            for h in 0..shape.heads {
                let tile = b * shape.heads + h;
                let at = |t: usize, c: usize| (b * l + t) * w + h * d + c;
                for i in 0..l {
                    let scores: Vec<f64> = (0..l)
                        .map(|j| {
                            (0..d)
                                .map(|c| f64::from(q[at(i, c)]) * f64::from(k[at(j, c)]))
                                .sum::<f64>()
                                / (d as f64).sqrt()
                        })
                        .collect();
                    let max = scores.iter().cloned().fold(f64::MIN, f64::max);
                    let sum: f64 = scores.iter().map(|s| (s - max).exp()).sum();
                    for j in 0..l {
                        let weight =
                            (scores[j] - max).exp() / sum * f64::from(dropout.factor(tile, i * l + j));
                        for c in 0..d {
                            out[at(i, c)] += weight * f64::from(v[at(j, c)]);
                        }
                    }
                }
            }
        }
        out
    }

    fn forward_of(shape: AttentionShape, dropout: DropoutMask, q: &[f32], k: &[f32], v: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; shape.elements()];
        let mut lse = vec![0.0; shape.rows()];
        forward(shape, dropout, q, k, v, &mut out, &mut lse);
        out
    }

    // 21 steps: a padded tail on every vector width; head width 3: no power of two.
    const SHAPE: AttentionShape = AttentionShape {
        batch: 2,
        length: 21,
        heads: 2,
        head_width: 3,
    };

    #[test]
    fn forward_equals_the_textbook_computation_with_and_without_dropout() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = SHAPE.elements();
        let (q, k, v) = (random(n, &mut rng), random(n, &mut rng), random(n, &mut rng));
        for dropout in [DropoutMask::NONE, DropoutMask { keep: 0.7, seed: 42 }] {
            let out = forward_of(SHAPE, dropout, &q, &k, &v);
            let expected = reference(SHAPE, dropout, &q, &k, &v);
            for (a, b) in out.iter().zip(&expected) {
                assert!(
                    (f64::from(*a) - b).abs() < 1e-5,
                    "{a} against {b} with {dropout:?}"
                );
            }
        }
    }

    #[test]
    fn backward_equals_finite_differences_of_the_forward_pass() {
        // The shape of the other tests, and one head wider than the widest vector (20 > 16).
        let wide = AttentionShape {
            batch: 1,
            length: 9,
            heads: 1,
            head_width: 20,
        };
        for shape in [SHAPE, wide] {
            check_backward(shape);
        }
    }

    fn check_backward(shape: AttentionShape) {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let n = shape.elements();
        let (q, k, v) = (random(n, &mut rng), random(n, &mut rng), random(n, &mut rng));
        let weights = random(n, &mut rng);
        let dropout = DropoutMask { keep: 0.8, seed: 3 };
        let mut out = vec![0.0; n];
        let mut lse = vec![0.0; shape.rows()];
        forward(shape, dropout, &q, &k, &v, &mut out, &mut lse);
        let gradients = backward(shape, dropout, &q, &k, &v, &out, &lse, &weights);
        // loss = sum(out * weights), in f64 through the reference.
        let loss = |q: &[f32], k: &[f32], v: &[f32]| -> f64 {
            reference(shape, dropout, q, k, v)
                .iter()
                .zip(&weights)
                .map(|(o, w)| o * f64::from(*w))
                .sum()
        };
        let step = 1e-2f32;
        for (name, which, analytic) in [
            ("q", 0, &gradients.q),
            ("k", 1, &gradients.k),
            ("v", 2, &gradients.v),
        ] {
            for e in (0..n).step_by(7) {
                let mut inputs = [q.clone(), k.clone(), v.clone()];
                inputs[which][e] += step;
                let up = loss(&inputs[0], &inputs[1], &inputs[2]);
                inputs[which][e] -= 2.0 * step;
                let down = loss(&inputs[0], &inputs[1], &inputs[2]);
                let numeric = (up - down) / (2.0 * f64::from(step));
                let a = f64::from(analytic[e]);
                assert!(
                    (a - numeric).abs() < 2e-3 * (1.0 + numeric.abs()),
                    "{shape:?}: d loss / d {name}[{e}]: {a} against {numeric}"
                );
            }
        }
    }

    #[test]
    fn the_thread_count_does_not_change_the_result() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = SHAPE.elements();
        let (q, k, v) = (random(n, &mut rng), random(n, &mut rng), random(n, &mut rng));
        let dropout = DropoutMask { keep: 0.9, seed: 1 };
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        assert_eq!(
            one.install(|| forward_of(SHAPE, dropout, &q, &k, &v)),
            two.install(|| forward_of(SHAPE, dropout, &q, &k, &v))
        );
    }
}
