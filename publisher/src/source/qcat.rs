//! QCAT trials replayed as the robot recorded them, one stream per trial.

use std::path::{Path, PathBuf};

use common::dataset::{ChannelStats, Modality, WindowSet};
use common::messages::GroundTruth;
use terrain_data::published::qcat::{self, QcatTrial};

use super::{Reading, SampleSource, SourceError};

/// QCAT trials replayed at 100 Hz, one continuous stream per trial (the 12 foot forces, then
/// the 10 IMU values), all starting together; a trial's stream ends with the trial. Unlike
/// training, which cuts each trial into 8 equal padded steps, nothing is cut: the classifier's
/// contact segmenter finds the steps itself.
pub struct QcatTrials {
    dir: PathBuf,
    trials: Vec<QcatTrial>,
    /// Of the replayed trials: the perturbations' unit (QCAT publishes no normalisation; the
    /// models' own are their training folds').
    stats: ChannelStats,
    cursor: usize,
}

impl QcatTrials {
    /// The trials named `TERRAIN_SPEED/TRIAL` (`2_3/1`) in `dir`.
    pub fn open(dir: &Path, names: &[String]) -> Result<Self, SourceError> {
        if names.is_empty() {
            return Err(SourceError::Empty(
                "--qcat needs --runs TERRAIN_SPEED/TRIAL,...: which trials to replay".into(),
            ));
        }
        let mut trials = Vec::with_capacity(names.len());
        for name in names {
            let (terrain, speed, trial) = parse_name(name).ok_or_else(|| {
                SourceError::Empty(format!(
                    "--runs {name:?}: expected a QCAT trial as TERRAIN_SPEED/TRIAL, terrain 0..{}, speed {}..={} (2_3/1)",
                    qcat::TERRAINS,
                    qcat::SPEEDS.start(),
                    qcat::SPEEDS.end()
                ))
            })?;
            let mut of_file = qcat::read_terrain_speed(dir, terrain, speed)?;
            let found: Vec<i64> = of_file.iter().map(|t| t.trial).collect();
            let at = of_file.iter().position(|t| t.trial == trial).ok_or_else(|| {
                SourceError::Empty(format!(
                    "{}: no trial {trial} of terrain {terrain} at speed {speed} (its files have trials {found:?})",
                    dir.display()
                ))
            })?;
            let chosen = of_file.swap_remove(at);
            if chosen.is_empty() {
                return Err(SourceError::Empty(format!(
                    "{}: trial {name} has no rows",
                    dir.display()
                )));
            }
            trials.push(chosen);
        }
        // Every row of the replayed trials as one long window: the statistics are over time steps.
        let rows: Vec<f32> = trials.iter().flat_map(|t| t.rows.iter().copied()).collect();
        let mut background = WindowSet::empty(rows.len() / qcat::CHANNELS, qcat::CHANNELS);
        background.push(&rows, 0, 0);
        Ok(Self {
            dir: dir.to_owned(),
            stats: ChannelStats::from_training(&background),
            trials,
            cursor: 0,
        })
    }
}

/// `2_3/1` as (terrain 2, speed 3, trial 1), terrain and speed in QCAT's ranges.
fn parse_name(name: &str) -> Option<(u16, u32, i64)> {
    let (file, trial) = name.split_once('/')?;
    let (terrain, speed) = file.split_once('_')?;
    let (terrain, speed): (u16, u32) = (terrain.parse().ok()?, speed.parse().ok()?);
    ((terrain as usize) < qcat::TERRAINS && qcat::SPEEDS.contains(&speed)).then_some((
        terrain,
        speed,
        trial.parse().ok()?,
    ))
}

impl SampleSource for QcatTrials {
    fn describe(&self) -> String {
        let names: Vec<String> = self.trials.iter().map(QcatTrial::name).collect();
        format!(
            "QCAT {}: {} trials, one stream each ({}), {:.1} s at {} Hz",
            self.dir.display(),
            self.trials.len(),
            names.join(", "),
            self.tick_count() as f64 / qcat::SAMPLE_RATE_HZ,
            qcat::SAMPLE_RATE_HZ
        )
    }

    fn stream_count(&self) -> usize {
        self.trials.len()
    }

    fn channel_count(&self) -> usize {
        qcat::CHANNELS
    }

