//! What the publisher replays: a source of ticks, one reading per stream (foot) per tick.

use std::path::Path;

use common::dataset::{ChannelStats, Modality, Split, WindowSet};
use common::dataset_files::{DataError, LoadedDataset, load_dataset};
use common::messages::{GroundTruth, MAX_CHANNELS};
use common::published::borealtc::{self, BorealRun, BorealTc, BorealTcProtocol};
use common::synthetic::{self, SyntheticConfig, SyntheticStream, plan_walks, synthetic_dataset};

/// One stream's reading at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The first `channel_count` values are meaningful.
    pub values: [f32; MAX_CHANNELS],
    pub truth: GroundTruth,
    /// `false` once the stream has ended (a recording shorter than the others): nothing is sent
    /// for it from then on.
    pub present: bool,
}

impl Default for Reading {
    fn default() -> Self {
        Self {
            values: [0.0; MAX_CHANNELS],
            truth: GroundTruth::UNKNOWN,
            present: true,
        }
    }
}

/// Why a source cannot be opened.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Parameter(#[from] common::InvalidParameter),
    #[error("{0}")]
    Empty(String),
}

/// A replayable multi-stream source.
pub trait SampleSource {
    /// One line for the start-up message.
    fn describe(&self) -> String;
    fn stream_count(&self) -> usize;
    fn channel_count(&self) -> usize;
    fn sample_rate_hz(&self) -> f64;
    fn modalities(&self) -> Vec<Modality>;
    /// Ticks the replay will have, for the progress bar.
    fn tick_count(&self) -> u64;
    /// Per-channel statistics of the source's training data: the unit of the perturbations.
    fn training_stats(&self) -> Result<ChannelStats, SourceError>;
    /// Fills one reading per stream with the next tick; `false` once the source is exhausted.
    fn next_tick(&mut self, readings: &mut [Reading]) -> bool;
}

/// Which part of the synthetic campaign to replay.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SyntheticSelection {
    /// Only the walks of this split.
    pub split: Option<Split>,
    /// At most this many walks per terrain (the first ones of the campaign).
    pub walks_per_terrain: Option<usize>,
    /// Each walk cut to at most this many seconds (a quick tour of the terrains).
    pub walk_seconds: Option<f64>,
    /// The replay stops after this many seconds.
    pub duration_s: Option<f64>,
}

/// The built-in synthetic four-foot stream, or a selection of its walks.
pub struct SyntheticSource {
    config: SyntheticConfig,
    selection: SyntheticSelection,
    stream: SyntheticStream,
    ticks: u64,
    emitted: u64,
}

impl SyntheticSource {
    pub fn new(seed: u64, selection: SyntheticSelection) -> Result<Self, SourceError> {
        let config = SyntheticConfig::with_seed(seed);
        config.validate()?;
        let window_s = config.window_length as f64 / config.sample_rate_hz;
        if let Some(walk_s) = selection.walk_seconds
            && !(walk_s.is_finite() && walk_s >= 2.0 * window_s)
        {
            return Err(SourceError::Empty(format!(
                "--walk-seconds {walk_s}: a walk needs at least {:.1} s (two windows)",
                2.0 * window_s
            )));
        }
        let mut per_terrain = std::collections::HashMap::new();
        let walks: Vec<_> = plan_walks(&config)
            .into_iter()
            .filter(|w| selection.split.is_none_or(|s| w.split == s))
            .filter(|w| {
                let taken = per_terrain.entry(w.terrain).or_insert(0usize);
                *taken += 1;
                selection.walks_per_terrain.is_none_or(|n| *taken <= n)
            })
            .map(|mut w| {
                if let Some(walk_s) = selection.walk_seconds {
                    w.duration_s = w.duration_s.min(walk_s);
                }
                w
            })
            .collect();
        if walks.is_empty() {
            return Err(SourceError::Empty(format!(
                "the synthetic campaign of seed {seed} has no walks in that selection"
            )));
        }
        let campaign_s: f64 = walks.iter().map(|w| w.duration_s).sum();
        let replay_s = selection.duration_s.map_or(campaign_s, |d| d.min(campaign_s));
        let ticks = (replay_s * config.sample_rate_hz).ceil() as u64;
        let stream = SyntheticStream::from_walks(&config, walks);
        Ok(Self {
            config,
            selection,
            stream,
            ticks,
            emitted: 0,
        })
    }
}

