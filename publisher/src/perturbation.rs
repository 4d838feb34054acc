//! The robustness experiments' perturbations (the paper's Figs. 11 and 12), applied here so
//! that they travel through shared memory like real data: a constant bias, a load, or uniform
//! noise on every channel of one modality, in z-score units of the training statistics (a bias
//! of 1.0 on forces adds one training standard deviation to each force channel).
//!
//! A bias is a sensor offset: it is there in swing too. A load is the paper's payload: extra
//! weight presses on a foot only while it stands, so it is added to the readings the ground
//! truth marks as stance. The difference matters to the contact segmenter: a force bias of a
//! standard deviation or more holds the normal force above the stance threshold through the
//! swing, and the segmenter, rightly, finds no contacts at all.

use std::ops::Range;

use common::dataset::{ChannelStats, Modality};
use common::random::Noise;

/// `MODALITY=VALUE`, as given on the command line (and as a string in a TOML file).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct PerturbationSpec {
    pub modality: String,
    pub value: f64,
}

impl TryFrom<String> for PerturbationSpec {
    type Error = String;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<PerturbationSpec> for String {
    fn from(spec: PerturbationSpec) -> String {
        format!("{}={}", spec.modality, spec.value)
    }
}

impl std::str::FromStr for PerturbationSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (modality, value) = s
            .split_once('=')
            .ok_or_else(|| format!("{s:?}: expected MODALITY=VALUE, for example force=0.5"))?;
        let value: f64 = value
            .parse()
            .map_err(|_| format!("{s:?}: {value:?} is not a number"))?;
        if !value.is_finite() || value < 0.0 {
            return Err(format!("{s:?}: the value must be a finite number >= 0"));
        }
        Ok(Self {
            modality: modality.to_owned(),
            value,
        })
    }
}

/// Every perturbation of a run, as given on the command line.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PerturbationSpecs {
    pub bias: Vec<PerturbationSpec>,
    pub load: Vec<PerturbationSpec>,
    pub noise: Vec<PerturbationSpec>,
}

impl PerturbationSpecs {
    pub fn is_empty(&self) -> bool {
        self.bias.is_empty() && self.load.is_empty() && self.noise.is_empty()
    }
}

#[derive(Debug, Clone)]
struct Term {
    channels: Range<usize>,
    /// In z-score units.
    value: f64,
}

/// Biases and noise ready to apply to readings in raw sensor units.
#[derive(Debug, Clone)]
pub struct Perturbation {
    bias: Vec<Term>,
    load: Vec<Term>,
    noise: Vec<Term>,
    std: Vec<f32>,
    random: Noise,
}

impl Perturbation {
    /// Resolves the modality names against the source's; an unknown name is an error listing
    /// the known ones. `seed` makes the noise reproducible.
    pub fn new(
        specs: &PerturbationSpecs,
        modalities: &[Modality],
        stats: ChannelStats,
        seed: u64,
    ) -> Result<Self, String> {
        let resolve = |specs: &[PerturbationSpec]| -> Result<Vec<Term>, String> {
            specs
                .iter()
                .map(|spec| {
                    let modality = modalities
                        .iter()
                        .find(|m| m.name == spec.modality)
                        .ok_or_else(|| {
                            let known: Vec<&str> = modalities.iter().map(|m| m.name.as_str()).collect();
                            format!(
                                "unknown modality {:?}; this source has {}",
                                spec.modality,
                                known.join(", ")
                            )
                        })?;
                    if modality.channels.end > stats.std.len() {
                        return Err(format!(
                            "modality {:?} covers channels {:?}, but the source has {} channels",
                            modality.name,
                            modality.channels,
                            stats.std.len()
                        ));
                    }
                    // In sensor units the value must stay a finite f32: 1e300 standard
                    // deviations would turn every reading infinite.
                    if let Some(c) = modality
                        .channels
                        .clone()
                        .find(|&c| !((spec.value * f64::from(stats.std[c])) as f32).is_finite())
                    {
                        return Err(format!(
                            "{}={}: {} standard deviations of channel {c} ({}) overflow a 32-bit reading",
                            spec.modality, spec.value, spec.value, stats.std[c]
                        ));
                    }
                    Ok(Term {
                        channels: modality.channels.clone(),
                        value: spec.value,
                    })
                })
                .collect()
        };
        Ok(Self {
            bias: resolve(&specs.bias)?,
            load: resolve(&specs.load)?,
            noise: resolve(&specs.noise)?,
            std: stats.std,
            random: Noise::new(seed, 0x7e57_b1a5),
        })
    }

