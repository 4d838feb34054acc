//! Contact windows from a continuous foot stream: a Schmitt trigger with dwell on the normal
//! force (SPEC 3, the pronto estimator's method), streaming and allocation-free per sample.

use super::{SegmenterStats, StreamWindow};
use crate::error::{InvalidParameter, check_positive};

/// Parameters of a [`ContactSegmenter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSegmenterConfig {
    /// Channels per sample.
    pub channels: usize,
    /// The channel that carries the normal (axial) force, positive when loaded.
    pub normal_channel: usize,
    /// Force above which the foot may be entering stance, in the stream's unit (N).
    pub enter_threshold: f32,
    /// Force below which the foot may be leaving stance; lower than `enter_threshold`.
    pub exit_threshold: f32,
    /// Force at which a touchdown begins, between 0 and `exit_threshold`, just above the
    /// sensor's swing noise: the onset is moved back over the readings of the rising edge that
    /// reach it. Equal to `exit_threshold`: the onset is the first reading above that.
    pub onset_threshold: f32,
    /// Samples the force must stay above `enter_threshold` before a stance is confirmed.
    pub enter_dwell: usize,
    /// Samples the force must stay below `exit_threshold` before a stance is over.
    pub exit_dwell: usize,
    /// Samples per window, from the detected onset.
    pub window_length: usize,
}

impl ContactSegmenterConfig {
    /// Settings for the synthetic ANYmal-like robot (about 30 kg, 150-250 N per stance foot,
    /// swing readings under 12 N) at 400 Hz: pronto's HyQ thresholds (200 N / 60 N for 85 kg)
    /// scaled down, and 10-sample (25 ms) dwells that ride out touchdown chatter. The onset
    /// threshold, 4 N, is four times the sensor's bias spread: on soft ground the force needs
    /// several readings to reach 15 N, and a window that starts there starts late (HAPTR2
    /// Light lost 5 points of accuracy to it on the held-out walks).
    pub fn synthetic_ft() -> Self {
        Self {
            channels: crate::ft_sensor::CHANNELS,
            normal_channel: crate::ft_sensor::NORMAL_FORCE_CHANNEL,
            enter_threshold: 40.0,
            exit_threshold: 15.0,
            onset_threshold: 4.0,
            enter_dwell: 10,
            exit_dwell: 10,
            window_length: 160,
        }
    }

    pub fn validate(&self) -> Result<(), InvalidParameter> {
        super::check_channels(self.channels)?;
        if self.normal_channel >= self.channels {
            return Err(InvalidParameter::new(
                "normal_channel",
                self.normal_channel,
                format!("a channel index in 0..{}", self.channels),
            ));
        }
        check_positive("enter_threshold", f64::from(self.enter_threshold))?;
        if !(self.exit_threshold.is_finite() && self.exit_threshold < self.enter_threshold) {
            return Err(InvalidParameter::new(
                "exit_threshold",
                self.exit_threshold,
                format!("a finite force below enter_threshold ({})", self.enter_threshold),
            ));
        }
        if !(self.onset_threshold >= 0.0 && self.onset_threshold <= self.exit_threshold) {
            return Err(InvalidParameter::new(
                "onset_threshold",
                self.onset_threshold,
                format!("a force from 0 to exit_threshold ({})", self.exit_threshold),
            ));
        }
        if self.window_length < 2 {
            return Err(InvalidParameter::new(
                "window_length",
                self.window_length,
                "at least 2 samples",
            ));
        }
        // The onset is found within the last window_length samples, so the dwell must fit.
        if self.enter_dwell == 0 || self.enter_dwell >= self.window_length {
            return Err(InvalidParameter::new(
                "enter_dwell",
                self.enter_dwell,
                format!("1..{} samples (shorter than the window)", self.window_length),
            ));
        }
        if self.exit_dwell == 0 {
            return Err(InvalidParameter::new(
                "exit_dwell",
                self.exit_dwell,
                "at least 1 sample",
            ));
        }
        Ok(())
    }
}

