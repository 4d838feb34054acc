//! MiniRocket, multivariate (Dempster et al., 2021; the reference `minirocket_multivariate`):
//! the 84 fixed kernels of length 9 (weights -1, with 2 at three of the nine taps), a set of
//! dilations chosen from the window length, each (kernel, dilation) summed over a random
//! combination of channels, biases from quantiles of the convolution of random training
//! windows, and one feature per bias: the proportion of positive values (PPV). Every second
//! (kernel, dilation) is measured without its zero-padded ends, as the reference does.
//!
//! Written by hand: no Rust crate implements MiniRocket. The reference's trick is kept: per
//! dilation, the sum of the -1 taps is computed once per channel and shared by the 84 kernels,
//! which then only add their three 3x taps.

use common::random::Noise;
use pulp::Simd;

use crate::rocket::MAX_LANES;

/// Taps of the kernel, and the three among them weighted 2 (every combination of 3 of 9).
pub const KERNEL_LENGTH: usize = 9;
pub const KERNELS: usize = 84;

/// The three 2-weighted taps of each of the 84 kernels, in the reference's (lexicographic) order.
pub fn kernel_taps() -> [[usize; 3]; KERNELS] {
    let mut taps = [[0; 3]; KERNELS];
    let mut n = 0;
    for a in 0..KERNEL_LENGTH {
        for b in a + 1..KERNEL_LENGTH {
            for c in b + 1..KERNEL_LENGTH {
                taps[n] = [a, b, c];
                n += 1;
            }
        }
    }
    taps
}

/// A fitted MiniRocket transform.
#[derive(Debug, Clone, PartialEq)]
pub struct MiniRocket {
    pub input_length: usize,
    pub channels: usize,
    pub dilations: Vec<usize>,
    /// Features (biases) of each kernel at each dilation.
    pub features_per_dilation: Vec<usize>,
    /// Per (dilation, kernel) combination, in that order: how many channels it sums...
    pub channels_per_combination: Vec<usize>,
    /// ...and which, all combinations one after another.
    pub channel_indices: Vec<usize>,
    /// One per feature.
    pub biases: Vec<f32>,
}

/// The reference `_fit_dilations`: up to `max_dilations` dilations spread exponentially up to
/// the longest that fits, with the features of a kernel shared out between them.
#[expect(
    clippy::expect_used,
    reason = "the match arm holds only when a count was pushed"
)]
pub fn fit_dilations(input_length: usize, features: usize, max_dilations: usize) -> (Vec<usize>, Vec<usize>) {
    let per_kernel = (features / KERNELS).max(1);
    let true_max = per_kernel.min(max_dilations).max(1);
    let multiplier = per_kernel as f64 / true_max as f64;
    let max_exponent = ((input_length.max(2) - 1) as f64 / (KERNEL_LENGTH - 1) as f64)
        .log2()
        .max(0.0);
    let mut dilations: Vec<usize> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    for i in 0..true_max {
        // numpy's logspace(0, max_exponent, true_max, base = 2), truncated to integers; its
        // linspace steps by `stop / (n - 1)` and ends exactly on `stop`.
        let exponent = if i + 1 == true_max && true_max > 1 {
            max_exponent
        } else if true_max == 1 {
            0.0
        } else {
            i as f64 * (max_exponent / (true_max - 1) as f64)
        };
        let d = 2f64.powf(exponent) as usize;
        match dilations.last() {
            Some(&last) if last == d => *counts.last_mut().expect("a count per dilation") += 1,
            _ => {
                dilations.push(d);
                counts.push(1);
            }
        }
    }
    let mut per_dilation: Vec<usize> = counts.iter().map(|&c| (c as f64 * multiplier) as usize).collect();
    let mut remainder = per_kernel - per_dilation.iter().sum::<usize>();
    let mut i = 0;
    while remainder > 0 {
        per_dilation[i] += 1;
        remainder -= 1;
        i = (i + 1) % per_dilation.len();
    }
    (dilations, per_dilation)
}

