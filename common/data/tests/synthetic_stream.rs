//! The synthetic stream is reproducible to the byte and physically sane.

use common::dataset::Split;
use sha2::{Digest, Sha256};
use terrain_data::synthetic::{CHANNELS, SyntheticConfig, SyntheticStream, Terrain, WalkPlan};

/// SHA-256 of the first `seconds` of a seed's stream: every foot's six values (f32, little
/// endian) and its ground truth, tick by tick.
fn digest(seed: u64, seconds: u64) -> String {
    let config = SyntheticConfig::with_seed(seed);
    let mut hash = Sha256::new();
    for tick in SyntheticStream::new(&config)
        .unwrap()
        .take((400 * seconds) as usize)
    {
        for foot in &tick.feet {
            for v in foot.values {
                hash.update(v.to_le_bytes());
            }
            hash.update(foot.truth.contact.to_le_bytes());
            hash.update(foot.truth.terrain.to_le_bytes());
            hash.update([foot.truth.in_stance]);
        }
    }
    hash.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn seeded_stream_has_a_pinned_digest() {
    // Pinned: a change of this value is a change of the generated data, which invalidates
    // every trained model and recorded result. Change it only on purpose, and say so.
    assert_eq!(
        digest(0, 5),
        "4bc942d717be27d8131320acc0923ed14af7e9eb8933ff8176dee27729de02da"
    );
    assert_eq!(digest(0, 5), digest(0, 5));
    assert_ne!(digest(0, 5), digest(1, 5));
}

fn walk(terrain: Terrain, payload_kg: f64, slope_deg: f64) -> WalkPlan {
    WalkPlan {
        id: 0,
        terrain,
        split: Split::Train,
        duration_s: 20.0,
        speed_m_per_s: 0.5,
        slope_rad: slope_deg.to_radians(),
        payload_kg,
        friction_scale: 1.0,
        softness_scale: 1.0,
        damping_scale: 1.0,
        touchdown_speed_m_per_s: 0.3,
    }
}

/// Mean true normal force over the stance samples of a one-walk stream.
fn mean_stance_force(plan: WalkPlan) -> f64 {
    let config = SyntheticConfig::with_seed(9);
    let (mut sum, mut n) = (0.0, 0u64);
    for tick in SyntheticStream::from_walks(&config, vec![plan]) {
        for foot in tick.feet.iter().filter(|f| f.truth.is_stance()) {
            sum += foot.physics.normal_n;
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn stance_forces_scale_with_payload() {
    for terrain in [Terrain::Carpet, Terrain::Sand, Terrain::CeramicTiles] {
        let light = mean_stance_force(walk(terrain, 0.0, 0.0));
        let heavy = mean_stance_force(walk(terrain, 12.0, 0.0));
        // Two feet carry the robot in a trot: the mean stance load is about half its weight.
        let expected_light = 30.0 * 9.81 / 2.0;
        assert!(
            (light / expected_light - 1.0).abs() < 0.12,
            "{terrain:?}: {light:.1} N"
        );
        let ratio = heavy / light;
        assert!(
            (ratio - 42.0 / 30.0).abs() < 0.05,
            "{terrain:?}: ratio {ratio:.3}"
        );
    }
}

#[test]
fn friction_limits_hold_outside_slip_events() {
    let config = SyntheticConfig::with_seed(4);
    let slip_share = |terrain| {
        let (mut stance, mut slipping) = (0u64, 0u64);
        // Downhill at 6 degrees: the shear demand approaches the friction of smooth floors.
        for tick in SyntheticStream::from_walks(&config, vec![walk(terrain, 5.0, -6.0)]) {
            for foot in tick.feet.iter().filter(|f| f.truth.is_stance()) {
                let p = foot.physics;
                stance += 1;
                if p.slipping {
                    slipping += 1;
                } else {
                    let shear = p.shear_n[0].hypot(p.shear_n[1]);
                    assert!(
                        shear <= p.static_friction * p.normal_n * (1.0 + 1e-9) + 1e-9,
                        "{terrain:?}: shear {shear:.2} N over mu_s {:.2} x {:.2} N without a slip",
                        p.static_friction,
                        p.normal_n
                    );
                }
            }
        }
        slipping as f64 / stance as f64
    };
    let tiles = slip_share(Terrain::CeramicTiles);
    let rubber = slip_share(Terrain::Rubber);
    assert!(tiles > 0.02, "tiles should slip sometimes: {tiles:.4}");
    assert!(tiles > 3.0 * rubber, "tiles {tiles:.4} vs rubber {rubber:.4}");
}

#[test]
fn swing_phases_read_near_zero_force() {
    let config = SyntheticConfig::with_seed(2);
    let (mut swing_max, mut stance_sum, mut stance_n) = (0f32, 0f64, 0u64);
    for tick in SyntheticStream::new(&config).unwrap().take(400 * 300) {
        for foot in &tick.feet {
            let force = foot.values[..3].iter().map(|v| v * v).sum::<f32>().sqrt();
            if foot.truth.is_stance() {
                stance_sum += f64::from(force);
                stance_n += 1;
            } else {
                swing_max = swing_max.max(force);
            }
            assert_eq!(foot.values.len(), CHANNELS);
        }
    }
    let stance_mean = stance_sum / stance_n as f64;
    // Swing: the foot's inertia, noise and bias, a few newtons; stance: about half the weight.
    assert!(swing_max < 15.0, "swing reads up to {swing_max:.1} N");
    assert!(
        stance_mean > 10.0 * f64::from(swing_max),
        "stance mean {stance_mean:.1} N"
    );
}
