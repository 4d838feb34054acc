//! A data set's windows (a `terrain synth` directory's, a PUTany pickle's) stitched into
//! continuous streams with swing gaps.

use std::path::Path;

use common::dataset::{ChannelStats, Modality, Split};
use common::messages::{GroundTruth, MAX_CHANNELS};
use terrain_data::dataset_files::{DataError, LoadedDataset, load_dataset};

use super::{Reading, SampleSource, SourceError};

/// The windows of a data set (a directory as `terrain synth` writes, or a PUTany pickle)
/// stitched into continuous streams: window after window, each followed by a swing gap of zero
/// readings, dealt round robin to the streams, so that the classifier must find every contact
/// itself.
pub struct StitchedWindows {
    data: LoadedDataset,
    split: Split,
    streams: usize,
    gap: usize,
    /// Ticks emitted so far; every stream is at the same position.
    cursor: usize,
    ticks: u64,
}

impl StitchedWindows {
    /// The `split` windows of a data set directory written by `terrain synth`.
    pub fn open(dir: &Path, split: Split, streams: usize, gap: usize) -> Result<Self, SourceError> {
        if !dir.is_dir() {
            return Err(SourceError::Data(DataError::File {
                path: dir.to_owned(),
                reason: "expected a data set directory written by `terrain synth`".into(),
            }));
        }
        Self::new(dir, load_dataset(&dir.to_string_lossy())?, split, streams, gap)
    }

    /// The `split` windows of a data set already read from `origin` (a PUTany pickle, say).
    pub fn new(
        origin: &Path,
        data: LoadedDataset,
        split: Split,
        streams: usize,
        gap: usize,
    ) -> Result<Self, SourceError> {
        let info = &data.dataset.info;
        let windows = data.dataset.split(split).len();
        if windows == 0 {
            return Err(SourceError::Empty(format!(
                "{}: the {} split has no windows",
                origin.display(),
                split.name()
            )));
        }
        if info.channel_count() > MAX_CHANNELS {
            return Err(SourceError::Empty(format!(
                "{}: {} channels, a reading carries at most {MAX_CHANNELS}",
                origin.display(),
                info.channel_count()
            )));
        }
        let per_stream = windows.div_ceil(streams);
        let length = info.window_length;
        Ok(Self {
            ticks: (per_stream * (length + gap)) as u64,
            data,
            split,
            streams,
            gap,
            cursor: 0,
        })
    }
}

impl SampleSource for StitchedWindows {
    fn describe(&self) -> String {
        let info = &self.data.dataset.info;
        format!(
            "{} ({} split): {} windows of {} x {} on {} streams, {}-sample swing gaps, at {} Hz",
            info.name,
            self.split.name(),
            self.data.dataset.split(self.split).len(),
            info.window_length,
            info.channel_count(),
            self.streams,
            self.gap,
            info.sample_rate_hz
        )
    }

    fn stream_count(&self) -> usize {
        self.streams
    }

    fn channel_count(&self) -> usize {
        self.data.dataset.info.channel_count()
    }

    fn sample_rate_hz(&self) -> f64 {
        self.data.dataset.info.sample_rate_hz
    }

    fn modalities(&self) -> Vec<Modality> {
        self.data.dataset.info.modalities.clone()
    }

    fn tick_count(&self) -> u64 {
        self.ticks
    }

    fn training_stats(&self) -> Result<ChannelStats, SourceError> {
        Ok(self.data.normalisation.clone())
    }

    fn next_tick(&mut self, readings: &mut [Reading]) -> bool {
        if self.cursor as u64 >= self.ticks {
            return false;
        }
        let set = self.data.dataset.split(self.split);
        let length = set.window_length();
        let channels = set.channel_count();
        let (rank, offset) = (
            self.cursor / (length + self.gap),
            self.cursor % (length + self.gap),
        );
        for (stream, reading) in readings.iter_mut().enumerate() {
            let index = rank * self.streams + stream;
            let label = set.labels.get(index).copied().unwrap_or(GroundTruth::NO_TERRAIN);
            reading.values[..channels].fill(0.0);
            reading.truth = GroundTruth::swing(label);
            if index < set.len() && offset < length {
                let window = set.window(index);
                for (value, &raw) in reading.values.iter_mut().zip(window.row(offset)) {
                    *value = raw;
                }
                reading.truth = GroundTruth::stance(label, rank as u32);
            }
        }
        self.cursor += 1;
        true
    }
}

