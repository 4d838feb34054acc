//! ROCKET (Dempster et al., 2020): random convolution kernels, two features each (the
//! proportion of positive values and the maximum of the convolution), applied to every channel
//! separately and the features concatenated, as the HAPTR2 paper ran it (SPEC 4.6).
//!
//! Kernels as the reference `generate_kernels`: length from {7, 9, 11}, weights N(0, 1) minus
//! their mean, bias U(-1, 1), dilation `floor(2^U(0, log2((L - 1) / (length - 1))))`, padding
//! `(length - 1) * dilation / 2` with probability 1/2, else none. Drawn from a seeded ChaCha
//! stream, so the same seed gives the same kernels everywhere.
//!
//! Written by hand: no Rust crate implements ROCKET. The convolution is written with explicit
//! vectors, run at the CPU's widest (see the `simd` module).

use crate::simd::Simd;
use common::random::Noise;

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
    pub fn transform<S: Simd>(
        &self,
        s: S,
        window: &[f32],
        channels: usize,
        sink: &mut impl FnMut(usize, f32),
    ) {
        self.transform_kernels(s, window, channels, 0..self.count(), sink)
    }

    /// The features of kernels `kernels` only, on every channel, with their indices in the
    /// whole transform (fitting the head a block of kernels at a time).
    pub fn transform_kernels<S: Simd>(
        &self,
        s: S,
        window: &[f32],
        channels: usize,
        kernels: std::ops::Range<usize>,
        sink: &mut impl FnMut(usize, f32),
    ) {
        let length = self.input_length;
        // Paddings are below `length` (see `validate`): pad every series by `length` zeros each
        // side once, so that the inner loops need no bounds logic, plus one block, which the last
        // (partial) block of outputs reads past the end.
        let mut padded = vec![0f32; 3 * length + MAX_BLOCK];
        let first_weight: usize = self.lengths[..kernels.start].iter().sum();
        for channel in 0..channels {
            for (t, value) in padded[length..2 * length].iter_mut().enumerate() {
                *value = window[t * channels + channel];
            }
            let mut weights_start = first_weight;
            for k in kernels.clone() {
                let (kernel_length, dilation, padding) =
                    (self.lengths[k], self.dilations[k], self.paddings[k]);
                let weights = &self.weights[weights_start..weights_start + kernel_length];
                weights_start += kernel_length;
                let outputs = length + 2 * padding - (kernel_length - 1) * dilation;
                // Output t reads input t - padding + j * dilation.
                let (positive, max) = convolve(
                    s,
                    &padded[length - padding..],
                    weights,
                    dilation,
                    self.biases[k],
                    outputs,
                );
                let feature = 2 * (channel * self.count() + k);
                sink(feature, positive as f32 / outputs as f32);
                sink(feature + 1, max);
            }
        }
    }
}

/// Vectors of outputs computed together, kept in registers across a kernel's taps.
const BLOCK_VECTORS: usize = 4;