/// What the foot is doing, as the trigger sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// In the air; `above` counts consecutive samples over the enter threshold.
    Swing { above: usize },
    /// On the ground; `below` counts consecutive samples under the exit threshold.
    Stance { below: usize },
}

/// Turns one foot's continuous stream into one window per contact.
///
/// A stance is confirmed when the normal force has stayed above the enter threshold for the
/// enter dwell, and ends when it has stayed below the exit threshold for the exit dwell (the
/// hysteresis and dwells ignore noise and touchdown bounces). The window starts at the onset:
/// the first sample above the exit threshold after the foot was last quiet (below it for the
/// exit dwell), so a touchdown that bounces a few times before the load builds up is one
/// contact that starts at its first impact, not a dwell later nor after the last bounce; then
/// moved back over the rising edge's readings at or above the onset threshold (at most the
/// exit dwell, which stays within the quiet stretch before the contact). The
/// window holds `window_length` samples and is handed out as soon as its last sample arrives,
/// whether the stance has ended or not.
///
/// Per sample: a copy into a ring of the last `window_length` samples, and while a window fills,
/// a copy into it; no allocation after construction. On confirmation the samples since the onset
/// are copied once from the ring.
#[derive(Debug, Clone)]
pub struct ContactSegmenter {
    config: ContactSegmenterConfig,
    state: State,
    /// The last `window_length` samples, row-major, oldest overwritten first.
    history: Vec<f32>,
    /// Index of the next sample.
    next_index: u64,
    /// Consecutive samples below the exit threshold, up to the exit dwell.
    quiet: usize,
    /// First sample above the exit threshold since the foot was last quiet.
    episode_start: Option<u64>,
    /// Index of the last non-finite sample: no window may reach back to it.
    last_non_finite: Option<u64>,
    /// The window being filled: its onset, its confirmation sample and its fill.
    filling: Option<(u64, u64, usize)>,
    window: Vec<f32>,
    stats: SegmenterStats,
}

impl ContactSegmenter {
    pub fn new(config: ContactSegmenterConfig) -> Result<Self, InvalidParameter> {
        config.validate()?;
        let values = config.window_length * config.channels;
        Ok(Self {
            config,
            state: State::Swing { above: 0 },
            history: vec![0.0; values],
            next_index: 0,
            quiet: 0,
            episode_start: None,
            last_non_finite: None,
            filling: None,
            window: vec![0.0; values],
            stats: SegmenterStats::default(),
        })
    }

    pub fn config(&self) -> &ContactSegmenterConfig {
        &self.config
    }

    pub fn stats(&self) -> &SegmenterStats {
        &self.stats
    }

    /// Whether the trigger currently holds the foot in stance.
    pub fn in_stance(&self) -> bool {
        matches!(self.state, State::Stance { .. })
    }

    /// Readings still to come before the window being filled is complete (1: the next one
    /// completes it); `None` while no window fills. The classifier stays awake for a window
    /// about to close instead of sleeping through its last reading.
    pub fn readings_to_close(&self) -> Option<usize> {
        self.filling
            .map(|(_, _, filled)| self.config.window_length - filled)
    }

    /// Feeds one sample (`channels` values); returns the window it completes, if any.
    ///
    /// A sample with a NaN or infinite value is counted, discards the window being filled
    /// (counted too) and disarms the trigger until the foot has been quiet for the exit dwell:
    /// no window ever contains such a sample, and none starts in the middle of a stance.
    ///
    /// # Panics
    /// If `sample` does not have `channels` values: the caller's stream is misconfigured.
    pub fn push(&mut self, sample: &[f32]) -> Option<StreamWindow<'_>> {
        let channels = self.config.channels;
        let finite = self.stats.admit(sample, channels);
        let index = self.next_index;
        self.next_index += 1;

