//! The few numerical kernels the native forward pass is made of, written once over pulp's
//! `Simd` trait and compiled for each instruction set [`Isa`] picks at run time.
//!
//! Why by hand: the products here are tiny (160 x 16 x 48 at most, one window at a time), and
//! the general-purpose crates that would do them (`gemm`, `matrixmultiply`) allocate their
//! packing buffers inside each call, which the classifier's zero-allocation inference cannot
//! have; the kernels also fuse what follows a product (bias, GELU, residual and LayerNorm)
//! while the rows are still in registers or L1. `pulp` gives the run-time dispatch and the
//! vector types; it has no exp or erf, so those are here too.

use pulp::{Simd, WithSimd};

use super::weights::{LayerNorm, Linear};

/// The instruction set the kernels run with, chosen once at load.
#[derive(Debug, Clone, Copy)]
pub enum Isa {
    /// AVX-512 (F, BW, CD, DQ, VL: x86-64-v4): 16 lanes, a whole 16-feature row per vector.
    #[cfg(target_arch = "x86_64")]
    Avx512(pulp::x86::V4),
    /// AVX2 and FMA (x86-64-v3): 8 lanes, fused multiply-adds.
    #[cfg(target_arch = "x86_64")]
    Avx2Fma(pulp::x86::V3),
    /// Plain scalar code, on any CPU.
    Portable,
}

impl Isa {
    /// The best instruction set this CPU has.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(v4) = pulp::x86::V4::try_new() {
            return Isa::Avx512(v4);
        }
        Self::detect_avx2()
    }

    /// The best instruction set up to AVX2 + FMA (what most robot computers' x86 CPUs have).
    pub fn detect_avx2() -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(v3) = pulp::x86::V3::try_new() {
            return Isa::Avx2Fma(v3);
        }
        Isa::Portable
    }

    /// The best instruction set whose vectors divide every one of `widths` (a network's
    /// product widths), or the best one when none does. A product whose width is not a
    /// multiple of the lanes runs in scalar code (`affine`), so a network 8 channels wide
    /// runs faster with AVX2's 8 lanes than with AVX-512's 16 (measured on the TCN Light:
    /// 61 us against 144 us p50).
    pub fn detect_for(widths: &[usize]) -> Self {
        let all = Self::available();
        all.iter()
            .copied()
            .filter(|isa| !matches!(isa, Isa::Portable))
            .find(|isa| widths.iter().all(|w| w % isa.lanes() == 0))
            .unwrap_or(all[0])
    }

    /// Lanes of one vector.
    pub fn lanes(self) -> usize {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(_) => 16,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma(_) => 8,
            Isa::Portable => 1,
        }
    }

    /// Every instruction set this CPU runs, the best first (for tests and benchmarks).
    pub fn available() -> Vec<Isa> {
        let mut all = vec![Self::detect()];
        if let (Isa::Avx512(_), avx2 @ Isa::Avx2Fma(_)) = (all[0], Self::detect_avx2()) {
            all.push(avx2);
        }
        if !matches!(all.last(), Some(Isa::Portable)) {
            all.push(Isa::Portable);
        }
        all
    }

    pub fn name(self) -> &'static str {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(_) => "avx512",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma(_) => "avx2+fma",
            Isa::Portable => "portable",
        }
    }

    /// Runs `op` compiled for this instruction set.
    #[inline(always)]
    pub fn run<Op: WithSimd>(self, op: Op) -> Op::Output {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(v4) => Simd::vectorize(v4, op),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma(v3) => Simd::vectorize(v3, op),
            Isa::Portable => Simd::vectorize(pulp::Scalar::new(), op),
        }
    }
}

/// Lanes of one `f32s` vector.
#[inline(always)]
pub fn lanes<S: Simd>() -> usize {
    core::mem::size_of::<S::f32s>() / core::mem::size_of::<f32>()
}

