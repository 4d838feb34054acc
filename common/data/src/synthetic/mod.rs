//! The built-in synthetic legged-robot F/T stream: a physical contact model per terrain, four
//! feet trotting at 400 Hz, ground truth per step, fully determined by a seed.
//!
//! - [`terrain`]: the eight terrains and their contact parameters;
//! - [`plan`]: the campaign of walks (terrain, speed, slope, payload...) and their splits;
//! - [`foot`]: the physics of one foot, stance and swing, and its F/T sensor;
//! - [`stream`]: the four feet of the robot walking the campaign, one tick at a time;
//! - [`windows`]: the stream cut into labelled windows at the true contacts.
//!
//! No public legged-robot F/T set can be downloaded here, so this stream stands in for PUTany
//! (ANYmal, 8 terrains, 160 x 6 windows at 400 Hz) in tests and demos.

pub mod foot;
pub mod plan;
pub mod stream;
pub mod terrain;
pub mod windows;

pub use plan::{WalkPlan, plan_walks};
pub use stream::{ContactRecord, FootReading, SyntheticStream, Tick};
pub use terrain::{ContactParameters, Terrain};
pub use windows::{SyntheticWindows, synthetic_dataset};
// The synthetic robot carries the six-axis F/T sensor of an ANYmal foot.
pub use common::ft_sensor::{CHANNEL_NAMES, CHANNELS, NORMAL_FORCE_CHANNEL, modalities};

use common::error::{InvalidParameter, check_interval, check_range};

/// Load at which each terrain's reference sinkage is given, in N (about a quarter of ANYmal's
/// weight: one foot's share in a trot).
pub const REFERENCE_LOAD_N: f64 = 150.0;
/// Standard gravity, in m/s^2.
pub const GRAVITY: f64 = 9.81;
/// Feet of the robot: left-front, right-front, left-hind, right-hind.
pub const FEET: usize = 4;
pub const FOOT_NAMES: [&str; FEET] = ["LF", "RF", "LH", "RH"];
/// Everything that decides the synthetic campaign. Equal configurations give equal bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticConfig {
    pub seed: u64,
    /// Output rate of each foot's sensor, in Hz.
    pub sample_rate_hz: f64,
    /// Walks per terrain, in [`Terrain::ALL`] order; 0 leaves a terrain out, otherwise at least
    /// 3 so that every split gets a walk.
    pub walks_per_terrain: [u32; 8],
    /// Range of a walk's duration, in s.
    pub walk_duration_s: (f64, f64),
    /// Robot mass without payload, in kg (ANYmal: about 30 kg).
    pub robot_mass_kg: f64,
    /// Range of the payload carried on a walk, in kg.
    pub payload_kg: (f64, f64),
    /// Range of the walking speed, in m/s.
    pub speed_m_per_s: (f64, f64),
    /// Standard deviation of the ground slope of a walk, in degrees (clipped at 2.5 sigma).
    pub slope_std_deg: f64,
    /// Length of the labelled windows, in samples.
    pub window_length: usize,
    /// Share of each terrain's walks held out for validation, and for test.
    pub validation_share: f64,
    pub test_share: f64,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            sample_rate_hz: 400.0,
            walks_per_terrain: Terrain::ALL.map(Terrain::default_walks),
            walk_duration_s: (10.0, 16.0),
            robot_mass_kg: 30.0,
            payload_kg: (0.0, 12.0),
            speed_m_per_s: (0.25, 0.75),
            slope_std_deg: 3.0,
            window_length: 160,
            validation_share: 0.2,
            test_share: 0.2,
        }
    }
}

impl SyntheticConfig {
    pub fn with_seed(seed: u64) -> Self {
        Self {
            seed,
            ..Self::default()
        }
    }

    /// Rejects values the physics or the splits cannot work with, naming the parameter.
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        check_range("sample_rate_hz", self.sample_rate_hz, 100.0, 8000.0)?;
        check_interval("walk_duration_s", self.walk_duration_s, 2.0, 3600.0)?;
        check_range("robot_mass_kg", self.robot_mass_kg, 5.0, 500.0)?;
        check_interval("payload_kg", self.payload_kg, 0.0, 2.0 * self.robot_mass_kg)?;
        check_interval("speed_m_per_s", self.speed_m_per_s, 0.05, 1.5)?;
        check_range("slope_std_deg", self.slope_std_deg, 0.0, 10.0)?;
        check_range("validation_share", self.validation_share, 0.0, 0.5)?;
        check_range("test_share", self.test_share, 0.0, 0.5)?;
        for (terrain, &walks) in Terrain::ALL.iter().zip(&self.walks_per_terrain) {
            if walks == 1 || walks == 2 || walks > 1000 {
                return Err(InvalidParameter::new(
                    "walks_per_terrain",
                    format!("{walks} for {}", terrain.name()),
                    "0 (terrain left out) or 3..=1000 (one walk per split at least)",
                ));
            }
        }
        if self.walks_per_terrain.iter().all(|&w| w == 0) {
            return Err(InvalidParameter::new(
                "walks_per_terrain",
                "all 0",
                "at least one terrain with walks",
            ));
        }
        // A window must fit well inside the shortest walk, or no step could yield one.
        let shortest_walk_samples = self.walk_duration_s.0 * self.sample_rate_hz;
        if self.window_length < 8 || self.window_length as f64 > shortest_walk_samples / 4.0 {
            return Err(InvalidParameter::new(
                "window_length",
                self.window_length,
                format!(
                    "8..={} samples (a quarter of the shortest walk, {} s at {} Hz)",
                    (shortest_walk_samples / 4.0) as usize,
                    self.walk_duration_s.0,
                    self.sample_rate_hz
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_valid() {
        SyntheticConfig::default().validate().unwrap();
    }

    #[test]
    fn bad_parameters_are_named_with_their_range() {
        let bad = |edit: fn(&mut SyntheticConfig)| {
            let mut config = SyntheticConfig::default();
            edit(&mut config);
            config.validate().unwrap_err()
        };
        let err = bad(|c| c.sample_rate_hz = -400.0);
        assert_eq!(err.parameter, "sample_rate_hz");
        assert!(err.to_string().contains("[100, 8000]"), "{err}");
        assert_eq!(bad(|c| c.slope_std_deg = f64::NAN).parameter, "slope_std_deg");
        assert_eq!(bad(|c| c.payload_kg = (10.0, 2.0)).parameter, "payload_kg");
        assert_eq!(bad(|c| c.walks_per_terrain[3] = 2).parameter, "walks_per_terrain");
        assert_eq!(
            bad(|c| c.walks_per_terrain = [0; 8]).parameter,
            "walks_per_terrain"
        );
        // A window longer than the stream can hold.
        let err = bad(|c| c.window_length = 100_000);
        assert_eq!(err.parameter, "window_length");
        assert!(err.to_string().contains("100000"), "{err}");
    }
}