#[cfg(test)]
mod tests {
    use common::dataset::{Dataset, DatasetInfo, WindowSet};
    use terrain_data::dataset_files::write_dataset;

    use super::*;

    /// Three test windows of 4 x 2, window `w` holding `10 * w + t` on channel 0 at time `t`.
    fn write_tiny_dataset(dir: &Path) {
        let mut test = WindowSet::empty(4, 2);
        for w in 0..3u16 {
            let values: Vec<f32> = (0..4).flat_map(|t| [f32::from(10 * w + t), -1.0]).collect();
            test.push(&values, w % 2, u32::from(w));
        }
        let mut train = WindowSet::empty(4, 2);
        train.push(&[1.0; 8], 0, 0);
        train.push(&[3.0; 8], 1, 1);
        let info = DatasetInfo {
            name: "tiny".into(),
            class_names: vec!["a".into(), "b".into()],
            channel_names: vec!["fz".into(), "tx".into()],
            modalities: vec![Modality::new("force", 0..1), Modality::new("torque", 1..2)],
            sample_rate_hz: 400.0,
            window_length: 4,
            windowing: Default::default(),
        };
        let dataset = Dataset {
            info,
            train,
            validation: WindowSet::empty(4, 2),
            test,
        };
        write_dataset(&LoadedDataset::from_dataset(dataset), dir).unwrap();
    }

    #[test]
    fn windows_are_dealt_to_streams_with_swing_gaps_and_truth() {
        let dir = std::env::temp_dir().join(format!("publisher-stitch-{}", std::process::id()));
        write_tiny_dataset(&dir);
        let mut source = StitchedWindows::open(&dir, Split::Test, 2, 3).unwrap();
        assert_eq!(
            (source.stream_count(), source.channel_count(), source.tick_count()),
            (2, 2, 14)
        );
        let mut readings = vec![Reading::default(); 2];
        let mut ticks = Vec::new();
        while source.next_tick(&mut readings) {
            ticks.push(readings.clone());
        }
        assert_eq!(ticks.len(), 14);
        // Stream 0 has windows 0 and 2, stream 1 window 1 and then swing.
        let stream0: Vec<f32> = ticks.iter().map(|t| t[0].values[0]).collect();
        assert_eq!(
            stream0,
            [
                0.0, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 20.0, 21.0, 22.0, 23.0, 0.0, 0.0, 0.0
            ]
        );
        let stream1: Vec<f32> = ticks.iter().map(|t| t[1].values[0]).collect();
        assert_eq!(stream1[..4], [10.0, 11.0, 12.0, 13.0]);
        assert!(stream1[4..].iter().all(|&v| v == 0.0));
        assert_eq!(ticks[8][0].truth, GroundTruth::stance(0, 1));
        assert_eq!(ticks[1][1].truth, GroundTruth::stance(1, 0));
        assert!(!ticks[5][0].truth.is_stance());
        assert_eq!(source.training_stats().unwrap().mean, vec![2.0, 2.0]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_directory_and_an_empty_split_are_named() {
        let missing = StitchedWindows::open(Path::new("/nonexistent/set"), Split::Test, 4, 80);
        assert!(missing.err().unwrap().to_string().contains("/nonexistent/set"));
        let dir = std::env::temp_dir().join(format!("publisher-empty-{}", std::process::id()));
        write_tiny_dataset(&dir);
        let empty = StitchedWindows::open(&dir, Split::Validation, 4, 80);
        assert!(
            empty
                .err()
                .unwrap()
                .to_string()
                .contains("validation split has no windows")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