/// The reference's low-discrepancy quantiles: the fractional parts of `i * golden ratio`.
pub fn quantiles(count: usize) -> Vec<f64> {
    let phi = (5f64.sqrt() + 1.0) / 2.0;
    (1..=count).map(|i| (i as f64 * phi) % 1.0).collect()
}

/// numpy's default (linear) quantile of sorted values.
fn quantile(sorted: &[f32], q: f64) -> f32 {
    let position = q * (sorted.len() - 1) as f64;
    let below = position.floor() as usize;
    let above = (below + 1).min(sorted.len() - 1);
    let fraction = position - below as f64;
    (f64::from(sorted[below]) + fraction * (f64::from(sorted[above]) - f64::from(sorted[below]))) as f32
}

/// One window's convolutions at one dilation, ready to be combined per kernel. The window is
/// laid out once ([`DilatedWindow::load`]), channel by channel with the zeros the largest
/// dilation needs on each side, so that each dilation only sums its taps
/// ([`DilatedWindow::at_dilation`]). The buffers are sized for the largest dilation and reused.
struct DilatedWindow {
    length: usize,
    channels: usize,
    dilation: usize,
    /// Zeros each side of a channel's series: `4 * ` the largest dilation.
    max_pad: usize,
    /// Per channel: the sum of the nine -1 taps at every position, at `dilation`.
    alpha: Vec<f32>,
    /// Per channel: 3x the series, with `max_pad` zeros each side.
    gamma: Vec<f32>,
    /// Per channel: the negated series, with `max_pad` zeros each side.
    negated: Vec<f32>,
}

impl DilatedWindow {
    fn with_capacity(length: usize, channels: usize, max_dilation: usize) -> Self {
        let max_pad = (KERNEL_LENGTH / 2) * max_dilation;
        let padded = length + 2 * max_pad;
        Self {
            length,
            channels,
            dilation: 0,
            max_pad,
            alpha: vec![0f32; channels * length],
            gamma: vec![0f32; channels * padded],
            negated: vec![0f32; channels * padded],
        }
    }

    fn padded_length(&self) -> usize {
        self.length + 2 * self.max_pad
    }

    /// Lays out `window` (time-major `length x channels`) channel by channel.
    #[inline(always)]
    fn load(&mut self, window: &[f32]) {
        let (length, channels, pad, padded) =
            (self.length, self.channels, self.max_pad, self.padded_length());
        for c in 0..channels {
            let gamma = &mut self.gamma[c * padded..(c + 1) * padded];
            let negated = &mut self.negated[c * padded..(c + 1) * padded];
            for t in 0..length {
                let x = window[t * channels + c];
                negated[pad + t] = -x;
                gamma[pad + t] = x + x + x;
            }
        }
    }

    /// Computes the loaded window's sums at `dilation` (at most the capacity's).
    #[inline(always)]
    fn at_dilation(&mut self, dilation: usize) {
        let (length, padded) = (self.length, self.padded_length());
        // Where this dilation's padded series starts within the laid-out one.
        let start = self.max_pad - (KERNEL_LENGTH / 2) * dilation;
        self.dilation = dilation;
        for c in 0..self.channels {
            let negated = &self.negated[c * padded + start..(c + 1) * padded];
            let a = &mut self.alpha[c * length..(c + 1) * length];
            let middle = (KERNEL_LENGTH / 2) * dilation;
            a.copy_from_slice(&negated[middle..middle + length]);
            // The middle tap is already in; add the four before and the four after it.
            for j in (0..KERNEL_LENGTH).filter(|&j| j != KERNEL_LENGTH / 2) {
                for (out, &v) in a.iter_mut().zip(&negated[j * dilation..j * dilation + length]) {
                    *out += v;
                }
            }
        }
    }