// exp(x) = 2^n e^r with n = round(x / ln 2), r = x - n ln 2 (ln 2 split in two so that n ln 2
// is exact), e^r by Cephes' expf polynomial (about 1 ulp on [-ln 2 / 2, ln 2 / 2]).
const LOG2_E: f32 = std::f32::consts::LOG2_E;
const LN2_HIGH: f32 = 0.693_359_4;
const LN2_LOW: f32 = -2.121_944_4e-4;
const EXP_POLY: [f32; 6] = [
    1.987_569_1e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    5e-1,
];
/// 1.5 x 2^23: adding it rounds a float of magnitude below 2^22 to an integer held in the
/// low mantissa bits.
const ROUNDING: f32 = 12_582_912.0;

/// Vectorised e^x, for x in [-87, 88] (clamped there: e^-87 is 1.6e-38, which is 0 to a softmax).
#[inline(always)]
pub fn exp<S: Simd>(s: S, x: S::f32s) -> S::f32s {
    let x = s.min_f32s(s.max_f32s(x, s.splat_f32s(-87.0)), s.splat_f32s(88.0));
    let rounding = s.splat_f32s(ROUNDING);
    let shifted = s.mul_add_e_f32s(x, s.splat_f32s(LOG2_E), rounding);
    let n = s.sub_f32s(shifted, rounding);
    let r = s.mul_add_e_f32s(n, s.splat_f32s(-LN2_HIGH), x);
    let r = s.mul_add_e_f32s(n, s.splat_f32s(-LN2_LOW), r);
    let mut p = s.splat_f32s(EXP_POLY[0]);
    for &c in &EXP_POLY[1..] {
        p = s.mul_add_e_f32s(p, r, s.splat_f32s(c));
    }
    let r2 = s.mul_f32s(r, r);
    let e_r = s.mul_add_e_f32s(p, r2, s.add_f32s(r, s.splat_f32s(1.0)));
    // 2^n from n's bits in `shifted`: the biased exponent n + 127 moved into place (a
    // variable shift by a constant is one instruction; a multiply by 2^23 is two, and slow).
    let bias = 127u32.wrapping_sub(ROUNDING.to_bits());
    let exponent = s.wrapping_dyn_shl_u32s(
        s.add_u32s(s.transmute_u32s_f32s(shifted), s.splat_u32s(bias)),
        s.splat_u32s(23),
    );
    s.mul_f32s(e_r, s.transmute_f32s_u32s(exponent))
}

// erf by Abramowitz and Stegun 7.1.26: 1 - (a1 t + ... + a5 t^5) e^-x^2 with t = 1 / (1 + p x)
// for x >= 0, odd by symmetry; absolute error at most 1.5e-7.
const ERF_P: f32 = 0.327_591_1;
const ERF_A: [f32; 5] = [0.254_829_6, -0.284_496_74, 1.421_413_8, -1.453_152, 1.061_405_4];

/// Vectorised exact-form GELU, `x / 2 (1 + erf(x / sqrt 2))`, as the exported graphs spell it.
#[inline(always)]
pub fn gelu<S: Simd>(s: S, x: S::f32s) -> S::f32s {
    let erf = erf(s, s.mul_f32s(x, s.splat_f32s(std::f32::consts::FRAC_1_SQRT_2)));
    s.mul_f32s(
        s.mul_f32s(x, s.splat_f32s(0.5)),
        s.add_f32s(s.splat_f32s(1.0), erf),
    )
}

/// Vectorised erf (Abramowitz and Stegun 7.1.26, absolute error at most 1.5e-7).
#[inline(always)]
pub fn erf<S: Simd>(s: S, u: S::f32s) -> S::f32s {
    let a = s.abs_f32s(u);
    let one = s.splat_f32s(1.0);
    let t = s.div_f32s(one, s.mul_add_e_f32s(a, s.splat_f32s(ERF_P), one));
    let mut p = s.splat_f32s(ERF_A[4]);
    for &c in ERF_A[..4].iter().rev() {
        p = s.mul_add_e_f32s(p, t, s.splat_f32s(c));
    }
    p = s.mul_f32s(p, t);
    let tail = s.mul_f32s(p, exp(s, s.neg_f32s(s.mul_f32s(a, a))));
    let erf_abs = s.sub_f32s(one, tail);
    s.select_f32s(
        s.less_than_f32s(u, s.splat_f32s(0.0)),
        s.neg_f32s(erf_abs),
        erf_abs,
    )
}

