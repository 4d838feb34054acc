//! ROCKET's training features a block of kernels at a time, for the ridge fit
//! ([`crate::ridge::FeatureColumns`]). ROCKET has 20,000 features per channel, so on a data set
//! of BorealTC's size (30,000 windows x 6 channels) the whole matrix would take 14.4 GB as f32
//! and twice that standardised in f64; recomputing a block when the fit asks for it keeps the
//! fit at the `n x n` Gram matrix, its eigenvectors and one block.

use indicatif::ProgressBar;
use rayon::prelude::*;
use terrain_classical::{RocketKernels, rocket_kernels_into};

use crate::ridge::FeatureColumns;

/// Values (windows x features) a block holds at most: 2^25, 128 MB as f32 and 256 MB
/// standardised in f64.
pub const BLOCK_VALUES: usize = 1 << 25;

/// The training windows (z-scored, row-major `windows x length x channels`) and the kernels.
pub struct RocketColumns<'a> {
    pub kernels: &'a RocketKernels,
    pub channels: usize,
    pub windows: &'a [f32],
    pub kernels_per_block: usize,
    /// Advanced once per block computed.
    pub progress: ProgressBar,
}

impl<'a> RocketColumns<'a> {
    /// Blocks of as many kernels as [`BLOCK_VALUES`] allows.
    pub fn new(
        kernels: &'a RocketKernels,
        channels: usize,
        windows: &'a [f32],
        progress: ProgressBar,
    ) -> Self {
        let count = windows.len() / (kernels.input_length * channels).max(1);
        let per_kernel = (count * 2 * channels).max(1);
        Self {
            kernels,
            channels,
            windows,
            kernels_per_block: (BLOCK_VALUES / per_kernel).clamp(1, kernels.count().max(1)),
            progress,
        }
    }

    fn kernel_ranges(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let count = self.kernels.count();
        (0..count)
            .step_by(self.kernels_per_block)
            .map(move |start| start..(start + self.kernels_per_block).min(count))
    }
}

impl FeatureColumns for RocketColumns<'_> {
    fn windows(&self) -> usize {
        self.windows.len() / (self.kernels.input_length * self.channels)
    }

    fn features(&self) -> usize {
        self.kernels.features_per_channel() * self.channels
    }

    fn blocks(&self) -> Vec<Vec<usize>> {
        let per_channel = self.kernels.features_per_channel();
        self.kernel_ranges()
            .map(|range| {
                (0..self.channels)
                    .flat_map(|c| (2 * range.start..2 * range.end).map(move |f| c * per_channel + f))
                    .collect()
            })
            .collect()
    }

    fn block(&self, block: usize, features: &[usize], out: &mut [f32]) {
        let range = self
            .kernel_ranges()
            .nth(block)
            .expect("a block the fit was given");
        let per_window = self.kernels.input_length * self.channels;
        out.par_chunks_mut(features.len())
            .zip(self.windows.par_chunks(per_window))
            .for_each(|(row, window)| {
                rocket_kernels_into(self.kernels, self.channels, window, range.clone(), row)
            });
        self.progress.inc(1);
    }
}

#[cfg(test)]
mod tests {
    use common::random::Noise;
    use terrain_classical::FeatureTransform;

    use super::*;
    use crate::ridge::{fit_ridge, fit_ridge_columns};

    #[test]
    fn the_fit_by_blocks_of_kernels_is_the_fit_on_the_whole_matrix() {
        // 40 windows of 30 steps x 2 channels, 7 kernels (28 features: n > p) and 30 (120:
        // n < p), in blocks of 3 kernels (a partial last block) and of every kernel.
        let (length, channels, n) = (30, 2, 40);
        let mut noise = Noise::new(5, 5);
        let windows: Vec<f32> = (0..n * length * channels)
            .map(|_| noise.normal() as f32)
            .collect();
        let labels: Vec<u16> = (0..n).map(|i| (i % 3) as u16).collect();
        let penalties = [0.01, 1.0, 100.0];
        for count in [7, 30] {
            let kernels = RocketKernels::generate(count, length, 9);
            let transform = FeatureTransform::Rocket {
                kernels: &kernels,
                channels,
            };
            let p = transform.feature_count();
            let mut whole = vec![0f32; n * p];
            for (out, w) in whole.chunks_mut(p).zip(windows.chunks(length * channels)) {
                transform.features_into(w, out);
            }
            let want = fit_ridge(&whole, p, &labels, 3, &penalties).unwrap();
            for per_block in [3, count] {
                let mut columns = RocketColumns::new(&kernels, channels, &windows, ProgressBar::hidden());
                columns.kernels_per_block = per_block;
                let got = fit_ridge_columns(&columns, &labels, 3, &penalties).unwrap();
                assert_eq!(
                    got.penalty, want.penalty,
                    "{count} kernels, blocks of {per_block}"
                );
                assert_eq!(got.head.feature_mean, want.head.feature_mean);
                assert_eq!(got.head.feature_std, want.head.feature_std);
                // The two sum the same f32 features in another order (faer's blocked
                // products): equal to far below f32 precision, not to the last f64 bit; 1e-9
                // failed here once at 3e-9.
                for (a, b) in got.loo_errors.iter().zip(&want.loo_errors) {
                    assert!((a.1 - b.1).abs() <= 1e-7 * b.1.max(1.0), "{a:?} vs {b:?}");
                }
                for (a, b) in got.head.weights.iter().zip(&want.head.weights) {
                    assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{a} vs {b}");
                }
            }
        }
    }
}