    /// [`DilatedWindow::load`] then [`DilatedWindow::at_dilation`].
    fn prepare(&mut self, window: &[f32], dilation: usize) {
        self.load(window);
        self.at_dilation(dilation);
    }

    /// The convolution of kernel `taps`, summed over `channels`, into `out`. Written with
    /// explicit vectors, a block of outputs summed over the channels in registers: the plain
    /// loop, channels outermost, stored and reloaded every output once per channel (and the
    /// compiler left it scalar once the buffers were reused). The adds keep the plain loop's
    /// order, so the values are the same bits.
    #[inline(always)]
    fn combine<S: Simd>(&self, s: S, taps: [usize; 3], channels: &[usize], out: &mut [f32]) {
        let (l, d, p) = (self.length, self.dilation, self.padded_length());
        let start = self.max_pad - (KERNEL_LENGTH / 2) * d;
        let lanes = core::mem::size_of::<S::f32s>() / core::mem::size_of::<f32>();
        let vectors = l / lanes;
        let sources = |c: usize| {
            let g = &self.gamma[c * p + start..(c + 1) * p];
            let [g0, g1, g2] = taps.map(|tap| &g[tap * d..tap * d + l]);
            [&self.alpha[c * l..(c + 1) * l], g0, g1, g2]
        };
        let (out_head, out_tail) = S::as_mut_simd_f32s(out);
        let mut start = 0;
        while start < vectors {
            let out = &mut out_head[start..];
            start += match vectors - start {
                1 => self.combine_block::<S, 1>(s, channels, &sources, start, out),
                2 => self.combine_block::<S, 2>(s, channels, &sources, start, out),
                3 => self.combine_block::<S, 3>(s, channels, &sources, start, out),
                _ => self.combine_block::<S, COMBINE_BLOCK>(s, channels, &sources, start, out),
            };
        }
        out_tail.fill(0.0);
        for &c in channels {
            let [a, g0, g1, g2] = sources(c).map(|x| S::as_simd_f32s(x).1);
            for (i, o) in out_tail.iter_mut().enumerate() {
                *o += a[i] + g0[i] + g1[i] + g2[i];
            }
        }
    }

    /// `N` output vectors from vector `start` on, summed over `channels` in registers (a
    /// fixed `N`, so that the accumulators are registers, not a stack array); returns `N`.
    #[inline(always)]
    fn combine_block<'a, S: Simd, const N: usize>(
        &self,
        s: S,
        channels: &[usize],
        sources: &impl Fn(usize) -> [&'a [f32]; 4],
        start: usize,
        out: &mut [S::f32s],
    ) -> usize {
        let mut acc = [s.splat_f32s(0.0); N];
        for &c in channels {
            let [a, g0, g1, g2] = sources(c).map(|x| S::as_simd_f32s(x).0);
            for (i, acc) in acc.iter_mut().enumerate() {
                let t = start + i;
                *acc = s.add_f32s(
                    *acc,
                    s.add_f32s(s.add_f32s(s.add_f32s(a[t], g0[t]), g1[t]), g2[t]),
                );
            }
        }
        out[..N].copy_from_slice(&acc);
        N
    }
}

/// Output vectors of a kernel summed over its channels at once (4 accumulators and 4 loads in
/// flight per channel).
const COMBINE_BLOCK: usize = 4;

/// Biases compared in one pass over a convolution: each vector of it is loaded once for this
/// many counts, which stay in registers. Four wastes little on the dilations with 3 biases,
/// the commonest at 10,000 features (the reference's split is 30, 15, 12, 8 and then 4s and 3s).
const BIAS_BLOCK: usize = 4;

/// `counts[i]` = how many of `values` exceed `biases[i]` (the PPV's numerators).
#[inline(always)]
fn count_above<S: Simd>(s: S, values: &[f32], biases: &[f32], counts: &mut [u32]) {
    for (biases, counts) in biases.chunks(BIAS_BLOCK).zip(counts.chunks_mut(BIAS_BLOCK)) {
        match biases.len() {
            1 => count_block::<S, 1>(s, values, biases, counts),
            2 => count_block::<S, 2>(s, values, biases, counts),
            3 => count_block::<S, 3>(s, values, biases, counts),
            _ => count_block::<S, BIAS_BLOCK>(s, values, biases, counts),
        }
    }
}

