//! ROCKET (Dempster et al., 2020): random convolution kernels, two features each (the
//! proportion of positive values and the maximum of the convolution), applied to every channel
//! separately and the features concatenated, as the HAPTR2 paper ran it (SPEC 4.6).
//!
//! Kernels as the reference `generate_kernels`: length from {7, 9, 11}, weights N(0, 1) minus
//! their mean, bias U(-1, 1), dilation `floor(2^U(0, log2((L - 1) / (length - 1))))`, padding
//! `(length - 1) * dilation / 2` with probability 1/2, else none. Drawn from a seeded ChaCha
//! stream, so the same seed gives the same kernels everywhere.
//!
//! Written by hand: no Rust crate implements ROCKET. The convolution loops run over output
//! positions innermost so that the compiler vectorises them (see [`crate::simd`]).

use common::synthetic::random::Noise;

/// The candidate kernel lengths.
pub const KERNEL_LENGTHS: [usize; 3] = [7, 9, 11];

/// A set of random kernels for windows of one length.
#[derive(Debug, Clone, PartialEq)]
pub struct RocketKernels {
    pub input_length: usize,
    /// Per kernel: length, dilation, padding (each side) and bias.
    pub lengths: Vec<usize>,
    pub dilations: Vec<usize>,
    pub paddings: Vec<usize>,
    pub biases: Vec<f32>,
    /// All weights, kernel after kernel.
    pub weights: Vec<f32>,
}

impl RocketKernels {
    /// `count` kernels for windows of `input_length` steps.
    pub fn generate(count: usize, input_length: usize, seed: u64) -> Self {
        let mut noise = Noise::new(seed, 0x0c7e);
        let mut kernels = Self {
            input_length,
            lengths: Vec::with_capacity(count),
            dilations: Vec::with_capacity(count),
            paddings: Vec::with_capacity(count),
            biases: Vec::with_capacity(count),
            weights: Vec::new(),
        };
        for _ in 0..count {
            let length = KERNEL_LENGTHS[noise.index(KERNEL_LENGTHS.len())];
            let weights: Vec<f64> = (0..length).map(|_| noise.normal()).collect();
            let mean = weights.iter().sum::<f64>() / length as f64;
            kernels.weights.extend(weights.iter().map(|w| (w - mean) as f32));
            kernels.biases.push(noise.uniform(-1.0, 1.0) as f32);
            let max_exponent = ((input_length.max(2) - 1) as f64 / (length - 1) as f64)
                .log2()
                .max(0.0);
            let dilation = (2f64.powf(noise.uniform(0.0, max_exponent)) as usize).max(1);
            kernels.dilations.push(dilation);
            let padding = if noise.chance(0.5) {
                (length - 1) * dilation / 2
            } else {
                0
            };
            kernels.paddings.push(padding);
            kernels.lengths.push(length);
        }
        kernels
    }

    pub fn count(&self) -> usize {
        self.lengths.len()
    }

    /// Features per channel (two per kernel).
    pub fn features_per_channel(&self) -> usize {
        2 * self.count()
    }

    /// Checks the arrays agree (a model file may be corrupt).
    pub fn validate(&self) -> Result<(), String> {
        let n = self.count();
        if self.dilations.len() != n || self.paddings.len() != n || self.biases.len() != n {
            return Err(format!(
                "{n} kernel lengths, {} dilations, {} paddings, {} biases",
                self.dilations.len(),
                self.paddings.len(),
                self.biases.len()
            ));
        }
        if self.weights.len() != self.lengths.iter().sum::<usize>() {
            return Err(format!(
                "{} kernel weights for kernel lengths summing to {}",
                self.weights.len(),
                self.lengths.iter().sum::<usize>()
            ));
        }
        for k in 0..n {
            let (length, dilation, padding) = (self.lengths[k], self.dilations[k], self.paddings[k]);
            // The reference keeps the span inside the window and pads by half of it at most.
            let span = length.saturating_sub(1) * dilation;
            if length == 0 || dilation == 0 || span >= self.input_length || 2 * padding > span {
                return Err(format!(
                    "kernel {k}: length {length}, dilation {dilation}, padding {padding} do not fit windows of {}",
                    self.input_length
                ));
            }
        }
        Ok(())
    }

    /// The features of one z-scored window (row-major `length x channels`), handed to `sink` as
    /// (feature index, value) in order: channel after channel, per kernel (PPV, max).
    #[inline(always)]
    pub fn transform(&self, window: &[f32], channels: usize, sink: &mut impl FnMut(usize, f32)) {
        let length = self.input_length;
        // Paddings are below `length` (see `validate`): pad every series by `length` zeros each
        // side once, so that the inner loops need no bounds logic; no output is longer than
        // the window.
        let mut padded = vec![0f32; 3 * length];
        let mut output = vec![0f32; length];
        let mut feature = 0;
        for channel in 0..channels {
            for (t, value) in padded[length..2 * length].iter_mut().enumerate() {
                *value = window[t * channels + channel];
            }
            let mut weights_start = 0;
            for k in 0..self.count() {
                let (kernel_length, dilation, padding) =
                    (self.lengths[k], self.dilations[k], self.paddings[k]);
                let weights = &self.weights[weights_start..weights_start + kernel_length];
                weights_start += kernel_length;
                let outputs = length + 2 * padding - (kernel_length - 1) * dilation;
                let out = &mut output[..outputs];
                out.fill(self.biases[k]);
                // Output t reads input t - padding + j * dilation.
                let first = length - padding;
                for (j, &w) in weights.iter().enumerate() {
                    let source = &padded[first + j * dilation..first + j * dilation + outputs];
                    for (o, &x) in out.iter_mut().zip(source) {
                        *o += w * x;
                    }
                }
                let positive: u32 = out.iter().map(|&v| u32::from(v > 0.0)).sum();
                let max = max_of(out);
                sink(feature, positive as f32 / outputs as f32);
                sink(feature + 1, max);
                feature += 2;
            }
        }
    }
}

