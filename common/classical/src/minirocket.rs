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

use common::synthetic::random::Noise;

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

/// One window's convolutions at one dilation, ready to be combined per kernel.
struct DilatedWindow {
    length: usize,
    dilation: usize,
    /// Per channel: the sum of the nine -1 taps at every position.
    alpha: Vec<f32>,
    /// Per channel: 3x the series, with `4 * dilation` zeros each side.
    gamma: Vec<f32>,
    padded_length: usize,
}

impl DilatedWindow {
    #[inline(always)]
    fn new(window: &[f32], length: usize, channels: usize, dilation: usize) -> Self {
        let pad = (KERNEL_LENGTH / 2) * dilation;
        let padded_length = length + 2 * pad;
        let mut negated = vec![0f32; padded_length];
        let mut gamma = vec![0f32; channels * padded_length];
        let mut alpha = vec![0f32; channels * length];
        for c in 0..channels {
            for t in 0..length {
                let x = window[t * channels + c];
                negated[pad + t] = -x;
                gamma[c * padded_length + pad + t] = x + x + x;
            }
            let a = &mut alpha[c * length..(c + 1) * length];
            a.copy_from_slice(&negated[pad..pad + length]);
            // The middle tap is already in; add the four before and the four after it.
            for j in (0..KERNEL_LENGTH).filter(|&j| j != KERNEL_LENGTH / 2) {
                for (out, &v) in a.iter_mut().zip(&negated[j * dilation..j * dilation + length]) {
                    *out += v;
                }
            }
        }
        Self {
            length,
            dilation,
            alpha,
            gamma,
            padded_length,
        }
    }

    /// The convolution of kernel `taps`, summed over `channels`, into `out`.
    #[inline(always)]
    fn combine(&self, taps: [usize; 3], channels: &[usize], out: &mut [f32]) {
        let (l, d, p) = (self.length, self.dilation, self.padded_length);
        out.fill(0.0);
        for &c in channels {
            let alpha = &self.alpha[c * l..(c + 1) * l];
            let g = &self.gamma[c * p..(c + 1) * p];
            let (g0, g1, g2) = (
                &g[taps[0] * d..taps[0] * d + l],
                &g[taps[1] * d..taps[1] * d + l],
                &g[taps[2] * d..taps[2] * d + l],
            );
            for t in 0..l {
                out[t] += alpha[t] + g0[t] + g1[t] + g2[t];
            }
        }
    }
}

impl MiniRocket {
    /// Fits dilations, channel combinations and biases on `windows` (z-scored, row-major
    /// `count x length x channels`), for about `features` features (a multiple of 84).
    pub fn fit(windows: &[f32], shape: (usize, usize), features: usize, seed: u64) -> Result<Self, String> {
        let (length, channels) = shape;
        let per_window = length * channels;
        if per_window == 0 || windows.is_empty() || windows.len() % per_window != 0 {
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
        let mut combination_start = 0;
        for (d, &dilation) in model.dilations.iter().enumerate() {
            for (kernel, &kernel_taps) in taps.iter().enumerate() {
                let combination = d * KERNELS + kernel;
                let n = model.channels_per_combination[combination];
                let chosen = &model.channel_indices[combination_start..combination_start + n];
                combination_start += n;
                let example = noise.index(count);
                let window = &windows[example * per_window..(example + 1) * per_window];
                DilatedWindow::new(window, length, channels, dilation).combine(
                    kernel_taps,
                    chosen,
                    &mut convolution,
                );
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

    /// The features of one z-scored window, handed to `sink` as (feature index, value) in
    /// order.
    #[inline(always)]
    pub fn transform(&self, window: &[f32], sink: &mut impl FnMut(usize, f32)) {
        let length = self.input_length;
        let taps = kernel_taps();
        let mut convolution = vec![0f32; length];
        let mut feature = 0;
        let mut combination_start = 0;
        for (d, &dilation) in self.dilations.iter().enumerate() {
            let dilated = DilatedWindow::new(window, length, self.channels, dilation);
            let padding = (KERNEL_LENGTH - 1) * dilation / 2;
            for (kernel, &kernel_taps) in taps.iter().enumerate() {
                let n = self.channels_per_combination[d * KERNELS + kernel];
                let chosen = &self.channel_indices[combination_start..combination_start + n];
                combination_start += n;
                dilated.combine(kernel_taps, chosen, &mut convolution);
                // The reference alternates, by dilation and kernel, between the whole
                // convolution and the part computed without padding.
                let measured = if (d + kernel) % 2 == 0 {
                    &convolution[..]
                } else {
                    &convolution[padding..length - padding]
                };
                for &bias in &self.biases[feature..feature + self.features_per_dilation[d]] {
                    let positive: u32 = measured.iter().map(|&v| u32::from(v > bias)).sum();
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
        let dilated = DilatedWindow::new(&window, 9, 1, 1);
        let mut out = vec![0.0; 9];
        dilated.combine([0, 1, 2], &[0], &mut out);
        // Position 4: 2 (0 + 1 + 2) - (3 + ... + 8) = 6 - 33 = -27.
        assert_eq!(out[4], -27.0);
        // Position 0 sees x0..x4 at taps 4..8 (all -1): -(0 + 1 + 2 + 3 + 4) = -10.
        assert_eq!(out[0], -10.0);
        // Position 8 sees x4..x8 at taps 0..4: 2 (4 + 5 + 6) - (7 + 8) = 15.
        assert_eq!(out[8], 15.0);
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
            model.transform(w, &mut |_, v| {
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
