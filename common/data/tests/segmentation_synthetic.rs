//! The contact segmenter on the default synthetic campaign, against its ground truth, and the
//! nearest-centroid yardstick of how hard the generated data is.

use common::dataset::ChannelStats;
use common::segmentation::{ContactMatcher, ContactSegmenter, ContactSegmenterConfig, TrueContact};
use terrain_data::nearest_centroid::NearestCentroid;
use terrain_data::synthetic::{FEET, SyntheticConfig, SyntheticStream, synthetic_dataset};

/// Runs one segmenter per foot over a stream, optionally corrupting samples, and returns the
/// matcher plus the segmenters (for their counters).
fn segment(
    config: &SyntheticConfig,
    corrupt: impl Fn(u64, usize) -> bool,
) -> (ContactMatcher, Vec<ContactSegmenter>) {
    let seg_config = ContactSegmenterConfig::synthetic_ft();
    let mut segmenters: Vec<_> = (0..FEET)
        .map(|_| ContactSegmenter::new(seg_config).unwrap())
        .collect();
    let mut onsets = vec![Vec::new(); FEET];
    let mut truth = vec![Vec::new(); FEET];
    for tick in SyntheticStream::new(config).unwrap() {
        for (foot, reading) in tick.feet.iter().enumerate() {
            let mut values = reading.values;
            if corrupt(tick.index, foot) {
                values[4] = f32::NAN;
            }
            if let Some(window) = segmenters[foot].push(&values) {
                assert!(window.values.iter().all(|v| v.is_finite()));
                assert_eq!(window.values.len(), 160 * 6);
                onsets[foot].push(window.first_index);
            }
            if let Some(contact) = reading.ended {
                truth[foot].push(TrueContact {
                    onset: contact.onset_tick,
                    end: contact.end_tick,
                });
            }
        }
    }
    let mut matcher = ContactMatcher::new(5);
    for foot in 0..FEET {
        matcher.add_stream(&truth[foot], &onsets[foot]);
    }
    (matcher, segmenters)
}

#[test]
fn finds_the_true_contacts_of_the_default_stream() {
    let (matcher, segmenters) = segment(&SyntheticConfig::default(), |_, _| false);
    let e = matcher.evaluation();
    assert!(e.true_contacts > 7000, "{e:?}");
    // Measured on seed 0: all 7554 contacts found, none invented, onset median +1 sample,
    // |error| p99 16 and max 57 samples (the long tail: bouncy touchdowns on hard floors).
    assert!(e.found_share >= 0.99, "{e:?}");
    assert!(e.false_contacts * 200 <= e.true_contacts, "{e:?}");
    assert!((0..=2).contains(&e.onset_error_median), "{e:?}");
    assert!(e.onset_error_abs_p99 <= 20, "{e:?}");
    assert!(e.onset_error_abs_max <= 80, "{e:?}");
    for s in &segmenters {
        assert_eq!(s.stats().non_finite_samples, 0);
        assert_eq!(s.stats().overlapping_contacts, 0);
    }
}

#[test]
fn corrupted_samples_are_counted_and_kept_out_of_windows() {
    let mut config = SyntheticConfig::with_seed(6);
    config.walks_per_terrain = [3, 0, 0, 3, 0, 0, 0, 0];
    config.walk_duration_s = (10.0, 12.0);
    // One NaN in every 997th sample of the left-front foot.
    let corrupt = |tick: u64, foot: usize| foot == 0 && tick % 997 == 500;
    let (matcher, segmenters) = segment(&config, corrupt);
    let stats = segmenters[0].stats();
    let samples = stats.samples;
    assert_eq!(
        stats.non_finite_samples,
        (0..samples).filter(|&t| t % 997 == 500).count() as u64
    );
    // A NaN inside a filling window discards it, and says so.
    assert!(stats.windows_discarded > 0);
    assert_eq!(segmenters[1].stats().non_finite_samples, 0);
    // Each corrupted sample costs at most the one contact it falls into (or just precedes);
    // none makes a window that starts in the middle of a stance.
    let e = matcher.evaluation();
    assert!(e.missed as u64 >= stats.windows_discarded, "{e:?}");
    assert!(e.missed as u64 <= stats.non_finite_samples, "{e:?}");
    assert_eq!(e.false_contacts, 0, "{e:?}");
    assert!(e.onset_error_abs_max <= 60, "{e:?}");
}

#[test]
fn nearest_centroid_is_far_from_chance_and_far_from_perfect() {
    let data = synthetic_dataset(&SyntheticConfig::default()).unwrap().dataset;
    let stats = ChannelStats::from_training(&data.train);
    let (mut train, mut test) = (data.train.clone(), data.test.clone());
    stats.normalise(&mut train);
    stats.normalise(&mut test);
    let model = NearestCentroid::fit(&train, 8);
    let accuracy = model.evaluate(&test).accuracy().unwrap();
    // Measured on seed 0: 50.9 %. Chance is 12.5 %; the classes overlap (tiles / PVC,
    // grass / foam / sand), so the simplest model stays far below what a real one should reach.
    assert!(
        (0.35..0.70).contains(&accuracy),
        "nearest-centroid accuracy {accuracy:.3}"
    );
}
