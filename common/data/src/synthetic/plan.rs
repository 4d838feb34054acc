//! The campaign: which walks the robot makes, on which terrain, how, and which split each walk
//! belongs to.
//!
//! Splits are drawn over whole walks, per terrain, never over neighbouring steps: steps of one
//! walk share payload, speed, slope and friction, so a split by step would let the test set see
//! walks the model was trained on.

use super::{SyntheticConfig, Terrain};
use common::dataset::Split;
use common::random::Noise;

/// The random stream reserved for the walk plan (the feet use 1..=4).
const PLAN_STREAM: u64 = 0;

/// One walk: a recording on one terrain with its own conditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkPlan {
    /// Position in the campaign (also the walk's group id in datasets).
    pub id: u32,
    pub terrain: Terrain,
    pub split: Split,
    /// Time during which steps start, in s.
    pub duration_s: f64,
    pub speed_m_per_s: f64,
    /// Ground slope along the walking direction, in rad (positive uphill).
    pub slope_rad: f64,
    pub payload_kg: f64,
    /// Multiplies the terrain's friction coefficients on this walk (dust, moisture).
    pub friction_scale: f64,
    /// Multiplies the terrain's reference sinkage on this walk: its condition (wet or dry,
    /// compacted or loose sand, a thicker carpet), so that terrains overlap as real ones do.
    pub softness_scale: f64,
    /// Multiplies the terrain's contact damping on this walk.
    pub damping_scale: f64,
    /// Mean vertical foot speed at touchdown, in m/s.
    pub touchdown_speed_m_per_s: f64,
}

/// Plans the campaign of `config`: every terrain's walks, splits assigned per terrain, then the
/// walks in a shuffled order (the robot goes from one terrain patch to another).
///
/// The configuration must be valid ([`SyntheticConfig::validate`]).
pub fn plan_walks(config: &SyntheticConfig) -> Vec<WalkPlan> {
    let mut noise = Noise::new(config.seed, PLAN_STREAM);
    let mut walks = Vec::new();
    for (terrain, &count) in Terrain::ALL.iter().zip(&config.walks_per_terrain) {
        let mut splits = splits_for(count as usize, config.validation_share, config.test_share);
        noise.shuffle(&mut splits);
        for split in splits {
            walks.push(draw_walk(&mut noise, config, *terrain, split));
        }
    }
    noise.shuffle(&mut walks);
    for (id, walk) in walks.iter_mut().enumerate() {
        walk.id = id as u32;
    }
    walks
}

/// Split labels for one terrain's `count` walks: at least one validation and one test walk when
/// the shares ask for any.
fn splits_for(count: usize, validation_share: f64, test_share: f64) -> Vec<Split> {
    let held_out = |share: f64| {
        if share > 0.0 && count > 0 {
            ((count as f64 * share).round() as usize).max(1)
        } else {
            0
        }
    };
    let test = held_out(test_share);
    let validation = held_out(validation_share);
    let train = count.saturating_sub(test + validation);
    let mut splits = vec![Split::Train; train];
    splits.extend(std::iter::repeat_n(Split::Validation, validation));
    splits.extend(std::iter::repeat_n(Split::Test, test));
    splits
}

fn draw_walk(noise: &mut Noise, config: &SyntheticConfig, terrain: Terrain, split: Split) -> WalkPlan {
    let slope_deg = (noise.normal() * config.slope_std_deg)
        .clamp(-2.5 * config.slope_std_deg, 2.5 * config.slope_std_deg);
    let spread = terrain.contact().friction_spread;
    WalkPlan {
        id: 0,
        terrain,
        split,
        duration_s: noise.uniform(config.walk_duration_s.0, config.walk_duration_s.1),
        speed_m_per_s: noise.uniform(config.speed_m_per_s.0, config.speed_m_per_s.1),
        slope_rad: slope_deg.to_radians(),
        payload_kg: noise.uniform(config.payload_kg.0, config.payload_kg.1),
        friction_scale: (1.0 + spread * noise.normal()).clamp(1.0 - 2.5 * spread, 1.0 + 2.5 * spread),
        touchdown_speed_m_per_s: noise.uniform(0.15, 0.55),
        softness_scale: libm::exp(0.15 * noise.normal()).clamp(0.5, 2.0),
        damping_scale: libm::exp(0.12 * noise.normal()).clamp(0.5, 2.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_terrain_has_walks_in_every_split() {
        let config = SyntheticConfig::default();
        let walks = plan_walks(&config);
        let total: u32 = config.walks_per_terrain.iter().sum();
        assert_eq!(walks.len(), total as usize);
        for terrain in Terrain::ALL {
            for split in Split::ALL {
                assert!(
                    walks.iter().any(|w| w.terrain == terrain && w.split == split),
                    "{terrain:?} has no {split:?} walk"
                );
            }
        }
        // Ids are the campaign order.
        assert!(walks.iter().enumerate().all(|(i, w)| w.id == i as u32));
    }

    #[test]
    fn splits_follow_the_shares() {
        assert_eq!(
            splits_for(8, 0.2, 0.2)
                .iter()
                .filter(|s| **s == Split::Test)
                .count(),
            2
        );
        assert_eq!(
            splits_for(3, 0.2, 0.2),
            vec![Split::Train, Split::Validation, Split::Test]
        );
        assert!(splits_for(0, 0.2, 0.2).is_empty());
        assert_eq!(
            splits_for(4, 0.0, 0.25),
            vec![Split::Train, Split::Train, Split::Train, Split::Test]
        );
    }

    #[test]
    fn walks_stay_inside_the_configured_ranges() {
        let config = SyntheticConfig::with_seed(11);
        for walk in plan_walks(&config) {
            assert!((config.walk_duration_s.0..config.walk_duration_s.1).contains(&walk.duration_s));
            assert!((config.payload_kg.0..config.payload_kg.1).contains(&walk.payload_kg));
            assert!(walk.slope_rad.abs() <= (2.5 * config.slope_std_deg).to_radians() + 1e-12);
            assert!(walk.friction_scale > 0.5);
            assert!((0.5..=2.0).contains(&walk.softness_scale) && (0.5..=2.0).contains(&walk.damping_scale));
        }
    }
}