#[inline(always)]
fn count_block<S: Simd, const N: usize>(s: S, values: &[f32], biases: &[f32], counts: &mut [u32]) {
    let (head, tail) = S::as_simd_f32s(values);
    let bias: [S::f32s; N] = core::array::from_fn(|i| s.splat_f32s(biases[i]));
    let (one, zero) = (s.splat_u32s(1), s.splat_u32s(0));
    let mut above = [zero; N];
    for &v in head {
        for i in 0..N {
            above[i] = s.add_u32s(
                above[i],
                s.select_u32s(s.greater_than_f32s(v, bias[i]), one, zero),
            );
        }
    }
    let lanes = core::mem::size_of::<S::u32s>() / core::mem::size_of::<u32>();
    for i in 0..N {
        let mut per_lane = [0u32; MAX_LANES];
        S::as_mut_simd_u32s(&mut per_lane[..lanes]).0[0] = above[i];
        counts[i] =
            per_lane.iter().sum::<u32>() + tail.iter().map(|&v| u32::from(v > biases[i])).sum::<u32>();
    }
}

impl MiniRocket {
    /// Fits dilations, channel combinations and biases on `windows` (z-scored, row-major
    /// `count x length x channels`), for about `features` features (a multiple of 84).
    pub fn fit(windows: &[f32], shape: (usize, usize), features: usize, seed: u64) -> Result<Self, String> {
        let (length, channels) = shape;
        let per_window = length * channels;
        if per_window == 0 || windows.is_empty() || !windows.len().is_multiple_of(per_window) {
            return Err(format!(
                "{} values are no whole number of {length} x {channels} windows",
                windows.len()
            ));
        }
        if length < KERNEL_LENGTH {
            return Err(format!(
                "windows of {length} steps, MiniRocket needs at least {KERNEL_LENGTH}"
            ));
        }
        let count = windows.len() / per_window;
        let (dilations, features_per_dilation) = fit_dilations(length, features, 32);
        let mut noise = Noise::new(seed, 0x4d52);
        let combinations = KERNELS * dilations.len();
        let max_channels = channels.min(KERNEL_LENGTH);
        let max_exponent = ((max_channels + 1) as f64).log2();
        let channels_per_combination: Vec<usize> = (0..combinations)
            .map(|_| (2f64.powf(noise.uniform(0.0, max_exponent)) as usize).clamp(1, max_channels))
            .collect();
        let mut channel_indices = Vec::with_capacity(channels_per_combination.iter().sum());
        for &n in &channels_per_combination {
            let mut all: Vec<usize> = (0..channels).collect();
            noise.shuffle(&mut all);
            channel_indices.extend_from_slice(&all[..n]);
        }
        let mut model = Self {
            input_length: length,
            channels,
            dilations,
            features_per_dilation,
            channels_per_combination,
            channel_indices,
            biases: Vec::new(),
        };
        let quantiles = quantiles(model.feature_count());
        let taps = kernel_taps();
        let mut convolution = vec![0f32; length];
        let mut dilated = DilatedWindow::with_capacity(length, channels, model.max_dilation());
        let mut combination_start = 0;
        for (d, &dilation) in model.dilations.iter().enumerate() {
            for (kernel, &kernel_taps) in taps.iter().enumerate() {
                let combination = d * KERNELS + kernel;
                let n = model.channels_per_combination[combination];
                let chosen = &model.channel_indices[combination_start..combination_start + n];
                combination_start += n;
                let example = noise.index(count);
                let window = &windows[example * per_window..(example + 1) * per_window];
                dilated.prepare(window, dilation);
                dilated.combine(pulp::Scalar::new(), kernel_taps, chosen, &mut convolution);
                convolution.sort_by(f32::total_cmp);
                let start = model.biases.len();
                for q in &quantiles[start..start + model.features_per_dilation[d]] {
                    model.biases.push(quantile(&convolution, *q));
                }
            }
        }
        Ok(model)
    }

