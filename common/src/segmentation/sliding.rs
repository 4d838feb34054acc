//! Fixed sliding windows: the last `window_length` samples, every `hop` samples.

use super::{SegmenterStats, StreamWindow};
use crate::error::InvalidParameter;

/// Parameters of a [`SlidingWindower`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SlidingWindowerConfig {
    pub channels: usize,
    pub window_length: usize,
    /// Samples between the starts of consecutive windows.
    pub hop: usize,
}

impl SlidingWindowerConfig {
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        super::check_channels(self.channels)?;
        if self.window_length == 0 {
            return Err(InvalidParameter::new("window_length", 0, "at least 1 sample"));
        }
        if self.hop == 0 || self.hop > self.window_length {
            return Err(InvalidParameter::new(
                "hop",
                self.hop,
                format!("1..={} samples (at most the window length)", self.window_length),
            ));
        }
        Ok(())
    }
}

/// Streams fixed windows.
///
/// Each sample is written twice into a buffer of two window lengths (at `i` and
/// `i + window_length`), so the last `window_length` samples are always one contiguous slice:
/// O(1) per sample, no copy when a window is handed out, no allocation after construction.
#[derive(Debug, Clone)]
pub struct SlidingWindower {
    config: SlidingWindowerConfig,
    buffer: Vec<f32>,
    next_index: u64,
    /// Consecutive finite samples since the start or the last non-finite one.
    run: u64,
    stats: SegmenterStats,
}

impl SlidingWindower {
    pub fn new(config: SlidingWindowerConfig) -> Result<Self, InvalidParameter> {
        config.validate()?;
        Ok(Self {
            config,
            buffer: vec![0.0; 2 * config.window_length * config.channels],
            next_index: 0,
            run: 0,
            stats: SegmenterStats::default(),
        })
    }

    pub fn config(&self) -> &SlidingWindowerConfig {
        &self.config
    }

    pub fn stats(&self) -> &SegmenterStats {
        &self.stats
    }

    /// Readings still to come before the next window is due (1: the next one completes it).
    pub fn readings_to_close(&self) -> usize {
        let length = self.config.window_length as u64;
        let hop = self.config.hop as u64;
        let due = if self.run < length {
            length - self.run
        } else {
            hop - (self.run - length) % hop
        };
        due as usize
    }

    /// Feeds one sample; returns a window when one is due. A non-finite sample is counted and
    /// restarts the fill, so no window contains it.
    ///
    /// # Panics
    /// If `sample` does not have `channels` values.
    pub fn push(&mut self, sample: &[f32]) -> Option<StreamWindow<'_>> {
        let SlidingWindowerConfig {
            channels,
            window_length,
            hop,
        } = self.config;
        let finite = self.stats.admit(sample, channels);
        let index = self.next_index;
        self.next_index += 1;
        if !finite {
            self.run = 0;
            return None;
        }
        let slot = (index % window_length as u64) as usize;
        for copy in [slot, slot + window_length] {
            self.buffer[copy * channels..(copy + 1) * channels].copy_from_slice(sample);
        }
        self.run += 1;
        let length = window_length as u64;
        if self.run < length || !(self.run - length).is_multiple_of(hop as u64) {
            return None;
        }
        self.stats.windows += 1;
        let start = slot + 1;
        Some(StreamWindow {
            first_index: index + 1 - length,
            confirmed_index: index,
            values: &self.buffer[start * channels..(start + window_length) * channels],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn windower(window_length: usize, hop: usize) -> SlidingWindower {
        SlidingWindower::new(SlidingWindowerConfig {
            channels: 1,
            window_length,
            hop,
        })
        .unwrap()
    }

    #[test]
    fn windows_are_the_last_samples_every_hop() {
        let mut w = windower(4, 2);
        let mut out = Vec::new();
        for i in 0..10 {
            if let Some(win) = w.push(&[i as f32]) {
                out.push((win.first_index, win.values.to_vec()));
            }
        }
        assert_eq!(
            out,
            vec![
                (0, vec![0.0, 1.0, 2.0, 3.0]),
                (2, vec![2.0, 3.0, 4.0, 5.0]),
                (4, vec![4.0, 5.0, 6.0, 7.0]),
                (6, vec![6.0, 7.0, 8.0, 9.0]),
            ]
        );
    }

    #[test]
    fn readings_to_close_counts_down_to_each_window() {
        let mut w = windower(4, 3);
        let mut counts = Vec::new();
        let mut windows = Vec::new();
        for i in 0..12 {
            counts.push(w.readings_to_close());
            if w.push(&[if i == 5 { f32::NAN } else { 1.0 }]).is_some() {
                windows.push(i);
            }
        }
        // A window at 3, a NaN at 5 restarts the fill: windows at 9 and then every 3.
        assert_eq!(windows, [3, 9]);
        assert_eq!(counts, [4, 3, 2, 1, 3, 2, 4, 3, 2, 1, 3, 2]);
    }

    #[test]
    fn a_non_finite_sample_restarts_the_fill() {
        let mut w = windower(3, 1);
        let forces = [1.0, 2.0, 3.0, f32::NAN, 4.0, 5.0, 6.0];
        let firsts: Vec<u64> = forces
            .iter()
            .filter_map(|&f| w.push(&[f]).map(|win| win.first_index))
            .collect();
        assert_eq!(firsts, vec![0, 4]);
        assert_eq!(w.stats().non_finite_samples, 1);
    }

    #[test]
    fn hop_longer_than_the_window_is_rejected() {
        let err = SlidingWindower::new(SlidingWindowerConfig {
            channels: 1,
            window_length: 4,
            hop: 5,
        })
        .unwrap_err();
        assert_eq!(err.parameter, "hop");
    }
}