    /// Adds the bias, the load while `in_stance`, and noise uniform in `[-value, value]`, to one
    /// reading.
    pub fn apply(&mut self, values: &mut [f32], in_stance: bool) {
        let loads: &[Term] = if in_stance { &self.load } else { &[] };
        for term in self.bias.iter().chain(loads) {
            for c in term.channels.clone() {
                values[c] += (term.value * f64::from(self.std[c])) as f32;
            }
        }
        for term in &self.noise {
            for c in term.channels.clone() {
                let draw = self.random.uniform(-term.value, term.value);
                values[c] += (draw * f64::from(self.std[c])) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats() -> ChannelStats {
        ChannelStats {
            mean: vec![0.0; 4],
            std: vec![2.0, 4.0, 10.0, 20.0],
        }
    }

    fn modalities() -> Vec<Modality> {
        vec![Modality::new("force", 0..2), Modality::new("torque", 2..4)]
    }

    #[test]
    fn bias_is_in_training_standard_deviations_of_the_named_modality_only() {
        let specs = PerturbationSpecs {
            bias: vec!["force=0.5".parse().unwrap()],
            ..PerturbationSpecs::default()
        };
        let mut p = Perturbation::new(&specs, &modalities(), stats(), 0).unwrap();
        for in_stance in [false, true] {
            let mut values = [1.0f32; 4];
            p.apply(&mut values, in_stance);
            assert_eq!(values, [2.0, 3.0, 1.0, 1.0]);
        }
    }

    #[test]
    fn a_load_presses_only_in_stance() {
        let specs = PerturbationSpecs {
            load: vec!["force=2".parse().unwrap()],
            bias: vec!["torque=0.1".parse().unwrap()],
            ..PerturbationSpecs::default()
        };
        let mut p = Perturbation::new(&specs, &modalities(), stats(), 0).unwrap();
        let mut swing = [0.0f32; 4];
        p.apply(&mut swing, false);
        assert_eq!(swing, [0.0, 0.0, 1.0, 2.0]);
        let mut stance = [0.0f32; 4];
        p.apply(&mut stance, true);
        assert_eq!(stance, [4.0, 8.0, 1.0, 2.0]);
    }

    #[test]
    fn noise_stays_within_its_range_and_is_not_constant() {
        let specs = PerturbationSpecs {
            noise: vec!["torque=0.25".parse().unwrap()],
            ..PerturbationSpecs::default()
        };
        let mut p = Perturbation::new(&specs, &modalities(), stats(), 3).unwrap();
        let mut seen = Vec::new();
        for _ in 0..1000 {
            let mut values = [0.0f32; 4];
            p.apply(&mut values, true);
            assert_eq!(&values[..2], &[0.0, 0.0]);
            assert!(values[2].abs() <= 2.5 && values[3].abs() <= 5.0);
            seen.push(values[3]);
        }
        let spread =
            seen.iter().cloned().fold(f32::MIN, f32::max) - seen.iter().cloned().fold(f32::MAX, f32::min);
        assert!(spread > 8.0, "uniform on [-5, 5] spans nearly 10, got {spread}");
    }

    #[test]
    fn bad_specifications_are_refused_by_name() {
        assert!("force".parse::<PerturbationSpec>().is_err());
        assert!("force=-1".parse::<PerturbationSpec>().is_err());
        assert!("force=nan".parse::<PerturbationSpec>().is_err());
        let specs = PerturbationSpecs {
            load: vec!["grip=1".parse().unwrap()],
            ..PerturbationSpecs::default()
        };
        let err = Perturbation::new(&specs, &modalities(), stats(), 0).unwrap_err();
        assert!(err.contains("grip") && err.contains("force, torque"), "{err}");
        // Finite in f64, infinite as a reading.
        let specs = PerturbationSpecs {
            bias: vec!["force=1e300".parse().unwrap()],
            ..PerturbationSpecs::default()
        };
        let err = Perturbation::new(&specs, &modalities(), stats(), 0).unwrap_err();
        assert!(err.contains("overflow a 32-bit reading"), "{err}");
        // A modality past the source's channels.
        let mut wide = modalities();
        wide[1].channels = 2..6;
        let specs = PerturbationSpecs {
            bias: vec!["torque=1".parse().unwrap()],
            ..PerturbationSpecs::default()
        };
        let err = Perturbation::new(&specs, &wide, stats(), 0).unwrap_err();
        assert!(err.contains("but the source has 4 channels"), "{err}");
    }
}