    pub fn feature_count(&self) -> usize {
        KERNELS * self.features_per_dilation.iter().sum::<usize>()
    }

    /// Checks the arrays agree (a model file may be corrupt).
    pub fn validate(&self) -> Result<(), String> {
        let combinations = KERNELS * self.dilations.len();
        if self.features_per_dilation.len() != self.dilations.len()
            || self.channels_per_combination.len() != combinations
        {
            return Err(format!(
                "{} dilations, {} feature counts, {} channel combinations (expected {combinations})",
                self.dilations.len(),
                self.features_per_dilation.len(),
                self.channels_per_combination.len()
            ));
        }
        if self.channel_indices.len() != self.channels_per_combination.iter().sum::<usize>()
            || self.channel_indices.iter().any(|&c| c >= self.channels)
        {
            return Err(format!(
                "channel indices do not fit {} channels in the combinations given",
                self.channels
            ));
        }
        if let Some(&d) = self
            .dilations
            .iter()
            .find(|&&d| d == 0 || (KERNEL_LENGTH - 1) * d >= self.input_length)
        {
            return Err(format!(
                "dilation {d} does not fit windows of {}",
                self.input_length
            ));
        }
        if self.biases.len() != self.feature_count() {
            return Err(format!(
                "{} biases for {} features",
                self.biases.len(),
                self.feature_count()
            ));
        }
        Ok(())
    }

    fn max_dilation(&self) -> usize {
        self.dilations.iter().copied().max().unwrap_or(1)
    }

