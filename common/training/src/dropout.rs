//! Dropout whose mask is a hash of each element's position and a seed, not a draw per element.
//!
//! burn's `Dropout` draws its mask through `rand`'s Bernoulli one element at a time, a sampler
//! built per element: profiled, that was a third of a HAPTR2 training step with the attention
//! weights' dropout, and still a quarter of it after the attention was fused. A hash (MurmurHash3's
//! finaliser of the position, mixed with a per-call seed) is a handful of integer instructions the
//! compiler vectorises, and it lets a fused backward pass regenerate the mask instead of storing
//! it.
//!
//! The per-call seed does not come from burn's generator, which is one for the whole process:
//! it is drawn from a stream on the training thread keyed by the run's seed and the optimiser
//! step ([`seed_dropout_step`]). So a seeded run repeats, a resumed run draws the masks the
//! uninterrupted one would have, and folds trained at once on separate threads stay
//! independent of each other.
//!
//! Semantics are burn's and PyTorch's: an element is kept with probability `keep = 1 - p` and
//! scaled by `1 / keep`; nothing happens outside training or when `p = 0`.

use burn::nn::Dropout;
use burn::prelude::*;
use burn::tensor::TensorData;
use pulp::{Simd, WithSimd};
use std::cell::Cell;
use terrain_inference::native::Isa;

/// A dropout mask: keep probability and seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropoutMask {
    pub keep: f32,
    pub seed: u64,
}

impl DropoutMask {
    /// No dropout (evaluation, or a probability of 0).
    pub const NONE: DropoutMask = DropoutMask { keep: 1.0, seed: 0 };

    /// The mask `layer` applies now: the next seed of this thread's stream while training
    /// (an autodiff device and the layer's training flag on, as burn's `Dropout` decides), else
    /// [`DropoutMask::NONE`].
    pub fn for_layer(layer: &Dropout, device: &Device) -> DropoutMask {
        if layer.training.is_enabled() && device.is_autodiff() && layer.prob > 0.0 {
            DropoutMask {
                keep: 1.0 - layer.prob as f32,
                seed: next_seed(),
            }
        } else {
            DropoutMask::NONE
        }
    }

    /// The seed of one independent stream of this mask (one (window, head) pair of an attention).
    pub fn stream_seed(&self, stream: usize) -> u32 {
        let mixed = splitmix64(self.seed ^ (stream as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        (mixed >> 32) as u32 ^ mixed as u32
    }

    /// The factor of one element of one stream: 0 when dropped, `1 / keep` when kept (for tests
    /// that build the same mask by other means).
    pub fn factor(&self, stream: usize, element: usize) -> f32 {
        let mut one = [0.0];
        self.fill_row(self.stream_seed(stream), element, 1, &mut one);
        one[0]
    }

    /// `row[..length]` gets the factors of elements `first..first + length` of the stream
    /// seeded `stream_seed`; the rest of `row` (padding) gets 0. Element positions are taken
    /// modulo 2^32.
    #[inline(always)]
    pub fn fill_row(&self, stream_seed: u32, first: usize, length: usize, row: &mut [f32]) {
        if self.keep >= 1.0 {
            row[..length].fill(1.0);
        } else {
            let threshold = (f64::from(self.keep) * 4_294_967_296.0) as u64;
            let scale = 1.0 / self.keep;
            // Plain code the compiler vectorises (32-bit multiplies and shifts) inside the
            // instruction set's function that inlines it.
            for (offset, factor) in row[..length].iter_mut().enumerate() {
                let kept = u64::from(hash32((first + offset) as u32 ^ stream_seed)) < threshold;
                *factor = if kept { scale } else { 0.0 };
            }
        }
        row[length..].fill(0.0);
    }
}

/// burn's `layer.forward(x)` with the hashed mask: `x` times a constant tensor of factors, so
/// burn's autodiff multiplies the gradient by the same factors.
pub fn dropout<const D: usize>(x: Tensor<D>, layer: &Dropout) -> Tensor<D> {
    let device = x.device();
    let mask = DropoutMask::for_layer(layer, &device);
    if mask == DropoutMask::NONE {
        return x;
    }
    let shape = x.shape();
    let mut factors = vec![0.0; shape.num_elements()];
    Isa::detect().run(FillMask {
        mask,
        factors: &mut factors,
    });
    x * Tensor::from_data(TensorData::new(factors, shape), &device)
}

struct FillMask<'a> {
    mask: DropoutMask,
    factors: &'a mut [f32],
}

impl WithSimd for FillMask<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) {
        let length = self.factors.len();
        self.mask
            .fill_row(self.mask.stream_seed(0), 0, length, self.factors);
    }
}

