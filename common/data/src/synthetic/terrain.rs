//! The eight PUTany terrains and the contact-model parameters that make each one feel different
//! to a foot.
//!
//! The values are *effective* parameters of the foot (a rubber-soled ball) pressed into the
//! terrain, chosen from the physics of each material rather than fitted to data:
//!
//! | terrain | sinkage @150 N | n | damping s/m | plastic | mu_s / mu_k | shear lag | roughness | settling | texture |
//! |---|---|---|---|---|---|---|---|---|---|
//! | carpet | 4.0 mm | 1.3 | 1.6 | 0.05 | 0.85 / 0.70 | 8 ms | 1.5 deg | - | 2 % |
//! | artificial grass | 6.0 mm | 1.25 | 2.0 | 0.15 | 0.75 / 0.62 | 12 ms | 2.5 deg | 5 %, 1 mm | 4 % |
//! | rubber | 2.5 mm | 1.4 | 0.9 | 0 | 1.00 / 0.90 | 4 ms | 0.6 deg | - | 1 % |
//! | sand | 9.0 mm | 1.1 | 3.0 | 0.65 | 0.65 / 0.55 | 20 ms | 3 deg | 30 %, 2 mm | 5 % |
//! | foam | 16 mm | 1.0 | 4.0 | 0.10 | 0.90 / 0.75 | 25 ms | 2 deg | - | 1 % |
//! | rocks | 1.5 mm | 1.5 | 0.7 | 0.10 | 0.70 / 0.55 | 3 ms | 8 deg | 50 %, 3 mm | 7 % |
//! | ceramic tiles | 0.8 mm | 1.5 | 0.8 | 0 | 0.50 / 0.36 | 2 ms | 0.6 deg | - | 0.5 % |
//! | PVC | 1.4 mm | 1.35 | 2.0 | 0 | 0.65 / 0.52 | 6 ms | 0.6 deg | - | 1 % |
//!
//! Why these shapes: hard floors (tiles, rocks; PVC less so, below) are stiff and lightly damped,
//! so touchdown rings at 60-70 Hz; soft ground (foam, sand, grass) sinks and is slow (10-20 Hz) and
//! overdamped; sand keeps most of its indentation (plastic), so it unloads fast and leaves the foot
//! lower; tiles and PVC have low friction, so the shear force saturates and stick-slips when the
//! demand exceeds it; rocks tilt the local normal and settle suddenly under load. Several pairs
//! are deliberately close (tiles / PVC, carpet / grass / foam) so that the classes overlap, as
//! they do on the real robot.
//!
//! Ceramic tiles against PVC flooring, the closest pair, from the materials rather than from any
//! model's confusion matrix:
//! - Stiffness. Glazed ceramic (Young's modulus tens of GPa) is rigid next to the foot's rubber,
//!   so the foot alone deforms: the sinkage of the rubber terrain's ball on a rigid floor, and
//!   Hertz's exponent 1.5. Plasticised PVC flooring has a modulus of about 1.5-15 MPa (flexible
//!   PVC, against 1.5-3 GPa rigid; e.g. the PVC property tables of Titow, *PVC Technology*, 4th
//!   ed., Elsevier 1984), the same order as the foot's rubber: the layer adds its own
//!   compression, and a thin layer on a rigid screed stiffens less steeply than a half-space
//!   (exponent 1.35).
//! - Damping. Ceramic's loss factor is of order 1e-3, so touchdown rings with the foot's own
//!   damping. Plasticised PVC has its glass transition near room temperature and a loss factor
//!   of 0.1-0.3 there, the reason it is sold as a damping and acoustic floor: a PVC touchdown is
//!   damped more than twice as strongly, and its shear follows the leg with the lag of a
//!   compliant layer.
//! - Friction. Rubber's friction is adhesion plus hysteresis in the deformed material (Persson,
//!   J. Chem. Phys. 115, 3840, 2001); a smooth, hard glaze offers adhesion only, and in
//!   comparative sliding tests of a rubber sole over floorings ceramic gave the lowest friction
//!   (Ali et al., "Friction coefficient of rubber sliding against flooring materials", J. Egypt.
//!   Soc. Tribology), with dry static coefficients of glazed tiles of about 0.4-0.7 by method
//!   (Demarch et al., Int. J. Metrol. Qual. Eng. 10, 4, 2019). Tiles take the middle of that
//!   range; PVC a step above it.
//!
//! Not modelled: PVC's creep under a sustained load (a slow extra sinkage within a stance that
//! recovers after lift-off) and grout joints between tiles.

/// One of the eight terrains of the PUTany data set, in its class order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Terrain {
    Carpet,
    ArtificialGrass,
    Rubber,
    Sand,
    Foam,
    Rocks,
    CeramicTiles,
    Pvc,
}