    /// The features of one z-scored window, handed to `sink` as (feature index, value) in
    /// order.
    #[inline(always)]
    pub fn transform<S: Simd>(&self, s: S, window: &[f32], sink: &mut impl FnMut(usize, f32)) {
        let length = self.input_length;
        let taps = kernel_taps();
        let mut convolution = vec![0f32; length];
        let mut dilated = DilatedWindow::with_capacity(length, self.channels, self.max_dilation());
        let most_biases = self.features_per_dilation.iter().copied().max().unwrap_or(0);
        let mut counts = vec![0u32; most_biases];
        let mut feature = 0;
        let mut combination_start = 0;
        dilated.load(window);
        for (d, &dilation) in self.dilations.iter().enumerate() {
            dilated.at_dilation(dilation);
            let padding = (KERNEL_LENGTH - 1) * dilation / 2;
            let biases_here = self.features_per_dilation[d];
            for (kernel, &kernel_taps) in taps.iter().enumerate() {
                let n = self.channels_per_combination[d * KERNELS + kernel];
                let chosen = &self.channel_indices[combination_start..combination_start + n];
                combination_start += n;
                dilated.combine(s, kernel_taps, chosen, &mut convolution);
                // The reference alternates, by dilation and kernel, between the whole
                // convolution and the part computed without padding.
                let measured = if (d + kernel) % 2 == 0 {
                    &convolution[..]
                } else {
                    &convolution[padding..length - padding]
                };
                let counts = &mut counts[..biases_here];
                count_above(s, measured, &self.biases[feature..feature + biases_here], counts);
                for &positive in counts.iter() {
                    sink(feature, positive as f32 / measured.len() as f32);
                    feature += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_84_kernels() {
        let taps = kernel_taps();
        assert_eq!(taps[0], [0, 1, 2]);
        assert_eq!(taps[83], [6, 7, 8]);
        assert_eq!(taps[1], [0, 1, 3]);
    }

    #[test]
    fn dilations_as_the_reference_chooses_them() {
        // Checked against the reference's _fit_dilations(160, 10_000, 32): 119 features per
        // kernel over dilations floor(2^linspace(0, log2(159 / 8), 32)).
        let (dilations, per) = fit_dilations(160, 10_000, 32);
        assert_eq!(
            dilations,
            vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 16, 18, 19]
        );
        assert_eq!(per, vec![30, 15, 12, 8, 8, 8, 4, 4, 4, 4, 4, 3, 3, 3, 3, 3, 3]);
        let q = quantiles(3);
        assert!((q[0] - 0.618_033_988_749_895).abs() < 1e-12);
        assert!((q[1] - 0.236_067_977_499_79).abs() < 1e-9);
    }

    #[test]
    fn a_hand_checked_convolution() {
        // One channel, dilation 1, the series 0..9 (a single position in the middle sees all
        // nine taps). Kernel 0 weights taps 0, 1, 2 by 2 and the rest by -1.
        let window: Vec<f32> = (0..9).map(|v| v as f32).collect();
        let mut dilated = DilatedWindow::with_capacity(9, 1, 1);
        dilated.prepare(&window, 1);
        let mut out = vec![0.0; 9];
        dilated.combine(pulp::Scalar::new(), [0, 1, 2], &[0], &mut out);
        // Position 4: 2 (0 + 1 + 2) - (3 + ... + 8) = 6 - 33 = -27.
        assert_eq!(out[4], -27.0);
        // Position 0 sees x0..x4 at taps 4..8 (all -1): -(0 + 1 + 2 + 3 + 4) = -10.
        assert_eq!(out[0], -10.0);
        // Position 8 sees x4..x8 at taps 0..4: 2 (4 + 5 + 6) - (7 + 8) = 15.
        assert_eq!(out[8], 15.0);
    }

    /// A window laid out once for the largest dilation gives every smaller dilation the
    /// convolutions it gives laid out for that dilation alone.
    #[test]
    fn one_layout_serves_every_dilation() {
        let mut noise = Noise::new(5, 5);
        let (length, channels) = (40, 3);
        let window: Vec<f32> = (0..length * channels).map(|_| noise.normal() as f32).collect();
        let mut shared = DilatedWindow::with_capacity(length, channels, 4);
        shared.load(&window);
        for dilation in [1, 2, 3, 4] {
            shared.at_dilation(dilation);
            let mut alone = DilatedWindow::with_capacity(length, channels, dilation);
            alone.prepare(&window, dilation);
            for taps in [[0, 1, 2], [2, 4, 8], [6, 7, 8]] {
                let (mut a, mut b) = (vec![0f32; length], vec![1f32; length]);
                shared.combine(pulp::Scalar::new(), taps, &[2, 0], &mut a);
                alone.combine(pulp::Scalar::new(), taps, &[2, 0], &mut b);
                assert_eq!(a, b, "dilation {dilation}, taps {taps:?}");
            }
        }
    }

    /// `combine` on one instruction set.
    struct Combine<'a>(&'a DilatedWindow, [usize; 3], &'a [usize]);

    impl pulp::WithSimd for Combine<'_> {
        type Output = Vec<f32>;

        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) -> Vec<f32> {
            let mut out = vec![f32::NAN; self.0.length];
            self.0.combine(s, self.1, self.2, &mut out);
            out
        }
    }

    #[test]
    fn blocked_combination_is_the_bits_of_the_channels_outermost_loop() {
        // Lengths with several blocks, a partial block and a partial vector at every width.
        let mut noise = Noise::new(4, 4);
        for length in [9, 40, 81, 160] {
            let channels = 5;
            let window: Vec<f32> = (0..length * channels).map(|_| noise.normal() as f32).collect();
            let mut dilated = DilatedWindow::with_capacity(length, channels, 1);
            dilated.prepare(&window, 1);
            let (taps, chosen) = ([1, 4, 8], [3, 0, 4]);
            let plain: Vec<f32> = (0..length)
                .map(|t| {
                    let mut o = 0f32;
                    for &c in &chosen {
                        let g = |tap: usize| dilated.gamma[c * dilated.padded_length() + tap + t];
                        o += dilated.alpha[c * length + t] + g(taps[0]) + g(taps[1]) + g(taps[2]);
                    }
                    o
                })
                .collect();
            let work = || Combine(&dilated, taps, &chosen);
            assert_eq!(pulp::Simd::vectorize(pulp::Scalar::new(), work()), plain);
            #[cfg(target_arch = "x86_64")]
            {
                if let Some(v3) = pulp::x86::V3::try_new() {
                    assert_eq!(pulp::Simd::vectorize(v3, work()), plain, "AVX2, {length} steps");
                }
                if let Some(v4) = pulp::x86::V4::try_new() {
                    assert_eq!(
                        pulp::Simd::vectorize(v4, work()),
                        plain,
                        "AVX-512, {length} steps"
                    );
                }
            }
        }
    }

    /// `count_above` on one instruction set.
    struct CountAbove<'a>(&'a [f32], &'a [f32]);

    impl pulp::WithSimd for CountAbove<'_> {
        type Output = Vec<u32>;

        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) -> Vec<u32> {
            let mut counts = vec![u32::MAX; self.1.len()];
            count_above(s, self.0, self.1, &mut counts);
            counts
        }
    }

    #[test]
    fn blocked_counts_are_the_plain_counts_on_every_instruction_set() {
        // Lengths with and without a partial vector at 4, 8 and 16 lanes, and bias counts that
        // leave every remainder of the block; values that equal a bias are not above it.
        let mut noise = Noise::new(9, 9);
        let values: Vec<f32> = (0..160)
            .map(|_| (noise.normal() * 4.0).round() as f32 / 4.0)
            .collect();
        for length in [1, 7, 8, 15, 16, 17, 95, 152, 160] {
            for biases in 1..=11 {
                let biases = values[..biases].to_vec();
                let values = &values[160 - length..];
                let plain: Vec<u32> = biases
                    .iter()
                    .map(|&b| values.iter().filter(|&&v| v > b).count() as u32)
                    .collect();
                let work = || CountAbove(values, &biases);
                assert_eq!(pulp::Simd::vectorize(pulp::Scalar::new(), work()), plain);
                #[cfg(target_arch = "x86_64")]
                {
                    if let Some(v3) = pulp::x86::V3::try_new() {
                        assert_eq!(pulp::Simd::vectorize(v3, work()), plain, "AVX2, {length} values");
                    }
                    if let Some(v4) = pulp::x86::V4::try_new() {
                        assert_eq!(
                            pulp::Simd::vectorize(v4, work()),
                            plain,
                            "AVX-512, {length} values"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn fitted_biases_split_the_training_convolutions() {
        let (length, channels, count) = (40, 3, 20);
        let mut noise = Noise::new(1, 1);
        let windows: Vec<f32> = (0..length * channels * count)
            .map(|_| noise.normal() as f32)
            .collect();
        let model = MiniRocket::fit(&windows, (length, channels), 840, 5).unwrap();
        model.validate().unwrap();
        assert_eq!(model.feature_count(), 840);
        assert_eq!(
            model,
            MiniRocket::fit(&windows, (length, channels), 840, 5).unwrap()
        );
        // PPV features are proportions, and over training windows their mean is near the
        // quantile they were cut at (1 - q on average = 1/2).
        let mut sum = 0.0;
        let mut values = 0;
        for w in windows.chunks(length * channels) {
            model.transform(pulp::Scalar::new(), w, &mut |_, v| {
                assert!((0.0..=1.0).contains(&v));
                sum += f64::from(v);
                values += 1;
            });
        }
        assert_eq!(values, 840 * count);
        let mean = sum / values as f64;
        assert!((0.35..0.65).contains(&mean), "mean PPV {mean}");
    }
}
