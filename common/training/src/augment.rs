//! Training-time perturbations of the windows: a recipe every network trains with, applied to
//! each batch as it is assembled, never to validation or test windows.
//!
//! Every amount is in the units the network sees, training standard deviations (the windows are
//! z-scored per channel), so one recipe means the same on forces, torques or an IMU. The draws
//! come from [`Noise`] seeded by the run's seed and the optimiser step, so a run is the same
//! every time and a resumed run perturbs exactly as the uninterrupted one would have.
//!
//! ```
//! use common::dataset::Modality;
//! use terrain_training::augment::Augmentation;
//!
//! // Two samples of two channels, one modality each; only modality dropout, always.
//! let recipe = Augmentation { modality_dropout: 1.0, ..Augmentation::default() };
//! let modalities = [Modality::new("force", 0..1), Modality::new("torque", 1..2)];
//! let mut window = vec![1.0, 2.0, 3.0, 4.0];
//! recipe.apply(&mut window, 2, &modalities, &[0.0, 0.0], 7, 0);
//! // One of the two channels is now at its training mean (0) in both samples.
//! assert!(window == [0.0, 2.0, 0.0, 4.0] || window == [1.0, 0.0, 3.0, 0.0]);
//! ```

use common::dataset::Modality;
use common::random::Noise;
use serde::{Deserialize, Serialize};

/// What to perturb and by how much; [`Augmentation::default`] perturbs nothing (the paper's
/// recipe).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, clap::Args)]
pub struct Augmentation {
    /// Onset jitter: each training window moved in time by up to this many samples either way
    /// (the edge sample repeated), as a contact detected a little early or late would be.
    #[arg(long = "aug-shift", default_value_t = 0)]
    pub shift: usize,
    /// Amplitude scaling: each modality of a window multiplied by a factor drawn uniformly in
    /// [1 - S, 1 + S] (a stiffer or softer foot, another robot's weight), in sensor units.
    #[arg(long = "aug-scale", default_value_t = 0.0)]
    pub scale: f32,
    /// Gaussian noise of this standard deviation on every value.
    #[arg(long = "aug-noise", default_value_t = 0.0)]
    pub noise: f32,
    /// Per-modality perturbation: one modality of every window, chosen at random, offset by a
    /// constant drawn uniformly in [-B, B] (a payload, a drifting sensor), the same on each of its
    /// channels, as `publisher --bias` / `--load` perturb at test time.
    #[arg(long = "aug-bias", default_value_t = 0.0)]
    pub bias: f32,
    /// Modality dropout: with this probability one modality of a window, chosen at random, is
    /// replaced by its training mean (a dead sensor).
    #[arg(long = "aug-dropout", default_value_t = 0.0)]
    pub modality_dropout: f32,
}

impl Augmentation {
    /// Whether any perturbation is on.
    pub fn is_active(&self) -> bool {
        *self != Self::default()
    }