impl SampleSource for SyntheticSource {
    fn describe(&self) -> String {
        let walks = self.stream.walks().len();
        let split = self
            .selection
            .split
            .map_or("all".to_owned(), |s| s.name().to_owned());
        let terrains: std::collections::BTreeSet<&str> =
            self.stream.walks().iter().map(|w| w.terrain.name()).collect();
        format!(
            "synthetic stream, seed {}, {walks} walks (split: {split}; {}), {:.1} s at {} Hz",
            self.config.seed,
            terrains.into_iter().collect::<Vec<_>>().join(", "),
            self.ticks as f64 / self.config.sample_rate_hz,
            self.config.sample_rate_hz
        )
    }

    fn stream_count(&self) -> usize {
        synthetic::FEET
    }

    fn channel_count(&self) -> usize {
        synthetic::CHANNELS
    }

    fn sample_rate_hz(&self) -> f64 {
        self.config.sample_rate_hz
    }

    fn modalities(&self) -> Vec<Modality> {
        synthetic::modalities()
    }

    fn tick_count(&self) -> u64 {
        self.ticks
    }

    fn training_stats(&self) -> Result<ChannelStats, SourceError> {
        // The statistics the shipped model normalises with: its campaign's training windows.
        let data = synthetic_dataset(&self.config)?;
        Ok(ChannelStats::from_training(&data.dataset.train))
    }

    fn next_tick(&mut self, readings: &mut [Reading]) -> bool {
        if self.emitted >= self.ticks {
            return false;
        }
        let Some(tick) = self.stream.next() else {
            return false;
        };
        for (reading, foot) in readings.iter_mut().zip(&tick.feet) {
            reading.values[..synthetic::CHANNELS].copy_from_slice(&foot.values);
            reading.truth = foot.truth;
        }
        self.emitted += 1;
        true
    }
}

