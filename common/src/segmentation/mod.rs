//! Windows from continuous streams, the way the classifier forms them live.
//!
//! - [`ContactSegmenter`]: one window per foot contact (legged robots with foot F/T sensors);
//! - [`SlidingWindower`]: fixed windows every hop (robots without foot contacts, such as the
//!   wheeled BorealTC robot);
//! - [`ContactMatcher`]: how the found contacts compare with the ground truth.
//!
//! ```
//! use common::segmentation::{ContactSegmenter, ContactSegmenterConfig};
//!
//! let config = ContactSegmenterConfig::synthetic_ft();
//! let mut segmenter = ContactSegmenter::new(config)?;
//! let mut reading = [0.0f32; 6];
//! let mut windows = Vec::new();
//! // Swing, a stance of 400 readings at 200 N on the normal force, swing again.
//! for i in 0..1000 {
//!     reading[config.normal_channel] = if (100..500).contains(&i) { 200.0 } else { 0.0 };
//!     if let Some(window) = segmenter.push(&reading) {
//!         windows.push((window.first_index, window.values.len()));
//!     }
//! }
//! // One contact: one window of 160 readings of 6 channels, from the touchdown.
//! assert_eq!(windows, [(100, 160 * 6)]);
//! # Ok::<(), common::InvalidParameter>(())
//! ```

mod contact;
mod evaluation;
mod sliding;

pub use contact::{ContactSegmenter, ContactSegmenterConfig};
pub use evaluation::{ContactMatcher, SegmentationEvaluation, TrueContact};
pub use sliding::{SlidingWindower, SlidingWindowerConfig};

/// A complete window, borrowed from the segmenter until the next sample is pushed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamWindow<'a> {
    /// Index (in the stream, from 0) of the window's first sample.
    pub first_index: u64,
    /// Index of the sample at which the window was decided: the confirmed contact for the
    /// contact segmenter, the last sample for the sliding windower.
    pub confirmed_index: u64,
    /// `window_length x channels` values, row-major (time-major).
    pub values: &'a [f32],
}

/// Checks a channel count both segmenters accept: what one [`crate::messages::SensorSample`]
/// carries.
fn check_channels(channels: usize) -> Result<(), crate::InvalidParameter> {
    if channels == 0 || channels > crate::messages::MAX_CHANNELS {
        return Err(crate::InvalidParameter::new(
            "channels",
            channels,
            format!("1..={}", crate::messages::MAX_CHANNELS),
        ));
    }
    Ok(())
}

/// Counters a segmenter keeps, for status lines and reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SegmenterStats {
    pub samples: u64,
    /// Contacts confirmed (contact segmenter only).
    pub contacts: u64,
    pub windows: u64,
    /// Samples with a NaN or infinite value, never passed into a window.
    pub non_finite_samples: u64,
    /// Windows abandoned because a non-finite sample arrived while they were filling.
    pub windows_discarded: u64,
    /// Contacts confirmed while the previous contact's window was still filling, which got no
    /// window of their own.
    pub overlapping_contacts: u64,
}

impl SegmenterStats {
    /// Counts an incoming sample; returns whether all its values are finite (a non-finite one
    /// is counted as such and must not enter a window).
    ///
    /// # Panics
    /// If `sample` does not have `channels` values: the caller's stream is misconfigured.
    fn admit(&mut self, sample: &[f32], channels: usize) -> bool {
        assert_eq!(
            sample.len(),
            channels,
            "sample of {} channels, segmenter configured for {channels}",
            sample.len()
        );
        self.samples += 1;
        let finite = sample.iter().all(|v| v.is_finite());
        if !finite {
            self.non_finite_samples += 1;
        }
        finite
    }
}
