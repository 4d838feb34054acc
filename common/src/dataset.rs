//! The dataset vocabulary every tool shares: labelled windows, splits, modalities and the
//! per-channel normalisation statistics.

use std::ops::{Range, RangeInclusive};

use ndarray::{Array3, ArrayView2, Axis};
use serde::{Deserialize, Serialize};

/// Which part of a data set a window belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Validation,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Validation, Split::Test];

    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

/// A named group of channels that measure one physical quantity (force, torque, gyroscope...).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Modality {
    pub name: String,
    /// Channel indices, half-open.
    pub channels: Range<usize>,
}

impl Modality {
    pub fn new(name: &str, channels: Range<usize>) -> Self {
        Self {
            name: name.to_owned(),
            channels,
        }
    }
}

/// How a stream is cut into windows: the data set decides, and its models carry it to the
/// classifier.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Windowing {
    /// One window per foot contact, from its onset (legged robots with foot sensors).
    #[default]
    Contact,
    /// Fixed windows every `hop` samples (robots without foot contacts).
    Sliding { hop: usize },
}

/// What the windows of a data set are: everything a model needs besides the numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    pub name: String,
    pub class_names: Vec<String>,
    pub channel_names: Vec<String>,
    pub modalities: Vec<Modality>,
    pub sample_rate_hz: f64,
    pub window_length: usize,
    /// Contact windows for the legged data sets; manifests written before this field existed
    /// held only those.
    #[serde(default)]
    pub windowing: Windowing,
}

impl DatasetInfo {
    pub fn channel_count(&self) -> usize {
        self.channel_names.len()
    }

    pub fn class_count(&self) -> usize {
        self.class_names.len()
    }

    /// Refuses a description no window can have; see [`check_layout`].
    pub fn validate(&self) -> Result<(), String> {
        check_layout(
            self.channel_count(),
            self.class_count(),
            self.window_length,
            &self.modalities,
            self.sample_rate_hz,
        )
    }
}

/// The sample rates a stream may have, from a slow IMU to a fast F/T sensor with room on both
/// sides. A rate far below would pace a replay at one reading per eternity, and round a data
/// set's window lengths to 0 samples.
pub const SENSOR_RATES_HZ: RangeInclusive<f64> = 0.1..=1e6;

/// Refuses a sample rate outside [`SENSOR_RATES_HZ`], naming the range.
pub fn check_sample_rate(sample_rate_hz: f64) -> Result<(), String> {
    if SENSOR_RATES_HZ.contains(&sample_rate_hz) {
        Ok(())
    } else {
        Err(format!(
            "sample rate {sample_rate_hz} Hz (expected {} to {} Hz)",
            SENSOR_RATES_HZ.start(),
            SENSOR_RATES_HZ.end()
        ))
    }
}

/// What windows must be, wherever it is declared (a data set's manifest, a model file's
/// metadata): at least one channel and a window of one sample, two classes, each modality a
/// non-empty range of the channels, and a sample rate a sensor can have ([`SENSOR_RATES_HZ`]).
pub fn check_layout(
    channels: usize,
    classes: usize,
    window_length: usize,
    modalities: &[Modality],
    sample_rate_hz: f64,
) -> Result<(), String> {
    if channels == 0 || classes < 2 || window_length == 0 {
        return Err(format!(
            "{channels} channels, {classes} classes and a window of {window_length} samples (expected at least 1, 2 and 1)"
        ));
    }
    if let Some(m) = modalities
        .iter()
        .find(|m| m.channels.end > channels || m.channels.is_empty())
    {
        return Err(format!(
            "modality {} covers channels {:?}, outside 0..{channels}",
            m.name, m.channels
        ));
    }
    check_sample_rate(sample_rate_hz)
}

/// Labelled windows of one split: `windows[[i, t, c]]` is channel `c` at time step `t` of
/// window `i`; `labels[i]` its class; `groups[i]` the recording (walk, run) it was cut from,
/// which is what splits and cross-validation folds are drawn over.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowSet {
    pub windows: Array3<f32>,
    pub labels: Vec<u16>,
    pub groups: Vec<u32>,
}

impl WindowSet {
    /// An empty set of windows of the given shape, to push into.
    pub fn empty(window_length: usize, channels: usize) -> Self {
        Self {
            windows: Array3::zeros((0, window_length, channels)),
            labels: Vec::new(),
            groups: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.labels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    pub fn window_length(&self) -> usize {
        self.windows.shape()[1]
    }

    pub fn channel_count(&self) -> usize {
        self.windows.shape()[2]
    }

    pub fn window(&self, index: usize) -> ArrayView2<'_, f32> {
        self.windows.index_axis(Axis(0), index)
    }

    /// Appends one window given row-major as `window_length x channels` values.
    ///
    /// # Panics
    /// If `values` has another length: a programming error of the caller, not bad input.
    #[expect(
        clippy::expect_used,
        reason = "a window of the set's own shape always makes a view and a row of its array"
    )]
    pub fn push(&mut self, values: &[f32], label: u16, group: u32) {
        let shape = (self.window_length(), self.channel_count());
        let view = ArrayView2::from_shape(shape, values).expect("window of the set's shape");
        self.windows.push(Axis(0), view).expect("shapes agree");
        self.labels.push(label);
        self.groups.push(group);
    }

    /// The windows at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> WindowSet {
        Self {
            windows: self.windows.select(Axis(0), indices),
            labels: indices.iter().map(|&i| self.labels[i]).collect(),
            groups: indices.iter().map(|&i| self.groups[i]).collect(),
        }
    }

    /// Windows per class, for `class_count` classes.
    pub fn class_counts(&self, class_count: usize) -> Vec<usize> {
        let mut counts = vec![0; class_count];
        for &label in &self.labels {
            counts[usize::from(label)] += 1;
        }
        counts
    }
}