    /// Refuses amounts that are not finite or out of range, naming the option.
    pub fn validate(&self) -> Result<(), String> {
        for (option, value, max) in [
            ("--aug-scale", self.scale, 1.0),
            ("--aug-noise", self.noise, f32::MAX),
            ("--aug-bias", self.bias, f32::MAX),
            ("--aug-dropout", self.modality_dropout, 1.0),
        ] {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(format!(
                    "{option} {value}: expected a finite number in [0, {max}]"
                ));
            }
        }
        Ok(())
    }

    /// Perturbs one z-scored window in place: `window[t * channels + c]`, `channels` wide;
    /// `z_mean[c]` is the training mean over the training standard deviation of channel `c` (a
    /// raw zero sits at `-z_mean[c]` once z-scored: the point a scaling in sensor units keeps).
    /// `(seed, stream)` fix the draws.
    pub fn apply(
        &self,
        window: &mut [f32],
        channels: usize,
        modalities: &[Modality],
        z_mean: &[f32],
        seed: u64,
        stream: u64,
    ) {
        if !self.is_active() {
            return;
        }
        let mut noise = Noise::new(seed, stream);
        if self.shift > 0 {
            let shift = noise.index(2 * self.shift + 1) as isize - self.shift as isize;
            shift_in_time(window, channels, shift);
        }
        if self.scale > 0.0 {
            for modality in modalities {
                let factor = noise.uniform(f64::from(1.0 - self.scale), f64::from(1.0 + self.scale)) as f32;
                // In sensor units x -> a x; z-scored, z -> a z + (a - 1) mean / std.
                for row in window.chunks_exact_mut(channels) {
                    for c in modality.channels.clone() {
                        row[c] = factor * row[c] + (factor - 1.0) * z_mean[c];
                    }
                }
            }
        }
        if self.bias > 0.0 && !modalities.is_empty() {
            let modality = &modalities[noise.index(modalities.len())];
            let offset = noise.uniform(-f64::from(self.bias), f64::from(self.bias)) as f32;
            for row in window.chunks_exact_mut(channels) {
                for c in modality.channels.clone() {
                    row[c] += offset;
                }
            }
        }
        if self.modality_dropout > 0.0
            && !modalities.is_empty()
            && noise.chance(f64::from(self.modality_dropout))
        {
            let modality = &modalities[noise.index(modalities.len())];
            for row in window.chunks_exact_mut(channels) {
                row[modality.channels.clone()].fill(0.0);
            }
        }
        if self.noise > 0.0 {
            for value in window.iter_mut() {
                *value += self.noise * noise.normal() as f32;
            }
        }
    }

    /// The recipe as the model card and the reports print it.
    pub fn describe(&self) -> String {
        if !self.is_active() {
            return "none".to_owned();
        }
        let mut parts = Vec::new();
        if self.shift > 0 {
            parts.push(format!("onset jitter +-{} samples", self.shift));
        }
        if self.scale > 0.0 {
            parts.push(format!(
                "amplitude x[{}, {}] per modality",
                1.0 - self.scale,
                1.0 + self.scale
            ));
        }
        if self.bias > 0.0 {
            parts.push(format!("offset +-{} std on one modality", self.bias));
        }
        if self.modality_dropout > 0.0 {
            parts.push(format!("modality dropout p = {}", self.modality_dropout));
        }
        if self.noise > 0.0 {
            parts.push(format!("Gaussian noise {} std", self.noise));
        }
        parts.join(", ")
    }
}