    fn sample_rate_hz(&self) -> f64 {
        qcat::SAMPLE_RATE_HZ
    }

    fn modalities(&self) -> Vec<Modality> {
        qcat::info(&self.dir).modalities
    }

    fn tick_count(&self) -> u64 {
        self.trials.iter().map(QcatTrial::len).max().unwrap_or(0) as u64
    }

    fn training_stats(&self) -> Result<ChannelStats, SourceError> {
        Ok(self.stats.clone())
    }

    fn next_tick(&mut self, readings: &mut [Reading]) -> bool {
        if self.cursor as u64 >= self.tick_count() {
            return false;
        }
        for (reading, trial) in readings.iter_mut().zip(&self.trials) {
            reading.present = self.cursor < trial.len();
            if reading.present {
                reading.values[..qcat::CHANNELS].copy_from_slice(trial.sample(self.cursor));
                // The files say nothing about when a foot touches down: the whole trial is one
                // stretch on one terrain, "contact" 0 of its stream.
                reading.truth = GroundTruth::stance(trial.terrain, 0);
            }
        }
        self.cursor += 1;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../common/data/tests/fixtures/qcat")
    }

    #[test]
    fn named_trials_replay_row_by_row_each_on_its_own_stream() {
        let names = ["2_1/0".to_owned(), "2_3/1".to_owned()];
        let mut source = QcatTrials::open(&fixture(), &names).unwrap();
        // The walk of terrain 2 (8 cycles of 190 rows) and a 42-row trial (its raw file's 42
        // rows; the IMU file has 43).
        assert_eq!(
            (source.stream_count(), source.channel_count(), source.tick_count()),
            (2, 22, 1520)
        );
        assert!(
            source
                .describe()
                .contains("2 trials, one stream each (2_1/0, 2_3/1), 15.2 s")
        );
        let mut readings = vec![Reading::default(); 2];
        let mut ticks = Vec::new();
        while source.next_tick(&mut readings) {
            ticks.push(readings.clone());
        }
        assert_eq!(ticks.len(), 1520);
        // The short trial: the reader's values (see the fixture's make_fixture.py), forces then
        // IMU, and then nothing more on its stream.
        let row = |r: usize, column: usize| (2 * 10_000 + 3 * 1000 + 100 + r) as f32 + column as f32 / 32.0;
        assert_eq!(ticks[14][1].values[11], row(14, 15));
        assert_eq!(ticks[14][1].values[12], row(14, 4));
        assert_eq!(ticks[41][1].values[21], row(41, 13));
        assert!(ticks[41][1].present && !ticks[42][1].present);
        // The walk: foot 1 in swing for the first 76 rows of a cycle, loaded after.
        let fz = |t: usize| ticks[t][0].values[2];
        assert!(fz(40) < 2.0 && fz(190 + 40) < 2.0, "{} {}", fz(40), fz(230));
        assert!(fz(150) > 45.0 && fz(190 + 150) > 45.0, "{} {}", fz(150), fz(340));
        assert!(ticks.iter().all(|t| t[0].truth == GroundTruth::stance(2, 0)));
        assert_eq!(ticks[0][1].truth, GroundTruth::stance(2, 0));
        assert_eq!(source.modalities()[1].channels, 12..22);
    }

    #[test]
    fn a_malformed_or_missing_trial_is_named() {
        let message = |name: &str| {
            QcatTrials::open(&fixture(), &[name.to_owned()])
                .err()
                .unwrap()
                .to_string()
        };
        assert!(message("2_3").contains("expected a QCAT trial as TERRAIN_SPEED/TRIAL"));
        assert!(message("6_1/0").contains("terrain 0..6"));
        assert!(message("0_7/0").contains("speed 1..=6"));
        let m = message("1_2/5");
        assert!(
            m.contains("no trial 5 of terrain 1 at speed 2 (its files have trials [0, 1])"),
            "{m}"
        );
        let m = QcatTrials::open(Path::new("/nonexistent/qcat"), &["0_1/0".to_owned()])
            .err()
            .unwrap()
            .to_string();
        assert!(
            m.contains("/nonexistent/qcat/0_1_legSensors_raw.csv: missing"),
            "{m}"
        );
        let m = QcatTrials::open(&fixture(), &[]).err().unwrap().to_string();
        assert!(m.contains("--qcat needs --runs"), "{m}");
    }
}