/// How a terrain responds to a foot; see the module documentation for the values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactParameters {
    /// Static sinkage under the 150 N reference load, in m; sets the Hunt-Crossley stiffness
    /// `k = 150 / sinkage^n`.
    pub reference_sinkage_m: f64,
    /// Hunt-Crossley exponent `n` in `F = k d^n (1 + c v)` (1.5 is Hertzian, 1 a linear foam).
    pub exponent: f64,
    /// Hunt-Crossley damping `c`, in s/m.
    pub damping_s_per_m: f64,
    /// Share of the deepest indentation that stays as permanent sinkage (0 is elastic).
    pub plasticity: f64,
    /// Static Coulomb friction coefficient of the foot's rubber on this terrain.
    pub static_friction: f64,
    /// Kinetic (sliding) friction coefficient.
    pub kinetic_friction: f64,
    /// Relative standard deviation of friction between walks (dust, moisture, wear).
    pub friction_spread: f64,
    /// Time constant with which the shear force follows the leg's demand, in s (terrain shear
    /// compliance).
    pub shear_lag_s: f64,
    /// Standard deviation of the local surface tilt under the foot, in rad.
    pub roughness_rad: f64,
    /// Probability that the support settles suddenly once during a stance.
    pub settle_probability: f64,
    /// Depth of such a settling, in m.
    pub settle_depth_m: f64,
    /// Relative force ripple from the surface texture (fibres, grains, rock edges) in stance.
    pub texture: f64,
    /// Frequency of the stick-slip vibration while the foot slides, in Hz.
    pub stick_slip_hz: f64,
}

impl Terrain {
    pub const ALL: [Terrain; 8] = [
        Terrain::Carpet,
        Terrain::ArtificialGrass,
        Terrain::Rubber,
        Terrain::Sand,
        Terrain::Foam,
        Terrain::Rocks,
        Terrain::CeramicTiles,
        Terrain::Pvc,
    ];

    /// Class index, as in PUTany.
    pub fn index(self) -> u16 {
        self as u16
    }

    pub fn from_index(index: u16) -> Option<Terrain> {
        Self::ALL.get(usize::from(index)).copied()
    }