/// One kernel's convolution of `input` (output `t` reads `input[t + j * dilation]`), reduced on
/// the fly to its count of positive outputs and its maximum.
///
/// The outputs are produced [`BLOCK_VECTORS`] vectors at a time and accumulated over the taps in
/// registers: the loop with the taps outermost stored and re-read every output once per tap,
/// and was bound by those loads and stores. Written with explicit vectors because the compiler
/// left the same block as plain arrays in scalar registers (measured 4x slower). Each output
/// still adds `bias`, then `w_0 x_0`, `w_1 x_1`, ... in that order, a multiply then an add (no
/// fused multiply-add), so the features are the same bits at every vector width. `input` holds
/// at least `outputs + (taps - 1) * dilation + MAX_BLOCK` values.
#[inline(always)]
fn convolve<S: Simd>(
    s: S,
    input: &[f32],
    weights: &[f32],
    dilation: usize,
    bias: f32,
    outputs: usize,
) -> (u32, f32) {
    let lanes = core::mem::size_of::<S::f32s>() / core::mem::size_of::<f32>();
    let width = BLOCK_VECTORS * lanes;
    let (zero, one) = (s.splat_f32s(0.0), s.splat_u32s(1));
    let mut positive = s.splat_u32s(0);
    let mut max = s.splat_f32s(f32::NEG_INFINITY);
    let (mut tail_positive, mut tail_max) = (0u32, f32::NEG_INFINITY);
    for start in (0..outputs).step_by(width) {
        let mut block = [s.splat_f32s(bias); BLOCK_VECTORS];
        for (j, &w) in weights.iter().enumerate() {
            let at = start + j * dilation;
            let (x, _) = S::as_simd_f32s(&input[at..at + width]);
            let w = s.splat_f32s(w);
            for (o, &x) in block.iter_mut().zip(x) {
                *o = s.add_f32s(*o, s.mul_f32s(w, x));
            }
        }
        // The last block may run past the outputs: whole vectors of valid outputs are counted
        // as vectors, the few valid lanes of a partial one one by one.
        for (v, &o) in block.iter().enumerate() {
            let valid = outputs.saturating_sub(start + v * lanes).min(lanes);
            if valid == lanes {
                let counted = s.select_u32s(s.less_than_f32s(zero, o), one, s.splat_u32s(0));
                positive = s.add_u32s(positive, counted);
                max = s.max_f32s(max, o);
            } else if valid > 0 {
                let mut values = [0f32; MAX_LANES];
                S::as_mut_simd_f32s(&mut values[..lanes]).0[0] = o;
                for &o in &values[..valid] {
                    tail_positive += u32::from(o > 0.0);
                    if o > tail_max {
                        tail_max = o;
                    }
                }
            }
        }
    }
    let (mut counts, mut maxima) = ([0u32; MAX_LANES], [f32::NEG_INFINITY; MAX_LANES]);
    S::as_mut_simd_u32s(&mut counts[..lanes]).0[0] = positive;
    S::as_mut_simd_f32s(&mut maxima[..lanes]).0[0] = max;
    (
        tail_positive + counts.iter().sum::<u32>(),
        maxima.into_iter().fold(tail_max, f32::max),
    )
}

/// Lanes of the widest vector (AVX-512), and the widest block.
pub(crate) const MAX_LANES: usize = 16;
const MAX_BLOCK: usize = BLOCK_VECTORS * MAX_LANES;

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
        kernels.transform(pulp::Scalar::new(), window, channels, &mut |i, v| out[i] = v);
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

    /// `convolve` on every instruction set this CPU has.
    struct Convolve<'a> {
        input: &'a [f32],
        weights: &'a [f32],
        outputs: usize,
    }

    impl pulp::WithSimd for Convolve<'_> {
        type Output = (u32, f32);

        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) -> (u32, f32) {
            convolve(s, self.input, self.weights, 3, 0.25, self.outputs)
        }
    }

    #[test]
    fn blocked_outputs_are_the_bits_of_the_taps_outermost_loop() {
        // 150 outputs: several blocks and a partial one at every width; the plain loop adds the
        // taps in the same order, so the features must be equal, not close.
        let mut noise = Noise::new(3, 3);
        let input: Vec<f32> = (0..150 + 8 * 3 + MAX_BLOCK)
            .map(|_| noise.normal() as f32)
            .collect();
        let weights: Vec<f32> = (0..9).map(|_| noise.normal() as f32).collect();
        for outputs in [1, 3, 4, 5, 15, 16, 17, 63, 64, 65, 150] {
            let plain: Vec<f32> = (0..outputs)
                .map(|t| {
                    let mut o = 0.25f32;
                    for (j, &w) in weights.iter().enumerate() {
                        o += w * input[t + j * 3];
                    }
                    o
                })
                .collect();
            let positive = plain.iter().filter(|&&o| o > 0.0).count() as u32;
            let max = plain.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let work = || Convolve {
                input: &input,
                weights: &weights,
                outputs,
            };
            use pulp::Simd as _;
            assert_eq!(
                pulp::Scalar::new().vectorize(work()),
                (positive, max),
                "{outputs} outputs"
            );
            #[cfg(target_arch = "x86_64")]
            {
                if let Some(v3) = pulp::x86::V3::try_new() {
                    assert_eq!(
                        pulp::Simd::vectorize(v3, work()),
                        (positive, max),
                        "AVX2, {outputs} outputs"
                    );
                }
                if let Some(v4) = pulp::x86::V4::try_new() {
                    assert_eq!(
                        pulp::Simd::vectorize(v4, work()),
                        (positive, max),
                        "AVX-512, {outputs} outputs"
                    );
                }
            }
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
