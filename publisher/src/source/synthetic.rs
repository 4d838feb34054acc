//! The built-in synthetic four-foot stream, replayed walk by walk, or a selection of its walks.

use common::dataset::{ChannelStats, Modality, Split};
use terrain_data::synthetic::{self, SyntheticConfig, SyntheticStream, plan_walks, synthetic_dataset};

use super::{Reading, SampleSource, SourceError};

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
