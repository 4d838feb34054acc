//! The built-in synthetic four-foot stream, replayed walk by walk, or a selection of its walks.

use common::dataset::{ChannelStats, Modality, Split};
use terrain_data::synthetic::{self, SyntheticConfig, SyntheticStream, plan_walks, synthetic_dataset};

use super::{Reading, SampleSource, SourceError};

/// Walk plans a looped replay may hold (a few MB; weeks of the test split's 300 s): a bound on
/// an allocation sized by `--duration`, which may come from a file.
const MAX_LOOPED_WALKS: usize = 100_000;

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
    /// The walks replayed again and again until `duration_s` (each lap with fresh sensor
    /// noise: the feet's noise generators run on).
    pub looped: bool,
}

/// The built-in synthetic four-foot stream, or a selection of its walks.
pub struct SyntheticSource {
    config: SyntheticConfig,
    selection: SyntheticSelection,
    stream: SyntheticStream,
    /// How many times the selected walks are replayed (1 unless looped).
    laps: usize,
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
        let lap_s: f64 = walks.iter().map(|w| w.duration_s).sum();
        let (walks, laps) = match selection.duration_s {
            // The walks follow each other without a pause, so a lap's end walks on into the
            // next lap's first walk as into any other walk. Laps are whole walks, so a lap's
            // last window is complete before the next one starts.
            Some(duration_s) if selection.looped => {
                let laps = (duration_s / lap_s).ceil().max(1.0);
                let max_laps = MAX_LOOPED_WALKS / walks.len();
                if laps > max_laps as f64 {
                    return Err(SourceError::Empty(format!(
                        "--loop --duration {duration_s}: {laps} laps of {lap_s:.1} s, expected at most {max_laps} ({:.0} s)",
                        max_laps as f64 * lap_s
                    )));
                }
                (walks.repeat(laps as usize), laps as usize)
            }
            _ => (walks, 1),
        };
        let campaign_s: f64 = walks.iter().map(|w| w.duration_s).sum();
        let replay_s = selection.duration_s.map_or(campaign_s, |d| d.min(campaign_s));
        let ticks = (replay_s * config.sample_rate_hz).ceil() as u64;
        let stream = SyntheticStream::from_walks(&config, walks);
        Ok(Self {
            config,
            selection,
            stream,
            laps,
            ticks,
            emitted: 0,
        })
    }
}

impl SampleSource for SyntheticSource {
    fn describe(&self) -> String {
        let walks = match self.laps {
            1 => format!("{} walks", self.stream.walks().len()),
            laps => format!("{} walks looped {laps} times", self.stream.walks().len() / laps),
        };
        let split = self
            .selection
            .split
            .map_or("all".to_owned(), |s| s.name().to_owned());
        let terrains: std::collections::BTreeSet<&str> =
            self.stream.walks().iter().map(|w| w.terrain.name()).collect();
        format!(
            "synthetic stream, seed {}, {walks} (split: {split}; {}), {:.1} s at {} Hz",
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

#[cfg(test)]
mod tests {
    use common::dataset::Split;

    use super::*;

    #[test]
    fn a_tour_takes_one_short_walk_per_terrain() {
        let selection = SyntheticSelection {
            split: Some(Split::Test),
            walks_per_terrain: Some(1),
            walk_seconds: Some(2.5),
            duration_s: None,
            looped: false,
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

    #[test]
    fn a_looped_replay_walks_its_selection_again_until_the_duration() {
        let tour = SyntheticSelection {
            split: Some(Split::Test),
            walks_per_terrain: Some(1),
            walk_seconds: Some(2.5),
            duration_s: Some(45.0),
            looped: true,
        };
        let mut source = SyntheticSource::new(0, tour).unwrap();
        // Three 20 s laps at 400 Hz, cut at 45 s.
        assert_eq!(source.tick_count(), 45 * 400);
        assert!(
            source.describe().contains("8 walks looped 3 times"),
            "{}",
            source.describe()
        );
        let mut readings = [Reading::default(); synthetic::FEET];
        let mut ticks = 0;
        let mut terrains = Vec::new();
        while source.next_tick(&mut readings) {
            ticks += 1;
            // The terrain under the first foot, each time it changes.
            let terrain = readings[0].truth.terrain;
            if terrains.last() != Some(&terrain) {
                terrains.push(terrain);
            }
        }
        assert_eq!(ticks, 45 * 400);
        // The eight terrains in the same order on each lap, and a third lap begun.
        assert!(terrains.len() > 16, "{terrains:?}");
        assert_eq!(terrains[..8], terrains[8..16]);
        // Without --loop the same selection ends with its single lap.
        let once = SyntheticSource::new(
            0,
            SyntheticSelection {
                looped: false,
                ..tour
            },
        )
        .unwrap();
        assert_eq!(once.tick_count(), 20 * 400);
        // A duration that would need more walk plans than the bound is refused, by name.
        let forever = SyntheticSelection {
            duration_s: Some(1e12),
            ..tour
        };
        let err = SyntheticSource::new(0, forever).err().unwrap().to_string();
        assert!(err.contains("--loop --duration 1000000000000"), "{err}");
    }
}
