//! The built-in synthetic four-foot stream, replayed walk by walk, or a selection of its walks;
//! for a load test, several robots of it at once, at another sample rate.

use common::dataset::{ChannelStats, Modality, Split};
use common::messages::MAX_STREAMS;
use terrain_data::synthetic::{
    self, FEET, SyntheticConfig, SyntheticStream, Tick, plan_walks, synthetic_dataset,
};

use super::{Reading, SampleSource, SourceError};

/// Walk plans a looped replay may hold (a few MB; weeks of the test split's 300 s): a bound on
/// an allocation sized by `--duration`, which may come from a file.
const MAX_LOOPED_WALKS: usize = 100_000;

/// Streams of one synthetic robot: its feet.
pub const STREAMS_PER_ROBOT: usize = FEET;
/// Robots one replay simulates at most, within the streams a run carries.
pub const MAX_ROBOTS: usize = MAX_STREAMS / STREAMS_PER_ROBOT;

/// Which part of the synthetic campaign to replay, by how many robots, at which rate.
#[derive(Debug, Clone, Copy, PartialEq)]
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
    /// Robots walking at once, robot `r` on the campaign of seed `seed + r`, its feet on
    /// streams `4r..4r + 4`: a load of many streams whose contacts do not fall together.
    pub robots: usize,
    /// Each foot's sample rate, in Hz (`None`: the campaign's 400 Hz).
    pub sample_rate_hz: Option<f64>,
}

impl Default for SyntheticSelection {
    fn default() -> Self {
        Self {
            split: None,
            walks_per_terrain: None,
            walk_seconds: None,
            duration_s: None,
            looped: false,
            robots: 1,
            sample_rate_hz: None,
        }
    }
}

/// The built-in synthetic four-foot stream, or a selection of its walks, for one robot or
/// several.
pub struct SyntheticSource {
    /// The first robot's campaign (the others differ by seed only).
    config: SyntheticConfig,
    selection: SyntheticSelection,
    robots: Vec<SyntheticStream>,
    /// How many times the selected walks are replayed (1 unless looped).
    laps: usize,
    ticks: u64,
    emitted: u64,
    tick: Vec<Tick>,
}

/// One robot's selected walks, and how many laps of them.
struct RobotWalks {
    stream: SyntheticStream,
    laps: usize,
    seconds: f64,
}