thread_local! {
    /// This thread's mask-seed stream: its key and the draws taken since it was keyed.
    static STREAM: Cell<(u64, u64)> = const { Cell::new((0, 0)) };
}

/// Keys this thread's mask seeds by a training run's `seed` and optimiser `step`: the masks of
/// one step depend on those two numbers and on the order of the layers, nothing else. A
/// training loop calls it before each step.
pub fn seed_dropout_step(seed: u64, step: u64) {
    let key = splitmix64(seed ^ splitmix64(step));
    STREAM.with(|stream| stream.set((key, 0)));
}

/// The next seed of this thread's stream.
fn next_seed() -> u64 {
    STREAM.with(|stream| {
        let (key, drawn) = stream.get();
        stream.set((key, drawn + 1));
        splitmix64(key.wrapping_add(drawn.wrapping_mul(0x9E37_79B9_7F4A_7C15)))
    })
}

/// MurmurHash3's 32-bit finaliser, after a multiply that spreads consecutive positions: every
/// input bit flips about half the output bits.
#[inline(always)]
fn hash32(x: u32) -> u32 {
    let mut h = x.wrapping_mul(0x9E37_79B1);
    h ^= h >> 16;
    h = h.wrapping_mul(0x85EB_CA6B);
    h ^= h >> 13;
    h = h.wrapping_mul(0xC2B2_AE35);
    h ^ (h >> 16)
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::DropoutConfig;

    #[test]
    fn the_mask_keeps_the_asked_share_and_differs_by_seed_and_stream() {
        let mask = DropoutMask { keep: 0.9, seed: 7 };
        let kept = |mask: DropoutMask, stream: usize| -> Vec<bool> {
            (0..25_600).map(|e| mask.factor(stream, e) > 0.0).collect()
        };
        let first = kept(mask, 0);
        let share = first.iter().filter(|&&k| k).count() as f64 / first.len() as f64;
        assert!((share - 0.9).abs() < 0.01, "kept {share}");
        assert_ne!(first, kept(mask, 1), "two streams share a mask");
        assert_ne!(
            first,
            kept(DropoutMask { seed: 8, ..mask }, 0),
            "two seeds share a mask"
        );
        let kept_one = first.iter().position(|&k| k).unwrap();
        assert!((mask.factor(0, kept_one) - 1.0 / 0.9).abs() < 1e-6);
    }

    #[test]
    fn dropout_scales_kept_elements_passes_gradients_through_the_mask_and_is_off_in_evaluation() {
        let device = Device::flex().autodiff();
        seed_dropout_step(2, 0);
        let layer = DropoutConfig::new(0.25).init();
        let x = Tensor::<2>::ones([64, 100], &device).require_grad();
        let y = dropout(x.clone(), &layer);
        let values = y.clone().into_data().try_to_vec::<f32>().unwrap();
        let kept = values.iter().filter(|&&v| v != 0.0).count() as f64 / values.len() as f64;
        assert!((kept - 0.75).abs() < 0.02, "kept {kept}");
        assert!(values.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.75).abs() < 1e-6));
        let gradients = y.sum().backward();
        let gradient = x
            .grad(&gradients)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(gradient, values, "d sum(x * mask) / dx is the mask");
        let evaluated = dropout(Tensor::<2>::ones([4, 4], &Device::flex()), &layer);
        assert_eq!(evaluated.into_data().try_to_vec::<f32>().unwrap(), vec![1.0; 16]);
    }

    #[test]
    fn a_step_s_masks_depend_on_the_seed_and_the_step_only_and_threads_do_not_share_a_stream() {
        let layer = DropoutConfig::new(0.5).init();
        let device = Device::flex().autodiff();
        let masks = |seed: u64, step: u64| -> [DropoutMask; 2] {
            seed_dropout_step(seed, step);
            [(); 2].map(|_| DropoutMask::for_layer(&layer, &device))
        };
        let first = masks(1, 7);
        assert_ne!(first[0], first[1], "two layers of a step share a mask");
        // Draws on another thread in between change nothing on this one.
        std::thread::scope(|s| {
            s.spawn(|| masks(1, 7));
        });
        assert_eq!(masks(1, 7), first, "the same step drew other masks");
        assert_ne!(masks(1, 8), first, "the next step repeats the masks");
        assert_ne!(masks(2, 7), first, "another seed repeats the masks");
    }
}