/// The windows of a data set directory (as `terrain synth` writes) stitched into continuous
/// streams: window after window, each followed by a swing gap of zero readings, dealt round
/// robin to the streams, so that the classifier must find every contact itself.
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
    pub fn open(dir: &Path, split: Split, streams: usize, gap: usize) -> Result<Self, SourceError> {
        if !dir.is_dir() {
            return Err(SourceError::Data(DataError::File {
                path: dir.to_owned(),
                reason: "expected a data set directory written by `terrain synth`".into(),
            }));
        }
        let data = load_dataset(&dir.to_string_lossy())?;
        let windows = data.dataset.split(split).len();
        if windows == 0 {
            return Err(SourceError::Empty(format!(
                "{}: the {} split has no windows",
                dir.display(),
                split.name()
            )));
        }
        if data.dataset.info.channel_count() > MAX_CHANNELS {
            return Err(SourceError::Empty(format!(
                "{}: {} channels, a reading carries at most {MAX_CHANNELS}",
                dir.display(),
                data.dataset.info.channel_count()
            )));
        }
        let per_stream = windows.div_ceil(streams);
        let length = data.dataset.info.window_length;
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

/// Which BorealTC runs to replay.
#[derive(Debug, Clone, PartialEq)]
pub enum RunSelection {
    /// Runs by name (`SNOW/03`).
    Named(Vec<String>),
    /// The test runs of fold `fold` of `folds` of the recording-disjoint protocol of
    /// `terrain cv`: the runs its fold model was trained without.
    Fold { fold: usize, folds: usize },
}

/// BorealTC runs replayed at their recorded rate, one stream per run, all starting together; a run's
/// stream ends with the run. Wheel data is held onto the IMU timestamps as in training.
pub struct BorealTcRuns {
    dir: std::path::PathBuf,
    runs: Vec<BorealRun>,
    class_names: Vec<String>,
    sample_rate_hz: f64,
    /// Of the runs not replayed (all runs when every run is): the perturbations' unit.
    stats: ChannelStats,
    cursor: usize,
}

impl BorealTcRuns {
    pub fn open(dir: &Path, selection: &RunSelection) -> Result<Self, SourceError> {
        let data = BorealTc::read(dir)?;
        let chosen: Vec<usize> = match selection {
            RunSelection::Named(names) => names
                .iter()
                .map(|name| {
                    data.runs.iter().position(|r| r.name == *name).ok_or_else(|| {
                        SourceError::Empty(format!(
                            "{}: no run {name:?} (runs are named CLASS/NN, for example {})",
                            dir.display(),
                            data.runs[0].name
                        ))
                    })
                })
                .collect::<Result<_, _>>()?,
            RunSelection::Fold { fold, folds } => {
                if *folds < 3 || fold >= folds {
                    return Err(SourceError::Empty(format!(
                        "--fold {fold} of --folds {folds}: expected at least 3 folds and a fold in 0..{folds}"
                    )));
                }
                let fold_of_run = data.recording_folds(&BorealTcProtocol::default(), *folds);
                (0..data.runs.len())
                    .filter(|&r| fold_of_run[r] == Some(*fold))
                    .collect()
            }
        };
        if chosen.is_empty() {
            return Err(SourceError::Empty(format!(
                "{}: no runs in that selection",
                dir.display()
            )));
        }
        let rest: Vec<usize> = (0..data.runs.len()).filter(|r| !chosen.contains(r)).collect();
        // Every reading of those runs as one long window: the statistics are over time steps.
        let readings: Vec<f32> = (if rest.is_empty() { &chosen } else { &rest })
            .iter()
            .flat_map(|&r| data.runs[r].samples.iter().copied())
            .collect();
        let steps = readings.len() / borealtc::CHANNELS;
        let mut background = WindowSet::empty(steps, borealtc::CHANNELS);
        background.push(&readings, 0, 0);
        Ok(Self {
            dir: dir.to_owned(),
            stats: ChannelStats::from_training(&background),
            class_names: data.class_names.clone(),
            sample_rate_hz: data.sample_rate_hz,
            runs: chosen.into_iter().map(|r| data.runs[r].clone()).collect(),
            cursor: 0,
        })
    }
}

impl SampleSource for BorealTcRuns {
    fn describe(&self) -> String {
        let names: Vec<&str> = self.runs.iter().map(|r| r.name.as_str()).collect();
        format!(
            "BorealTC {}: {} runs, one stream each ({}), {:.1} s at {} Hz; classes {}",
            self.dir.display(),
            self.runs.len(),
            names.join(", "),
            self.tick_count() as f64 / self.sample_rate_hz,
            self.sample_rate_hz,
            self.class_names.join(", ")
        )
    }

    fn stream_count(&self) -> usize {
        self.runs.len()
    }

    fn channel_count(&self) -> usize {
        borealtc::CHANNELS
    }

    fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }

    fn modalities(&self) -> Vec<Modality> {
        borealtc::modalities()
    }

    fn tick_count(&self) -> u64 {
        self.runs.iter().map(BorealRun::len).max().unwrap_or(0) as u64
    }

    fn training_stats(&self) -> Result<ChannelStats, SourceError> {
        Ok(self.stats.clone())
    }

    fn next_tick(&mut self, readings: &mut [Reading]) -> bool {
        if self.cursor as u64 >= self.tick_count() {
            return false;
        }
        for (reading, run) in readings.iter_mut().zip(&self.runs) {
            reading.present = self.cursor < run.len();
            if reading.present {
                reading.values[..borealtc::CHANNELS].copy_from_slice(run.sample(self.cursor));
                // The whole run is one stretch on one terrain: "contact" 0 of its stream.
                reading.truth = GroundTruth::stance(run.class, 0);
            }
        }
        self.cursor += 1;
        true
    }
}

#[cfg(test)]
mod tests {
    use common::dataset::{Dataset, DatasetInfo, WindowSet};
    use common::dataset_files::write_dataset;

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

    #[test]
    fn a_tour_takes_one_short_walk_per_terrain() {
        let selection = SyntheticSelection {
            split: Some(Split::Test),
            walks_per_terrain: Some(1),
            walk_seconds: Some(2.5),
            duration_s: None,
        };
        let source = SyntheticSource::new(0, selection).unwrap();
        assert_eq!(source.tick_count(), 8 * 1000);
        assert!(source.describe().contains("8 walks"), "{}", source.describe());
        let too_short = SyntheticSelection {
            walk_seconds: Some(0.5),
            ..selection
        };
        assert!(SyntheticSource::new(0, too_short).is_err());
    }
}
