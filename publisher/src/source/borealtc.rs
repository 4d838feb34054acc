//! BorealTC runs replayed at their recorded rate, one stream per run.

use std::path::Path;

use common::dataset::{ChannelStats, Modality, WindowSet};
use common::messages::GroundTruth;
use terrain_data::published::borealtc::{self, BorealRun, BorealTc, BorealTcProtocol};

use super::{Reading, SampleSource, SourceError};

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