        if !finite {
            if self.filling.take().is_some() {
                self.stats.windows_discarded += 1;
            }
            // The foot's state is unknown now: treat it as loaded until it has been quiet for
            // the exit dwell, so the trigger never starts a window in the middle of a stance.
            self.state = State::Stance { below: 0 };
            self.last_non_finite = Some(index);
            self.quiet = 0;
            self.episode_start = None;
            return None;
        }

        let length = self.config.window_length as u64;
        let slot = (index % length) as usize * channels;
        self.history[slot..slot + channels].copy_from_slice(sample);

        let force = sample[self.config.normal_channel];
        self.update_state(index, force);

        let (onset, confirmed, filled) = self.filling?;
        if filled < self.config.window_length {
            self.window[filled * channels..(filled + 1) * channels].copy_from_slice(sample);
        }
        let filled = filled + 1;
        if filled == self.config.window_length {
            self.filling = None;
            self.stats.windows += 1;
            Some(StreamWindow {
                first_index: onset,
                confirmed_index: confirmed,
                values: &self.window,
            })
        } else {
            self.filling = Some((onset, confirmed, filled));
            None
        }
    }

    fn update_state(&mut self, index: u64, force: f32) {
        let c = &self.config;
        if force < c.exit_threshold {
            self.quiet = (self.quiet + 1).min(c.exit_dwell);
        } else {
            if self.quiet >= c.exit_dwell || self.episode_start.is_none() {
                self.episode_start = Some(index);
            }
            self.quiet = 0;
        }
        self.state = match self.state {
            State::Swing { above } => {
                let above = if force > c.enter_threshold { above + 1 } else { 0 };
                if above >= c.enter_dwell {
                    self.confirm(index);
                    State::Stance { below: 0 }
                } else {
                    State::Swing { above }
                }
            }
            State::Stance { below } => {
                let below = if force < c.exit_threshold { below + 1 } else { 0 };
                if below >= c.exit_dwell {
                    State::Swing { above: 0 }
                } else {
                    State::Stance { below }
                }
            }
        };
    }

    /// A stance was confirmed at `index`: start its window at the onset, copying the samples
    /// since then from the history.
    fn confirm(&mut self, index: u64) {
        self.stats.contacts += 1;
        if self.filling.is_some() {
            // The previous contact's window is still filling (a gait cycle shorter than a
            // window): this contact gets no window of its own, and says so.
            self.stats.overlapping_contacts += 1;
            return;
        }
        let length = self.config.window_length as u64;
        let earliest = (index + 1).saturating_sub(length);
        let floor = self.last_non_finite.map_or(0, |i| i + 1).max(earliest);
        let mut onset = self.episode_start.unwrap_or(index).max(floor);
        let channels = self.config.channels;
        let normal = self.config.normal_channel;
        let back_floor = onset.saturating_sub(self.config.exit_dwell as u64).max(floor);
        while onset > back_floor {
            let slot = ((onset - 1) % length) as usize * channels;
            if self.history[slot + normal] < self.config.onset_threshold {
                break;
            }
            onset -= 1;
        }
        // Copy the history from the onset up to (not including) `index`; `push` appends
        // `index` itself.
        for (row, i) in (onset..index).enumerate() {
            let slot = (i % length) as usize * channels;
            self.window[row * channels..(row + 1) * channels]
                .copy_from_slice(&self.history[slot..slot + channels]);
        }
        self.filling = Some((onset, index, (index - onset) as usize));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> ContactSegmenterConfig {
        ContactSegmenterConfig {
            channels: 2,
            normal_channel: 1,
            enter_threshold: 10.0,
            exit_threshold: 4.0,
            onset_threshold: 4.0,
            enter_dwell: 3,
            exit_dwell: 3,
            window_length: 8,
        }
    }

    /// Feeds normal forces (channel 1; channel 0 carries the sample index) and collects
    /// (first index, confirmed index, first values of channel 0) of every window.
    fn run(segmenter: &mut ContactSegmenter, forces: &[f32]) -> Vec<(u64, u64, Vec<f32>)> {
        let mut out = Vec::new();
        for (i, &f) in forces.iter().enumerate() {
            if let Some(w) = segmenter.push(&[i as f32, f]) {
                let index_channel = w.values.chunks(2).map(|s| s[0]).collect();
                out.push((w.first_index, w.confirmed_index, index_channel));
            }
        }
        out
    }

    #[test]
    fn window_starts_at_the_rise_and_holds_window_length_samples() {
        let mut seg = ContactSegmenter::new(config()).unwrap();
        // Swing, then a rise through 5 (between thresholds) at index 3, above 10 from 4.
        let forces = [
            0.0, 1.0, 0.0, 5.0, 12.0, 15.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.0, 0.0,
        ];
        let windows = run(&mut seg, &forces);
        assert_eq!(windows.len(), 1);
        let (first, confirmed, indices) = &windows[0];
        assert_eq!((*first, *confirmed), (3, 6));
        assert_eq!(indices, &(3..11).map(|i| i as f32).collect::<Vec<_>>());
        assert_eq!(seg.stats().contacts, 1);
    }

    #[test]
    fn readings_to_close_counts_down_from_the_confirmation_to_the_windows_last_reading() {
        let mut seg = ContactSegmenter::new(config()).unwrap();
        let forces = [0.0, 5.0, 12.0, 15.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.0];
        let mut counts = Vec::new();
        for (i, f) in forces.iter().enumerate() {
            let closed = seg.push(&[i as f32, *f]).is_some();
            counts.push((seg.readings_to_close(), closed));
        }
        // Confirmed at 4 (three readings above 10), onset at 1: the window of 8 ends at 8.
        let expected = [
            (None, false),
            (None, false),
            (None, false),
            (None, false),
            (Some(4), false),
            (Some(3), false),
            (Some(2), false),
            (Some(1), false),
            (None, true),
            (None, false),
            (None, false),
        ];
        assert_eq!(counts, expected);
    }

    #[test]
    fn the_onset_moves_back_over_the_rising_edge_down_to_the_onset_threshold() {
        let mut c = config();
        c.onset_threshold = 1.5;
        let mut seg = ContactSegmenter::new(c).unwrap();
        // Quiet (below 1.5 for the 3-sample exit dwell), then a slow rise: 2 and 3 are above
        // the onset threshold but below the exit threshold (4).
        let forces = [
            0.0, 1.0, 0.0, 2.0, 3.0, 5.0, 12.0, 15.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.0, 0.0,
        ];
        let windows = run(&mut seg, &forces);
        assert_eq!(windows.len(), 1);
        assert_eq!(
            windows[0].0, 3,
            "the onset is the first reading of the edge above 1.5"
        );
        assert_eq!(windows[0].2, (3..11).map(|i| i as f32).collect::<Vec<_>>());
        // Never further back than the exit dwell: a quiet stretch at 2 (above 1.5, below 4).
        let mut seg = ContactSegmenter::new(c).unwrap();
        let forces = [
            0.0, 2.0, 2.0, 2.0, 2.0, 2.0, 5.0, 12.0, 15.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.0,
        ];
        let windows = run(&mut seg, &forces);
        assert_eq!(windows[0].0, 6 - 3);
    }

    #[test]
    fn short_spikes_and_bounces_do_not_make_contacts() {
        let mut seg = ContactSegmenter::new(config()).unwrap();
        // Two samples above threshold are shorter than the dwell; three quiet samples after
        // them end that episode.
        let mut forces = vec![0.0, 20.0, 20.0, 0.0, 0.0, 0.0];
        // A stance with a 2-sample bounce below the exit threshold stays one contact.
        forces.extend([20.0; 6]);
        forces.extend([0.0, 0.0]);
        forces.extend([20.0; 6]);
        forces.extend([0.0; 6]);
        let windows = run(&mut seg, &forces);
        assert_eq!(windows.len(), 1);
        assert_eq!(windows[0].0, 6);
        assert_eq!(seg.stats().contacts, 1);
    }

    #[test]
    fn a_bouncing_touchdown_starts_at_the_first_impact() {
        let mut seg = ContactSegmenter::new(config()).unwrap();
        // Impact at 2, airborne for 2 samples (shorter than the exit dwell), then the load.
        let mut forces = vec![0.0, 0.0, 20.0, 0.0, 0.0];
        forces.extend([20.0; 10]);
        let windows = run(&mut seg, &forces);
        assert_eq!((windows[0].0, windows[0].1), (2, 7));
    }

    #[test]
    fn each_separate_stance_gets_a_window() {
        let mut seg = ContactSegmenter::new(config()).unwrap();
        let step: Vec<f32> = [0.0; 4].into_iter().chain([30.0; 8]).chain([0.0; 4]).collect();
        let forces: Vec<f32> = step.iter().cycle().take(step.len() * 3).copied().collect();
        let windows = run(&mut seg, &forces);
        let firsts: Vec<u64> = windows.iter().map(|w| w.0).collect();
        assert_eq!(firsts, vec![4, 20, 36]);
    }

    #[test]
    fn non_finite_samples_are_counted_and_never_in_a_window() {
        let mut seg = ContactSegmenter::new(config()).unwrap();
        let mut forces = vec![0.0, 20.0, 20.0, 20.0, 20.0, f32::NAN, 20.0, 20.0, 20.0];
        // The rest of that stance, a swing, and the next stance from index 13.
        forces.extend([0.0; 4]);
        forces.extend([20.0; 12]);
        let windows = run(&mut seg, &forces);
        // The first window was discarded at the NaN; the stance after it did not make a window
        // of its own (it does not start at a touchdown); the next contact did.
        assert_eq!(seg.stats().non_finite_samples, 1);
        assert_eq!(seg.stats().windows_discarded, 1);
        assert_eq!(windows.len(), 1);
        assert_eq!(windows[0].0, 13);
        assert!(windows[0].2.iter().all(|v| v.is_finite()));
        // An infinite value in another channel counts as well.
        assert!(seg.push(&[f32::INFINITY, 0.0]).is_none());
        assert_eq!(seg.stats().non_finite_samples, 2);
    }

    #[test]
    fn a_slow_rise_is_cut_to_the_window_length() {
        let mut cfg = config();
        cfg.enter_dwell = 7;
        let mut seg = ContactSegmenter::new(cfg).unwrap();
        // Force between the thresholds for a long time, then above: the onset cannot reach back
        // further than the history holds.
        let mut forces = vec![0.0];
        forces.extend([6.0; 20]);
        forces.extend([30.0; 16]);
        let windows = run(&mut seg, &forces);
        assert_eq!(windows.len(), 1);
        let confirmed = windows[0].1;
        assert_eq!(confirmed, 27);
        assert_eq!(windows[0].0, confirmed + 1 - 8);
    }

    #[test]
    fn invalid_parameters_are_named() {
        let bad = |edit: fn(&mut ContactSegmenterConfig)| {
            let mut c = config();
            edit(&mut c);
            ContactSegmenter::new(c).unwrap_err()
        };
        assert_eq!(bad(|c| c.enter_threshold = f32::NAN).parameter, "enter_threshold");
        assert_eq!(bad(|c| c.exit_threshold = 11.0).parameter, "exit_threshold");
        assert_eq!(bad(|c| c.normal_channel = 2).parameter, "normal_channel");
        assert_eq!(bad(|c| c.enter_dwell = 8).parameter, "enter_dwell");
        assert_eq!(bad(|c| c.window_length = 1).parameter, "window_length");
        assert_eq!(bad(|c| c.onset_threshold = 5.0).parameter, "onset_threshold");
        assert_eq!(bad(|c| c.onset_threshold = -1.0).parameter, "onset_threshold");
        assert!(
            bad(|c| c.exit_threshold = 20.0)
                .to_string()
                .contains("below enter_threshold (10)")
        );
    }
}