    /// Class name, as in PUTany.
    pub fn name(self) -> &'static str {
        match self {
            Terrain::Carpet => "carpet",
            Terrain::ArtificialGrass => "artificial_grass",
            Terrain::Rubber => "rubber",
            Terrain::Sand => "sand",
            Terrain::Foam => "foam",
            Terrain::Rocks => "rocks",
            Terrain::CeramicTiles => "ceramic_tiles",
            Terrain::Pvc => "pvc",
        }
    }

    /// Number of walks on this terrain in the default data set: uneven, as in a real campaign,
    /// and at least 10, so that validation and test hold two or more walks of every terrain
    /// (with one, a class's score would be that of a single walk's conditions).
    pub fn default_walks(self) -> u32 {
        match self {
            Terrain::Carpet => 16,
            Terrain::ArtificialGrass => 14,
            Terrain::Rubber => 14,
            Terrain::Sand => 12,
            Terrain::Foam => 10,
            Terrain::Rocks => 14,
            Terrain::CeramicTiles => 18,
            Terrain::Pvc => 12,
        }
    }

    pub fn contact(self) -> ContactParameters {
        let base = ContactParameters {
            reference_sinkage_m: 0.001,
            exponent: 1.5,
            damping_s_per_m: 1.0,
            plasticity: 0.0,
            static_friction: 0.8,
            kinetic_friction: 0.65,
            friction_spread: 0.05,
            shear_lag_s: 0.004,
            roughness_rad: 0.6f64.to_radians(),
            settle_probability: 0.0,
            settle_depth_m: 0.0,
            texture: 0.01,
            stick_slip_hz: 40.0,
        };
        match self {
            Terrain::Carpet => ContactParameters {
                reference_sinkage_m: 0.004,
                exponent: 1.3,
                damping_s_per_m: 1.6,
                plasticity: 0.05,
                static_friction: 0.85,
                kinetic_friction: 0.70,
                shear_lag_s: 0.008,
                roughness_rad: 1.5f64.to_radians(),
                texture: 0.02,
                ..base
            },
            Terrain::ArtificialGrass => ContactParameters {
                reference_sinkage_m: 0.006,
                exponent: 1.25,
                damping_s_per_m: 2.0,
                plasticity: 0.15,
                static_friction: 0.75,
                kinetic_friction: 0.62,
                shear_lag_s: 0.012,
                roughness_rad: 2.5f64.to_radians(),
                settle_probability: 0.05,
                settle_depth_m: 0.001,
                texture: 0.04,
                ..base
            },
            Terrain::Rubber => ContactParameters {
                reference_sinkage_m: 0.0025,
                exponent: 1.4,
                damping_s_per_m: 0.9,
                static_friction: 1.0,
                kinetic_friction: 0.9,
                shear_lag_s: 0.004,
                texture: 0.01,
                ..base
            },
            Terrain::Sand => ContactParameters {
                reference_sinkage_m: 0.009,
                exponent: 1.1,
                damping_s_per_m: 3.0,
                plasticity: 0.65,
                static_friction: 0.65,
                kinetic_friction: 0.55,
                friction_spread: 0.08,
                shear_lag_s: 0.020,
                roughness_rad: 3.0f64.to_radians(),
                settle_probability: 0.3,
                settle_depth_m: 0.002,
                texture: 0.05,
                stick_slip_hz: 25.0,
            },
            Terrain::Foam => ContactParameters {
                reference_sinkage_m: 0.016,
                exponent: 1.0,
                damping_s_per_m: 4.0,
                plasticity: 0.10,
                static_friction: 0.90,
                kinetic_friction: 0.75,
                shear_lag_s: 0.025,
                roughness_rad: 2.0f64.to_radians(),
                texture: 0.01,
                ..base
            },
            Terrain::Rocks => ContactParameters {
                reference_sinkage_m: 0.0015,
                exponent: 1.5,
                damping_s_per_m: 0.7,
                plasticity: 0.10,
                static_friction: 0.70,
                kinetic_friction: 0.55,
                friction_spread: 0.10,
                shear_lag_s: 0.003,
                roughness_rad: 8.0f64.to_radians(),
                settle_probability: 0.5,
                settle_depth_m: 0.003,
                texture: 0.07,
                stick_slip_hz: 55.0,
            },
            Terrain::CeramicTiles => ContactParameters {
                reference_sinkage_m: 0.0008,
                exponent: 1.5,
                damping_s_per_m: 0.8,
                static_friction: 0.50,
                kinetic_friction: 0.36,
                friction_spread: 0.15,
                shear_lag_s: 0.002,
                texture: 0.005,
                stick_slip_hz: 45.0,
                ..base
            },
            Terrain::Pvc => ContactParameters {
                reference_sinkage_m: 0.0014,
                exponent: 1.35,
                damping_s_per_m: 2.0,
                static_friction: 0.65,
                kinetic_friction: 0.52,
                friction_spread: 0.10,
                shear_lag_s: 0.006,
                texture: 0.01,
                stick_slip_hz: 30.0,
                ..base
            },
        }
    }
}

impl ContactParameters {
    /// Hunt-Crossley stiffness `k`, in N/m^n, from the reference sinkage.
    pub fn stiffness(&self) -> f64 {
        super::REFERENCE_LOAD_N / libm::pow(self.reference_sinkage_m, self.exponent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_round_trip_and_names_are_unique() {
        for terrain in Terrain::ALL {
            assert_eq!(Terrain::from_index(terrain.index()), Some(terrain));
        }
        let mut names: Vec<_> = Terrain::ALL.iter().map(|t| t.name()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 8);
        assert_eq!(Terrain::from_index(8), None);
    }

    #[test]
    fn parameters_are_physical() {
        for terrain in Terrain::ALL {
            let p = terrain.contact();
            assert!(p.kinetic_friction < p.static_friction, "{terrain:?}");
            assert!((0.0..1.0).contains(&p.plasticity), "{terrain:?}");
            assert!(p.stiffness() > 0.0 && p.stiffness().is_finite(), "{terrain:?}");
        }
        // Hard floors are stiffer than soft ground at the same load.
        assert!(
            Terrain::CeramicTiles.contact().reference_sinkage_m < Terrain::Foam.contact().reference_sinkage_m
        );
    }

    #[test]
    fn pvc_is_softer_more_damped_and_grippier_than_glazed_tiles() {
        let (tiles, pvc) = (Terrain::CeramicTiles.contact(), Terrain::Pvc.contact());
        // At the reference load and at a tenth of it: a softer floor at every load.
        for load in [
            super::super::REFERENCE_LOAD_N,
            super::super::REFERENCE_LOAD_N / 10.0,
        ] {
            let sinkage = |p: &ContactParameters| libm::pow(load / p.stiffness(), 1.0 / p.exponent);
            assert!(sinkage(&pvc) > 1.3 * sinkage(&tiles), "load {load} N");
        }
        assert!(pvc.damping_s_per_m >= 2.0 * tiles.damping_s_per_m);
        assert!(pvc.static_friction > tiles.static_friction && pvc.kinetic_friction > tiles.kinetic_friction);
        assert!(pvc.shear_lag_s > tiles.shear_lag_s);
    }
}