/// GELU over a buffer in place.
#[inline(always)]
pub fn gelu_in_place<S: Simd>(s: S, values: &mut [f32]) {
    let (head, tail) = S::as_mut_simd_f32s(values);
    for v in head {
        *v = gelu(s, *v);
    }
    scalar_in_place(tail, |x| gelu(pulp::Scalar::new(), x));
}

fn scalar_in_place(values: &mut [f32], f: impl Fn(f32) -> f32) {
    for v in values {
        *v = f(*v);
    }
}

/// Scalar e^x with the same polynomial as the vectors (for lengths that are not a multiple of
/// the lanes).
#[inline(always)]
pub fn exp_scalar(x: f32) -> f32 {
    exp(pulp::Scalar::new(), x)
}

/// `out[r] = bias + a[r] . w` for each row `r` of `a` (`rows x k`), `w` row-major `k x n`,
/// `n = bias.len()`, `out` row-major `rows x n`.
///
/// Register blocking: 4 rows by 2 vectors of outputs, 8 independent accumulators, enough to
/// hide the multiply-add latency; each weight vector loaded once per 4 rows.
#[inline(always)]
pub fn affine<S: Simd>(s: S, a: &[f32], linear: &Linear, out: &mut [f32]) {
    let (k, w, bias) = (linear.inputs, &linear.weight[..], &linear.bias[..]);
    let n = bias.len();
    let rows = a.len() / k;
    debug_assert_eq!(w.len(), k * n);
    debug_assert_eq!(out.len(), rows * n);
    let lanes = lanes::<S>();
    if n % lanes != 0 {
        return affine_scalar(a, k, w, bias, out);
    }
    let vectors = n / lanes;
    let (w, _) = S::as_simd_f32s(w);
    let (bias, _) = S::as_simd_f32s(bias);
    let (out, _) = S::as_mut_simd_f32s(out);
    let mut row = 0;
    while row + 4 <= rows {
        let mut column = 0;
        // AVX-512 has 32 registers: 16 accumulators and the 8 loads feeding them fit, and
        // each broadcast input then serves four multiply-adds instead of two. Measured: the
        // CNN-RNN (k = 64 to 192) 9 % faster; HAPTR2 Light (k = 16) 8 % slower, its short
        // sums not paying for 16 accumulators, so it keeps the 4 x 2 blocks.
        while lanes == 16 && k >= 64 && column + 4 <= vectors {
            block::<S, 4, 4>(s, a, k, row, w, vectors, column, bias, out);
            column += 4;
        }
        while column + 2 <= vectors {
            block::<S, 4, 2>(s, a, k, row, w, vectors, column, bias, out);
            column += 2;
        }
        if column < vectors {
            block::<S, 4, 1>(s, a, k, row, w, vectors, column, bias, out);
        }
        row += 4;
    }
    // Single rows (a GRU step's matrix-vector product, a head): eight accumulators side by
    // side, since one row has no other independent work to hide the multiply-add latency.
    while row < rows {
        let mut column = 0;
        while column + 8 <= vectors {
            block::<S, 1, 8>(s, a, k, row, w, vectors, column, bias, out);
            column += 8;
        }
        while column < vectors {
            block::<S, 1, 1>(s, a, k, row, w, vectors, column, bias, out);
            column += 1;
        }
        row += 1;
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn block<S: Simd, const ROWS: usize, const COLUMNS: usize>(
    s: S,
    a: &[f32],
    k: usize,
    row: usize,
    w: &[S::f32s],
    vectors: usize,
    column: usize,
    bias: &[S::f32s],
    out: &mut [S::f32s],
) {
    let inputs: [&[f32]; ROWS] = core::array::from_fn(|r| &a[(row + r) * k..(row + r + 1) * k]);
    let mut acc: [[S::f32s; COLUMNS]; ROWS] = [core::array::from_fn(|c| bias[column + c]); ROWS];
    for i in 0..k {
        let weights = &w[i * vectors + column..i * vectors + column + COLUMNS];
        for r in 0..ROWS {
            let x = s.splat_f32s(inputs[r][i]);
            for c in 0..COLUMNS {
                acc[r][c] = s.mul_add_e_f32s(x, weights[c], acc[r][c]);
            }
        }
    }
    for r in 0..ROWS {
        let base = (row + r) * vectors + column;
        out[base..base + COLUMNS].copy_from_slice(&acc[r]);
    }
}

fn affine_scalar(a: &[f32], k: usize, w: &[f32], bias: &[f32], out: &mut [f32]) {
    let n = bias.len();
    for (input, output) in a.chunks_exact(k).zip(out.chunks_exact_mut(n)) {
        output.copy_from_slice(bias);
        for (&x, weights) in input.iter().zip(w.chunks_exact(n)) {
            for (o, &wv) in output.iter_mut().zip(weights) {
                *o += x * wv;
            }
        }
    }
}

/// `x[r] = LayerNorm(x[r] + residual[r])` for rows of `gamma.len()` features (pass an empty
/// `residual` for a plain LayerNorm).
#[inline(always)]
pub fn add_layer_norm<S: Simd>(s: S, x: &mut [f32], residual: &[f32], norm: &LayerNorm) {
    let (gamma, beta, epsilon) = (&norm.gamma[..], &norm.beta[..], norm.epsilon);
    let width = gamma.len();
    let rows = x.len() / width;
    let lanes = lanes::<S>();
    let inverse_width = 1.0 / width as f32;
    for r in 0..rows {
        let row = &mut x[r * width..(r + 1) * width];
        if !residual.is_empty() {
            let extra = &residual[r * width..(r + 1) * width];
            add_in_place(s, row, extra);
        }
        let mean = sum(s, row) * inverse_width;
        let variance = if width % lanes == 0 {
            let (head, _) = S::as_simd_f32s(row);
            let m = s.splat_f32s(mean);
            let mut acc = s.splat_f32s(0.0);
            for &v in head {
                let d = s.sub_f32s(v, m);
                acc = s.mul_add_e_f32s(d, d, acc);
            }
            s.reduce_sum_f32s(acc)
        } else {
            row.iter().map(|v| (v - mean) * (v - mean)).sum()
        } * inverse_width;
        let scale = 1.0 / (variance + epsilon).sqrt();
        if width % lanes == 0 {
            let (head, _) = S::as_mut_simd_f32s(row);
            let (g, _) = S::as_simd_f32s(gamma);
            let (b, _) = S::as_simd_f32s(beta);
            let (m, sc) = (s.splat_f32s(mean), s.splat_f32s(scale));
            for ((v, &g), &b) in head.iter_mut().zip(g).zip(b) {
                let normalised = s.mul_f32s(s.sub_f32s(*v, m), sc);
                *v = s.mul_add_e_f32s(normalised, g, b);
            }
        } else {
            for ((v, g), b) in row.iter_mut().zip(gamma).zip(beta) {
                *v = (*v - mean) * scale * g + b;
            }
        }
    }
}

/// `x += y`, element by element.
#[inline(always)]
pub fn add_in_place<S: Simd>(s: S, x: &mut [f32], y: &[f32]) {
    let (xh, xt) = S::as_mut_simd_f32s(x);
    let (yh, yt) = S::as_simd_f32s(y);
    for (a, &b) in xh.iter_mut().zip(yh) {
        *a = s.add_f32s(*a, b);
    }
    for (a, b) in xt.iter_mut().zip(yt) {
        *a += b;
    }
}

#[inline(always)]
pub fn sum<S: Simd>(s: S, x: &[f32]) -> f32 {
    let (head, tail) = S::as_simd_f32s(x);
    let mut acc = s.splat_f32s(0.0);
    for &v in head {
        acc = s.add_f32s(acc, v);
    }
    s.reduce_sum_f32s(acc) + tail.iter().sum::<f32>()
}

/// One head's keys and values over a window, feature-major: `keys[c * length + j]` is feature
/// `c` of key `j`.
#[derive(Debug, Clone, Copy)]
pub struct Head<'a> {
    pub keys: &'a [f32],
    pub values: &'a [f32],
    pub length: usize,
}

/// One query's attention over all keys of a head: `scores[j] = q . keys[., j]` (keys stored
/// feature-major, `q.len()` rows of `length`), softmax over `j`, and `context[c] = sum_j
/// p_j values[c, j]`. The softmax's normalisation is applied to the `q.len()` context values
/// rather than to the `length` weights.
///
/// The head width is fixed at compile time, one of [`HEAD_WIDTHS`] (every published variant
/// has 2 or 4; the loader refuses others): the per-feature accumulators stay in registers and
/// each key and value vector is loaded once.
#[inline(always)]
pub fn attend<S: Simd>(s: S, head: Head<'_>, q: &[f32], scores: &mut [f32], context: &mut [f32]) {
    match q.len() {
        1 => attend_fixed::<S, 1, 1>(s, head, [q], scores, [context]),
        2 => attend_fixed::<S, 2, 1>(s, head, [q], scores, [context]),
        4 => attend_fixed::<S, 4, 1>(s, head, [q], scores, [context]),
        8 => attend_fixed::<S, 8, 1>(s, head, [q], scores, [context]),
        16 => attend_fixed::<S, 16, 1>(s, head, [q], scores, [context]),
        width => unreachable!("head width {width}: the loader admits only {HEAD_WIDTHS:?}"),
    }
}

/// The head widths (features per attention head) the kernels are compiled for: the divisors of
/// the encoder's width 16.
pub const HEAD_WIDTHS: [usize; 5] = [1, 2, 4, 8, 16];

/// [`attend`] for two queries of the same head at once (`scores` holds `2 x length`): each
/// key and value vector loaded once for both, twice the independent work per loop. For heads
/// of 2 and 4 features, where the per-query overhead weighs most and the accumulators of both
/// queries still fit in the registers; others take the queries one by one.
#[inline(always)]
pub fn attend_two<S: Simd>(
    s: S,
    head: Head<'_>,
    q: [&[f32]; 2],
    scores: &mut [f32],
    context: [&mut [f32]; 2],
) {
    match q[0].len() {
        2 => attend_fixed::<S, 2, 2>(s, head, q, scores, context),
        4 => attend_fixed::<S, 4, 2>(s, head, q, scores, context),
        _ => {
            let [first, second] = context;
            attend(s, head, q[0], scores, first);
            attend(s, head, q[1], scores, second);
        }
    }
}

/// `Q` queries of a head `W` features wide.
#[inline(always)]
fn attend_fixed<S: Simd, const W: usize, const Q: usize>(
    s: S,
    head: Head<'_>,
    q: [&[f32]; Q],
    scores: &mut [f32],
    context: [&mut [f32]; Q],
) {
    let Head { keys, values, length } = head;
    let lanes = lanes::<S>();
    let vectorised = length - length % lanes;
    let vectors = vectorised / lanes;
    let key: [&[S::f32s]; W] =
        core::array::from_fn(|c| S::as_simd_f32s(&keys[c * length..c * length + vectorised]).0);
    let value: [&[S::f32s]; W] =
        core::array::from_fn(|c| S::as_simd_f32s(&values[c * length..c * length + vectorised]).0);
    let qv: [[S::f32s; W]; Q] = core::array::from_fn(|i| core::array::from_fn(|c| s.splat_f32s(q[i][c])));
    let (scored, _) = S::as_mut_simd_f32s(&mut scores[..Q * vectorised]);
    let scored = &mut scored[..Q * vectors];
    let mut max = [s.splat_f32s(f32::NEG_INFINITY); Q];
    for j in 0..vectors {
        let k: [S::f32s; W] = core::array::from_fn(|c| key[c][j]);
        for i in 0..Q {
            let mut acc = s.mul_f32s(qv[i][0], k[0]);
            for c in 1..W {
                acc = s.mul_add_e_f32s(qv[i][c], k[c], acc);
            }
            max[i] = s.max_f32s(max[i], acc);
            scored[i * vectors + j] = acc;
        }
    }
    let mut max: [f32; Q] = core::array::from_fn(|i| s.reduce_max_f32s(max[i]));
    // The last `length % lanes` keys (none for HAPTR2's 160 steps), in scalar code.
    let tail_len = length - vectorised;
    let mut tail_scores = [[0f32; 16]; Q];
    for (i, tail) in tail_scores.iter_mut().enumerate() {
        for (t, score) in tail[..tail_len].iter_mut().enumerate() {
            *score = (0..W).map(|c| q[i][c] * keys[c * length + vectorised + t]).sum();
            max[i] = max[i].max(*score);
        }
    }
    let m: [S::f32s; Q] = core::array::from_fn(|i| s.splat_f32s(max[i]));
    let mut total = [s.splat_f32s(0.0); Q];
    let mut acc = [[s.splat_f32s(0.0); W]; Q];
    for j in 0..vectors {
        let v: [S::f32s; W] = core::array::from_fn(|c| value[c][j]);
        for i in 0..Q {
            let p = exp(s, s.sub_f32s(scored[i * vectors + j], m[i]));
            total[i] = s.add_f32s(total[i], p);
            for c in 0..W {
                acc[i][c] = s.mul_add_e_f32s(p, v[c], acc[i][c]);
            }
        }
    }
    for (i, context) in context.into_iter().enumerate() {
        let mut total = s.reduce_sum_f32s(total[i]);
        let mut sums: [f32; W] = core::array::from_fn(|c| s.reduce_sum_f32s(acc[i][c]));
        for (t, &score) in tail_scores[i][..tail_len].iter().enumerate() {
            let p = exp_scalar(score - max[i]);
            total += p;
            for c in 0..W {
                sums[c] += p * values[c * length + vectorised + t];
            }
        }
        let inverse = 1.0 / total;
        for (out, sum) in context.iter_mut().zip(sums) {
            *out = sum * inverse;
        }
    }
}

/// `z = (x - mean) / std` per channel of time-major rows (`window` and `z` are
/// `length x channels`): the graph's input normalisation.
#[inline(always)]
pub fn normalise(window: &[f32], mean: &[f32], std: &[f32], z: &mut [f32]) {
    let channels = mean.len();
    for (z, row) in z.chunks_exact_mut(channels).zip(window.chunks_exact(channels)) {
        for ((z, &x), (mean, std)) in z.iter_mut().zip(row).zip(mean.iter().zip(std)) {
            *z = (x - mean) / std;
        }
    }
}

/// `x = max(x, 0)`, element by element.
#[inline(always)]
pub fn relu_in_place<S: Simd>(s: S, x: &mut [f32]) {
    let (head, tail) = S::as_mut_simd_f32s(x);
    let zero = s.splat_f32s(0.0);
    for v in head {
        *v = s.max_f32s(*v, zero);
    }
    for v in tail {
        *v = v.max(0.0);
    }
}

/// Softmax of a short row in place (classes, modalities), in scalar code.
pub fn softmax_in_place(x: &mut [f32]) {
    let max = x.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    let mut total = 0.0;
    for v in x.iter_mut() {
        *v = exp_scalar(*v - max);
        total += *v;
    }
    let inverse = 1.0 / total;
    for v in x.iter_mut() {
        *v *= inverse;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on_every_isa(check: impl Fn(Isa)) {
        for isa in Isa::available() {
            check(isa);
        }
    }

    struct ExpOf<'a>(&'a mut [f32]);
    impl WithSimd for ExpOf<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) {
            let (head, tail) = S::as_mut_simd_f32s(self.0);
            for v in head {
                *v = exp(s, *v);
            }
            scalar_in_place(tail, exp_scalar);
        }
    }

    #[test]
    fn exp_is_within_two_ulps_of_std_over_the_softmax_range() {
        on_every_isa(|isa| {
            let inputs: Vec<f32> = (0..20_001).map(|i| -80.0 + i as f32 * 0.0044).collect();
            let mut values = inputs.clone();
            isa.run(ExpOf(&mut values));
            for (x, got) in inputs.iter().zip(&values) {
                let want = x.exp();
                let relative = ((got - want) / want).abs();
                assert!(
                    relative < 2.5e-7,
                    "{}: exp({x}) = {got}, std says {want}",
                    isa.name()
                );
            }
        });
    }

    #[test]
    fn gelu_is_within_2e_7_of_the_exact_form() {
        on_every_isa(|isa| {
            let inputs: Vec<f32> = (0..4001).map(|i| -10.0 + i as f32 * 0.005).collect();
            let mut values = inputs.clone();
            struct Gelu<'a>(&'a mut [f32]);
            impl WithSimd for Gelu<'_> {
                type Output = ();
                #[inline(always)]
                fn with_simd<S: Simd>(self, s: S) {
                    gelu_in_place(s, self.0)
                }
            }
            isa.run(Gelu(&mut values));
            for (&x, &got) in inputs.iter().zip(&values) {
                let want = 0.5 * f64::from(x) * (1.0 + libm::erf(f64::from(x) / std::f64::consts::SQRT_2));
                let error = (f64::from(got) - want).abs();
                assert!(
                    error < 2e-7 * (1.0 + f64::from(x).abs()),
                    "{}: gelu({x}) = {got}, want {want}",
                    isa.name()
                );
            }
        });
    }

    #[test]
    fn the_vector_width_is_one_that_divides_the_networks_widths() {
        let best = Isa::detect();
        assert_eq!(Isa::detect_for(&[]).name(), best.name());
        assert_eq!(Isa::detect_for(&[64, 288]).name(), best.name());
        // 8 wide: AVX2 where the CPU has it (AVX-512's 16 lanes would leave it scalar).
        let eight = Isa::detect_for(&[8, 128]);
        assert_eq!(8 % eight.lanes(), 0, "{}", eight.name());
        if let Some(avx2) = Isa::available().into_iter().find(|i| i.lanes() == 8) {
            assert_eq!(eight.name(), avx2.name());
        }
        // Nothing divides 25: the best one, whose products then take the scalar path.
        assert_eq!(Isa::detect_for(&[25, 128]).name(), best.name());
    }

    #[test]
    fn affine_matches_the_plain_product_for_every_blocking_remainder() {
        on_every_isa(|isa| {
            for (rows, k, n) in [
                (160, 16, 48),
                (7, 5, 16),
                (3, 128, 16),
                (5, 3, 8),
                (6, 4, 3),
                (1, 96, 288),
                (3, 7, 160),
                (9, 64, 64),
                (5, 192, 288),
            ] {
                let a: Vec<f32> = (0..rows * k)
                    .map(|i| ((i * 37 % 101) as f32 - 50.0) / 25.0)
                    .collect();
                let w: Vec<f32> = (0..k * n).map(|i| ((i * 53 % 97) as f32 - 48.0) / 30.0).collect();
                let bias: Vec<f32> = (0..n).map(|i| i as f32 * 0.1).collect();
                let linear = Linear {
                    inputs: k,
                    weight: w.clone(),
                    bias: bias.clone(),
                };
                let mut got = vec![0.0; rows * n];
                struct Affine<'a>(&'a [f32], &'a Linear, &'a mut [f32]);
                impl WithSimd for Affine<'_> {
                    type Output = ();
                    #[inline(always)]
                    fn with_simd<S: Simd>(self, s: S) {
                        affine(s, self.0, self.1, self.2)
                    }
                }
                isa.run(Affine(&a, &linear, &mut got));
                for r in 0..rows {
                    for j in 0..n {
                        let want: f32 = bias[j] + (0..k).map(|i| a[r * k + i] * w[i * n + j]).sum::<f32>();
                        let g = got[r * n + j];
                        assert!(
                            (g - want).abs() < 1e-4,
                            "{} {rows}x{k}x{n} [{r},{j}]: {g} vs {want}",
                            isa.name()
                        );
                    }
                }
            }
        });
    }

    #[test]
    fn attention_of_one_query_is_the_softmax_weighted_mean_of_the_values() {
        on_every_isa(|isa| {
            for (length, features) in [(160usize, 4usize), (13, 4), (160, 2), (37, 1), (662, 8), (45, 16)] {
                let q: Vec<f32> = (0..features)
                    .map(|c| [0.3f32, -1.2, 0.7, 2.0, -0.4, 0.9, 1.1, -2.0][c % 8] * (1.0 + c as f32 * 0.1))
                    .collect();
                let keys: Vec<f32> = (0..features * length)
                    .map(|i| ((i * 29 % 83) as f32 - 41.0) / 20.0)
                    .collect();
                let values: Vec<f32> = (0..features * length)
                    .map(|i| ((i * 31 % 89) as f32 - 44.0) / 15.0)
                    .collect();
                let mut scores = vec![0.0; length];
                let mut context = vec![0.0f32; features];
                struct Attend<'a>(Head<'a>, &'a [f32], &'a mut [f32], &'a mut [f32]);
                impl WithSimd for Attend<'_> {
                    type Output = ();
                    #[inline(always)]
                    fn with_simd<S: Simd>(self, s: S) {
                        attend(s, self.0, self.1, self.2, self.3)
                    }
                }
                let head = Head {
                    keys: &keys,
                    values: &values,
                    length,
                };
                isa.run(Attend(head, &q, &mut scores, &mut context));
                let logits: Vec<f64> = (0..length)
                    .map(|j| {
                        (0..features)
                            .map(|c| f64::from(q[c] * keys[c * length + j]))
                            .sum()
                    })
                    .collect();
                let max = logits.iter().cloned().fold(f64::MIN, f64::max);
                let weights: Vec<f64> = logits.iter().map(|l| (l - max).exp()).collect();
                let total: f64 = weights.iter().sum();
                for c in 0..features {
                    let want: f64 = (0..length)
                        .map(|j| weights[j] * f64::from(values[c * length + j]))
                        .sum::<f64>()
                        / total;
                    assert!(
                        (f64::from(context[c]) - want).abs() < 1e-5,
                        "{} L={length} c={c}: {} vs {want}",
                        isa.name(),
                        context[c]
                    );
                }
                // Two queries at once give what each gives alone (the second query reversed).
                let other: Vec<f32> = q.iter().rev().copied().collect();
                let mut alone = vec![0.0f32; features];
                isa.run(Attend(head, &other, &mut scores, &mut alone));
                let mut pair = [vec![0.0f32; features], vec![0.0f32; features]];
                let mut two_scores = vec![0.0; 2 * length];
                struct AttendTwo<'a>(Head<'a>, [&'a [f32]; 2], &'a mut [f32], [&'a mut [f32]; 2]);
                impl WithSimd for AttendTwo<'_> {
                    type Output = ();
                    #[inline(always)]
                    fn with_simd<S: Simd>(self, s: S) {
                        attend_two(s, self.0, self.1, self.2, self.3)
                    }
                }
                let [first, second] = &mut pair;
                isa.run(AttendTwo(head, [&q, &other], &mut two_scores, [first, second]));
                assert_eq!(
                    (&pair[0], &pair[1]),
                    (&context, &alone),
                    "{} L={length}",
                    isa.name()
                );
            }
        });
    }
}