impl SyntheticSource {
    pub fn new(seed: u64, selection: SyntheticSelection) -> Result<Self, SourceError> {
        if !(1..=MAX_ROBOTS).contains(&selection.robots) {
            return Err(SourceError::Empty(format!(
                "--robots {}: expected 1 to {MAX_ROBOTS} (four streams each, {MAX_STREAMS} at most)",
                selection.robots
            )));
        }
        let mut config = SyntheticConfig::with_seed(seed);
        if let Some(rate) = selection.sample_rate_hz {
            config.sample_rate_hz = rate;
        }
        config.validate()?;
        let robots = (0..selection.robots as u64)
            .map(|r| {
                robot_walks(
                    &SyntheticConfig {
                        seed: seed.wrapping_add(r),
                        ..config.clone()
                    },
                    &selection,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        // Every robot's streams end together, at the shortest robot's end.
        let seconds = robots.iter().map(|r| r.seconds).fold(f64::INFINITY, f64::min);
        let ticks = (seconds * config.sample_rate_hz).ceil() as u64;
        Ok(Self {
            laps: robots[0].laps,
            robots: robots.into_iter().map(|r| r.stream).collect(),
            config,
            selection,
            ticks,
            emitted: 0,
            tick: Vec::new(),
        })
    }
}

/// The walks of `config`'s campaign that `selection` takes.
fn robot_walks(config: &SyntheticConfig, selection: &SyntheticSelection) -> Result<RobotWalks, SourceError> {
    let seed = config.seed;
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
    let walks: Vec<_> = plan_walks(config)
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
            let max_laps = MAX_LOOPED_WALKS / (walks.len() * selection.robots);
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
    Ok(RobotWalks {
        stream: SyntheticStream::from_walks(config, walks),
        laps,
        seconds: selection.duration_s.map_or(campaign_s, |d| d.min(campaign_s)),
    })
}

impl SampleSource for SyntheticSource {
    fn describe(&self) -> String {
        let first = &self.robots[0];
        let walks = match self.laps {
            1 => format!("{} walks", first.walks().len()),
            laps => format!("{} walks looped {laps} times", first.walks().len() / laps),
        };
        let robots = match self.robots.len() {
            1 => String::new(),
            n => format!(
                "{n} robots (seeds {} to {}), ",
                self.config.seed,
                self.config.seed + n as u64 - 1
            ),
        };
        let split = self
            .selection
            .split
            .map_or("all".to_owned(), |s| s.name().to_owned());
        let terrains: std::collections::BTreeSet<&str> =
            first.walks().iter().map(|w| w.terrain.name()).collect();
        format!(
            "synthetic stream, {robots}seed {}, {walks} (split: {split}; {}), {:.1} s at {} Hz",
            self.config.seed,
            terrains.into_iter().collect::<Vec<_>>().join(", "),
            self.ticks as f64 / self.config.sample_rate_hz,
            self.config.sample_rate_hz
        )
    }

    fn stream_count(&self) -> usize {
        FEET * self.robots.len()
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
        self.tick.clear();
        for robot in &mut self.robots {
            let Some(tick) = robot.next() else {
                return false;
            };
            self.tick.push(tick);
        }
        let feet = self.tick.iter().flat_map(|tick| &tick.feet);
        for (reading, foot) in readings.iter_mut().zip(feet) {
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
            ..SyntheticSelection::default()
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
    fn each_robot_of_a_fleet_walks_the_campaign_of_its_own_seed() {
        let selection = SyntheticSelection {
            split: Some(Split::Test),
            duration_s: Some(3.0),
            robots: 3,
            sample_rate_hz: Some(1000.0),
            ..SyntheticSelection::default()
        };
        let mut fleet = SyntheticSource::new(5, selection).unwrap();
        assert_eq!((fleet.stream_count(), fleet.tick_count()), (12, 3000));
        assert!(
            fleet.describe().contains("3 robots (seeds 5 to 7)"),
            "{}",
            fleet.describe()
        );
        let mut alone: Vec<SyntheticSource> = (5..8)
            .map(|seed| {
                SyntheticSource::new(
                    seed,
                    SyntheticSelection {
                        robots: 1,
                        ..selection
                    },
                )
                .unwrap()
            })
            .collect();
        let mut readings = [Reading::default(); 12];
        let mut own = [Reading::default(); synthetic::FEET];
        let mut ticks = 0;
        while fleet.next_tick(&mut readings) {
            for (robot, source) in alone.iter_mut().enumerate() {
                assert!(source.next_tick(&mut own));
                assert_eq!(
                    readings[4 * robot..4 * robot + 4],
                    own,
                    "robot {robot}, tick {ticks}"
                );
            }
            ticks += 1;
        }
        assert_eq!(ticks, 3000);
        // The robots' streams differ: another seed is another walk.
        assert_ne!(readings[0].values, readings[4].values);
        for robots in [0, MAX_ROBOTS + 1] {
            let err = SyntheticSource::new(0, SyntheticSelection { robots, ..selection })
                .err()
                .unwrap()
                .to_string();
            assert!(
                err.contains(&format!("--robots {robots}: expected 1 to 16")),
                "{err}"
            );
        }
    }

    #[test]
    fn a_looped_replay_walks_its_selection_again_until_the_duration() {
        let tour = SyntheticSelection {
            split: Some(Split::Test),
            walks_per_terrain: Some(1),
            walk_seconds: Some(2.5),
            duration_s: Some(45.0),
            looped: true,
            ..SyntheticSelection::default()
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