/// A data set cut into its three splits.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub info: DatasetInfo,
    pub train: WindowSet,
    pub validation: WindowSet,
    pub test: WindowSet,
}

impl Dataset {
    pub fn split(&self, split: Split) -> &WindowSet {
        match split {
            Split::Train => &self.train,
            Split::Validation => &self.validation,
            Split::Test => &self.test,
        }
    }
}

/// Per-channel mean and standard deviation, computed on training data only and applied to every
/// split and to the live stream (z-scores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelStats {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl ChannelStats {
    /// A standard deviation below this is treated as this, so that a constant channel maps to 0
    /// instead of dividing by zero.
    pub const MIN_STD: f32 = 1e-6;

    /// Refuses statistics that would turn a channel's readings into NaN or infinity: one mean
    /// and one std per channel of `channel_names`, finite, each std at least [`Self::MIN_STD`].
    pub fn check(&self, channel_names: &[String]) -> Result<(), String> {
        let channels = channel_names.len();
        if self.mean.len() != channels || self.std.len() != channels {
            return Err(format!(
                "normalisation for {} / {} channels, but {channels} channels are named",
                self.mean.len(),
                self.std.len()
            ));
        }
        match (0..channels)
            .find(|&c| !(self.mean[c].is_finite() && self.std[c].is_finite() && self.std[c] >= Self::MIN_STD))
        {
            Some(c) => Err(format!(
                "normalisation of channel {c} ({}): mean {} and std {} (expected a finite mean and a finite std of at least {:e})",
                channel_names[c],
                self.mean[c],
                self.std[c],
                Self::MIN_STD
            )),
            None => Ok(()),
        }
    }

    /// Statistics over every time step of every window of `training` (in f64, so that millions
    /// of samples do not lose precision).
    pub fn from_training(training: &WindowSet) -> Self {
        let channels = training.channel_count();
        let mut sum = vec![0f64; channels];
        let mut sum_sq = vec![0f64; channels];
        let mut count = 0u64;
        // One lane = one time step's channels.
        for row in training.windows.lanes(Axis(2)) {
            for (c, &v) in row.iter().enumerate() {
                sum[c] += f64::from(v);
                sum_sq[c] += f64::from(v) * f64::from(v);
            }
            count += 1;
        }
        let n = count.max(1) as f64;
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let std = sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| ((sq / n - m * m).max(0.0).sqrt() as f32).max(Self::MIN_STD))
            .collect();
        Self {
            mean: mean.into_iter().map(|m| m as f32).collect(),
            std,
        }
    }

    /// Z-scores one sample's channels in place.
    pub fn normalise_sample(&self, sample: &mut [f32]) {
        for ((v, m), s) in sample.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }

    /// Z-scores every window of `set` in place.
    #[expect(
        clippy::expect_used,
        reason = "the set's arrays are built here in standard layout"
    )]
    pub fn normalise(&self, set: &mut WindowSet) {
        for mut row in set.windows.lanes_mut(Axis(2)) {
            self.normalise_sample(row.as_slice_mut().expect("standard layout"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set() -> WindowSet {
        let mut set = WindowSet::empty(2, 2);
        set.push(&[1.0, 10.0, 3.0, 10.0], 0, 0);
        set.push(&[5.0, 10.0, 7.0, 10.0], 1, 1);
        set
    }

    #[test]
    fn stats_are_per_channel_over_all_time_steps() {
        let stats = ChannelStats::from_training(&set());
        assert_eq!(stats.mean, vec![4.0, 10.0]);
        // Values 1, 3, 5, 7: population std sqrt(5).
        assert!((stats.std[0] - 5f32.sqrt()).abs() < 1e-6);
        // A constant channel gets the floor, not zero.
        assert_eq!(stats.std[1], ChannelStats::MIN_STD);
    }

    #[test]
    fn normalising_training_data_gives_zero_mean_unit_std() {
        let mut data = set();
        let stats = ChannelStats::from_training(&data);
        stats.normalise(&mut data);
        let again = ChannelStats::from_training(&data);
        assert!(again.mean[0].abs() < 1e-6);
        assert!((again.std[0] - 1.0).abs() < 1e-6);
        assert_eq!(data.window(0)[[0, 1]], 0.0);
    }

    #[test]
    fn class_counts_and_shape() {
        let data = set();
        assert_eq!(data.class_counts(3), vec![1, 1, 0]);
        assert_eq!(
            (data.len(), data.window_length(), data.channel_count()),
            (2, 2, 2)
        );
        assert_eq!(data.window(1)[[1, 0]], 7.0);
        let picked = data.select(&[1, 1, 0]);
        assert_eq!(picked.labels, [1, 1, 0]);
        assert_eq!(picked.groups, [1, 1, 0]);
        assert_eq!(picked.window(2), data.window(0));
    }
}