/// The maximum of `values`, kept in 8 independent lanes: the compiler does not vectorise a
/// float max folded in one chain (it keeps the order of float operations), but max is exact,
/// so any order gives the same value.
#[inline(always)]
fn max_of(values: &[f32]) -> f32 {
    let mut lanes = [f32::NEG_INFINITY; 8];
    let chunks = values.chunks_exact(8);
    let tail = chunks
        .remainder()
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    for chunk in chunks {
        for (lane, &v) in lanes.iter_mut().zip(chunk) {
            *lane = lane.max(v);
        }
    }
    lanes.into_iter().fold(tail, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_kernel(
        weights: Vec<f32>,
        bias: f32,
        dilation: usize,
        padding: usize,
        input_length: usize,
    ) -> RocketKernels {
        RocketKernels {
            input_length,
            lengths: vec![weights.len()],
            dilations: vec![dilation],
            paddings: vec![padding],
            biases: vec![bias],
            weights,
        }
    }

    fn features(kernels: &RocketKernels, window: &[f32], channels: usize) -> Vec<f32> {
        let mut out = vec![f32::NAN; kernels.features_per_channel() * channels];
        kernels.transform(window, channels, &mut |i, v| out[i] = v);
        out
    }

    #[test]
    fn a_hand_checked_convolution() {
        // Weights [1, -1], dilation 2, no padding, on [0, 1, 3, 6, 10]: outputs
        // x0 - x2 = -3, x1 - x3 = -5, x2 - x4 = -7, plus bias 4: [1, -1, -3].
        let k = one_kernel(vec![1.0, -1.0], 4.0, 2, 0, 5);
        k.validate().unwrap();
        assert_eq!(features(&k, &[0.0, 1.0, 3.0, 6.0, 10.0], 1), vec![1.0 / 3.0, 1.0]);
        // With padding 1 each side (zeros): outputs at t = -1..=3 read x[t-1] - x[t+1]:
        // 0 - 1, 0 - 3, 1 - 6, 3 - 10, 6 - 0, plus bias 0: [-1, -3, -5, -7, 6].
        let k = one_kernel(vec![1.0, -1.0], 0.0, 2, 1, 5);
        assert_eq!(features(&k, &[0.0, 1.0, 3.0, 6.0, 10.0], 1), vec![1.0 / 5.0, 6.0]);
    }

    #[test]
    fn the_lane_wise_maximum_is_the_maximum() {
        let values: Vec<f32> = (0..37).map(|i| ((i * 17) % 23) as f32 - 11.0).collect();
        for n in [0, 1, 7, 8, 9, 16, 37] {
            let expected = values[..n].iter().copied().fold(f32::NEG_INFINITY, f32::max);
            assert_eq!(max_of(&values[..n]), expected, "{n} values");
        }
    }

    #[test]
    fn channels_are_transformed_separately_and_concatenated() {
        let k = one_kernel(vec![1.0], 0.0, 1, 0, 3);
        // Two channels interleaved: channel 0 = [1, -2, 3], channel 1 = [-1, -1, -5].
        let f = features(&k, &[1.0, -1.0, -2.0, -1.0, 3.0, -5.0], 2);
        assert_eq!(f, vec![2.0 / 3.0, 3.0, 0.0, -1.0]);
    }

    #[test]
    fn generated_kernels_follow_the_recipe() {
        let k = RocketKernels::generate(2000, 160, 7);
        k.validate().unwrap();
        assert_eq!(k, RocketKernels::generate(2000, 160, 7));
        let mut start = 0;
        for i in 0..k.count() {
            let (l, d, p) = (k.lengths[i], k.dilations[i], k.paddings[i]);
            assert!(KERNEL_LENGTHS.contains(&l));
            assert!((l - 1) * d < 160, "dilation {d} for length {l}");
            assert!(p == 0 || p == (l - 1) * d / 2);
            let mean: f32 = k.weights[start..start + l].iter().sum::<f32>() / l as f32;
            assert!(mean.abs() < 1e-5);
            assert!((-1.0..1.0).contains(&k.biases[i]));
            start += l;
        }
        let padded = k.paddings.iter().filter(|&&p| p > 0).count();
        assert!((800..1200).contains(&padded), "{padded} of 2000 padded");
        assert!(k.dilations.iter().any(|&d| d >= 8));
    }

    #[test]
    fn inconsistent_kernels_are_refused() {
        let mut k = one_kernel(vec![1.0, -1.0], 0.0, 9, 0, 5);
        assert!(k.validate().unwrap_err().contains("do not fit"));
        k.dilations[0] = 1;
        k.weights.pop();
        assert!(k.validate().unwrap_err().contains("weights"));
    }
}
