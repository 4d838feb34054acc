//! The robot walking its campaign: four feet in a trot, one tick (one sample per foot) at a time.
//!
//! The walks follow each other without a pause; each foot keeps its own step schedule, and a
//! step belongs to the walk during which it touches down. Diagonal pairs (LF + RH, RF + LH) step
//! in antiphase. The stream ends once the last walk's last window is complete.

pub use super::foot::{ContactPhysics, ContactRecord, FootReading};
use super::foot::{FootSimulator, MIN_SWING_SHARE, Schedule, gait_timing};
use super::plan::{WalkPlan, plan_walks};
use super::{FEET, SyntheticConfig};
use common::error::InvalidParameter;

/// Phase of each foot in the gait cycle.
const GAIT_PHASE: [f64; FEET] = [0.0, 0.5, 0.5, 0.0];
/// When the first touchdowns happen, in s.
const FIRST_STEP_S: f64 = 0.3;

/// All four feet at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// Sample index, from 0.
    pub index: u64,
    /// Time of the sample on the stream's clock, in ns.
    pub time_ns: u64,
    /// The walk in progress.
    pub walk: u32,
    pub feet: [FootReading; FEET],
}

/// The synthetic four-foot stream. An iterator of [`Tick`]s, deterministic in its configuration.
#[derive(Debug, Clone)]
pub struct SyntheticStream {
    walks: Vec<WalkPlan>,
    /// Start of each walk, in s; the campaign's last step starts before `campaign_end_s`.
    walk_starts_s: Vec<f64>,
    campaign_end_s: f64,
    feet: [FootSimulator; FEET],
    sample_rate_hz: f64,
    window_s: f64,
    tick: u64,
    current_walk: usize,
}

impl SyntheticStream {
    /// The stream of `config`'s campaign.
    pub fn new(config: &SyntheticConfig) -> Result<Self, InvalidParameter> {
        config.validate()?;
        Ok(Self::from_walks(config, plan_walks(config)))
    }

    /// A stream of the given walks (for experiments on chosen conditions); `config` gives the
    /// seed, robot and sample rate. The configuration must be valid.
    pub fn from_walks(config: &SyntheticConfig, walks: Vec<WalkPlan>) -> Self {
        let mut walk_starts_s = Vec::with_capacity(walks.len());
        let mut t = 0.0;
        for walk in &walks {
            walk_starts_s.push(t);
            t += walk.duration_s;
        }
        let mut feet = core::array::from_fn(|foot| {
            FootSimulator::new(foot, config.seed, config.robot_mass_kg, config.sample_rate_hz)
        });
        if let Some(first) = walks.first() {
            let (stance, swing) = gait_timing(first.speed_m_per_s);
            for (foot, sim) in feet.iter_mut().enumerate() {
                let at_s = FIRST_STEP_S + GAIT_PHASE[foot] * (stance + swing) + sim.jitter(0.01).abs();
                sim.set_schedule(Schedule::Touchdown { at_s, walk: *first });
            }
        }
        Self {
            walks,
            walk_starts_s,
            campaign_end_s: t,
            feet,
            sample_rate_hz: config.sample_rate_hz,
            window_s: config.window_length as f64 / config.sample_rate_hz,
            tick: 0,
            current_walk: 0,
        }
    }

    pub fn walks(&self) -> &[WalkPlan] {
        &self.walks
    }

    /// The walk under way at time `t_s`, if the campaign is not over.
    fn walk_at(&self, t_s: f64) -> Option<&WalkPlan> {
        if t_s >= self.campaign_end_s {
            return None;
        }
        let index = self.walk_starts_s.partition_point(|&start| start <= t_s);
        self.walks.get(index.saturating_sub(1))
    }

    /// Plans a foot's next touchdown after its stance ended: one gait cycle after the last
    /// touchdown (with a little jitter), never before a minimal swing.
    fn schedule_next(&mut self, foot: usize, liftoff_s: f64) {
        let last = self.feet[foot].last_touchdown_s();
        let Some(walk) = self.walk_at(last).copied() else {
            self.feet[foot].set_schedule(Schedule::Done);
            return;
        };
        let (stance, swing) = gait_timing(walk.speed_m_per_s);
        let jitter = self.feet[foot].jitter(0.03);
        let at_s = (last + (stance + swing) * (1.0 + jitter)).max(liftoff_s + MIN_SWING_SHARE * swing);
        let next = match self.walk_at(at_s) {
            Some(walk) => Schedule::Touchdown { at_s, walk: *walk },
            None => Schedule::Done,
        };
        self.feet[foot].set_schedule(next);
    }

    fn finished(&self, now_s: f64) -> bool {
        self.feet
            .iter()
            .all(|f| matches!(f.schedule(), Schedule::Done) && !f.in_stance())
            && self
                .feet
                .iter()
                .all(|f| now_s >= f.last_touchdown_s() + self.window_s)
    }
}

impl Iterator for SyntheticStream {
    type Item = Tick;

    fn next(&mut self) -> Option<Tick> {
        let now_s = self.tick as f64 / self.sample_rate_hz;
        if self.walks.is_empty() || (now_s >= self.campaign_end_s && self.finished(now_s)) {
            return None;
        }
        while self.current_walk + 1 < self.walks.len() && self.walk_starts_s[self.current_walk + 1] <= now_s {
            self.current_walk += 1;
        }
        let walk = self.walks[self.current_walk];
        let tick = self.tick;
        let feet = core::array::from_fn(|foot| {
            let reading = self.feet[foot].sample(tick, &walk);
            if reading.ended.is_some() {
                self.schedule_next(foot, now_s);
            }
            reading
        });
        self.tick += 1;
        Some(Tick {
            index: tick,
            time_ns: (now_s * 1e9).round() as u64,
            walk: walk.id,
            feet,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walks_follow_each_other_and_the_stream_ends() {
        let mut config = SyntheticConfig::with_seed(3);
        config.walks_per_terrain = [3, 0, 0, 0, 0, 0, 0, 3];
        config.walk_duration_s = (4.0, 5.0);
        let stream = SyntheticStream::new(&config).unwrap();
        let planned: f64 = stream.walks().iter().map(|w| w.duration_s).sum();
        let ticks: Vec<Tick> = stream.collect();
        let duration = ticks.len() as f64 / config.sample_rate_hz;
        assert!(
            duration > planned && duration < planned + 1.5,
            "{duration} s for {planned} s planned"
        );
        // Every walk appears, in campaign order.
        let mut seen: Vec<u32> = ticks.iter().map(|t| t.walk).collect();
        seen.dedup();
        assert_eq!(seen, (0..6).collect::<Vec<_>>());
        // Ticks are consecutive samples.
        assert!(ticks.windows(2).all(|w| w[1].index == w[0].index + 1));
        assert_eq!(ticks[400].time_ns, 1_000_000_000);
    }
}