/// Moves a `[length, channels]` window by `shift` samples (positive: later), repeating the
/// first or last sample into the gap.
fn shift_in_time(window: &mut [f32], channels: usize, shift: isize) {
    let length = window.len() / channels;
    if shift == 0 || length == 0 {
        return;
    }
    // In place, no copy of the window: move the kept samples, then repeat the edge one.
    let moved = shift.unsigned_abs().min(length - 1);
    let kept = (length - moved) * channels;
    let (edge, gap) = if shift > 0 {
        window.copy_within(..kept, moved * channels);
        (moved, 0..moved)
    } else {
        window.copy_within(moved * channels.., 0);
        (length - moved - 1, length - moved..length)
    };
    for t in gap {
        window.copy_within(edge * channels..(edge + 1) * channels, t * channels);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn modalities() -> Vec<Modality> {
        vec![Modality::new("force", 0..2), Modality::new("torque", 2..3)]
    }

    /// Four samples of three channels: channel c at time t holds 10 t + c.
    fn window() -> Vec<f32> {
        (0..4)
            .flat_map(|t| (0..3).map(move |c| (10 * t + c) as f32))
            .collect()
    }

    #[test]
    fn the_default_recipe_changes_nothing() {
        let mut w = window();
        Augmentation::default().apply(&mut w, 3, &modalities(), &[0.0; 3], 1, 2);
        assert_eq!(w, window());
    }

    #[test]
    fn a_shift_moves_samples_and_repeats_the_edge() {
        let mut w = window();
        shift_in_time(&mut w, 3, 1);
        assert_eq!(&w[..6], &[0.0, 1.0, 2.0, 0.0, 1.0, 2.0]);
        assert_eq!(&w[9..], &[20.0, 21.0, 22.0]);
        let mut w = window();
        shift_in_time(&mut w, 3, -2);
        assert_eq!(&w[..3], &[20.0, 21.0, 22.0]);
        assert_eq!(&w[6..], &[30.0, 31.0, 32.0, 30.0, 31.0, 32.0]);
    }

    #[test]
    fn a_shift_longer_than_the_window_repeats_one_edge_sample() {
        let mut w = window();
        shift_in_time(&mut w, 3, 9);
        assert!(w.chunks(3).all(|r| r == [0.0, 1.0, 2.0]), "{w:?}");
        let mut w = window();
        shift_in_time(&mut w, 3, -9);
        assert!(w.chunks(3).all(|r| r == [30.0, 31.0, 32.0]), "{w:?}");
    }

    #[test]
    fn shifts_cover_the_whole_range_and_no_more() {
        let recipe = Augmentation {
            shift: 2,
            ..Augmentation::default()
        };
        let mut seen = std::collections::BTreeSet::new();
        for stream in 0..200 {
            let mut w = window();
            recipe.apply(&mut w, 3, &modalities(), &[0.0; 3], 5, stream);
            let shift = (-3..=3)
                .find(|&s| {
                    let mut expected = window();
                    shift_in_time(&mut expected, 3, s);
                    expected == w
                })
                .expect("a shift within the range");
            seen.insert(shift);
        }
        assert_eq!(seen.into_iter().collect::<Vec<_>>(), vec![-2, -1, 0, 1, 2]);
    }

    #[test]
    fn scaling_is_in_sensor_units_and_per_modality() {
        let recipe = Augmentation {
            scale: 0.5,
            ..Augmentation::default()
        };
        // Channel 0 has a training mean of 2 std: a raw zero sits at z = -2.
        let z_mean = [2.0, 0.0, 0.0];
        let mut w = vec![-2.0, 1.0, 1.0];
        recipe.apply(&mut w, 3, &modalities(), &z_mean, 3, 0);
        assert_eq!(w[0], -2.0, "a raw zero stays zero under any factor");
        let force = w[1];
        assert!((0.5..=1.5).contains(&force) && force != 1.0, "{force}");
        assert!(
            (0.5..=1.5).contains(&w[2]) && w[2] != force,
            "torque has its own factor"
        );
    }

    #[test]
    fn a_bias_offsets_every_channel_of_one_modality_by_the_same_amount() {
        let recipe = Augmentation {
            bias: 1.0,
            ..Augmentation::default()
        };
        let mut moved = [0usize; 2];
        for stream in 0..100 {
            let mut w = vec![0.0; 12];
            recipe.apply(&mut w, 3, &modalities(), &[0.0; 3], 9, stream);
            let force = w[0] != 0.0;
            let torque = w[2] != 0.0;
            assert!(force ^ torque, "exactly one modality: {w:?}");
            if force {
                assert!(w.chunks(3).all(|r| r[0] == w[0] && r[1] == w[0] && r[2] == 0.0));
            }
            assert!(w.iter().all(|v| v.abs() <= 1.0));
            moved[usize::from(torque)] += 1;
        }
        assert!(
            moved[0] > 25 && moved[1] > 25,
            "both modalities are chosen: {moved:?}"
        );
    }

    #[test]
    fn dropout_happens_at_its_rate() {
        let recipe = Augmentation {
            modality_dropout: 0.25,
            ..Augmentation::default()
        };
        let dropped = (0..2000)
            .filter(|&stream| {
                let mut w = vec![1.0; 6];
                recipe.apply(&mut w, 3, &modalities(), &[0.0; 3], 4, stream);
                w.contains(&0.0)
            })
            .count();
        assert!((400..600).contains(&dropped), "{dropped} of 2000");
    }

    #[test]
    fn noise_has_its_standard_deviation_and_the_draws_repeat() {
        let recipe = Augmentation {
            noise: 0.5,
            ..Augmentation::default()
        };
        let mut a = vec![0.0; 3000];
        recipe.apply(&mut a, 3, &modalities(), &[0.0; 3], 11, 6);
        let mut b = vec![0.0; 3000];
        recipe.apply(&mut b, 3, &modalities(), &[0.0; 3], 11, 6);
        assert_eq!(a, b);
        let std = (a.iter().map(|v| v * v).sum::<f32>() / a.len() as f32).sqrt();
        assert!((0.47..0.53).contains(&std), "{std}");
        let mut c = vec![0.0; 3000];
        recipe.apply(&mut c, 3, &modalities(), &[0.0; 3], 11, 7);
        assert_ne!(a, c, "another step draws other noise");
    }

    #[test]
    fn out_of_range_amounts_are_refused_by_name() {
        let bad = Augmentation {
            modality_dropout: 1.5,
            ..Augmentation::default()
        };
        assert!(bad.validate().unwrap_err().contains("--aug-dropout"));
        let bad = Augmentation {
            noise: f32::NAN,
            ..Augmentation::default()
        };
        assert!(bad.validate().unwrap_err().contains("--aug-noise"));
        assert!(
            Augmentation {
                scale: 0.2,
                ..Augmentation::default()
            }
            .validate()
            .is_ok()
        );
    }
}
