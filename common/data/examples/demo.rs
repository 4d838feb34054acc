//! The synthetic stream end to end, in one process: the four feet of the default campaign go
//! through one contact segmenter each, exactly as the classifier will see them live; the found
//! contacts are scored against the ground truth; a nearest-centroid classifier fitted on the
//! training walks names the terrain of every window found on the test walks.
//!
//! ```text
//! cargo run --release -p terrain-data --example demo [-- SEED]
//! ```

use std::process::ExitCode;
use std::time::Instant;

use common::dataset::{ChannelStats, Split};
use common::messages::GroundTruth;
use common::metrics::{ClassificationReport, ConfusionMatrix, markdown_table};
use common::segmentation::{ContactMatcher, ContactSegmenter, ContactSegmenterConfig, TrueContact};
use terrain_data::nearest_centroid::NearestCentroid;
use terrain_data::synthetic::{FEET, FOOT_NAMES, SyntheticConfig, SyntheticStream, synthetic_dataset};

fn main() -> ExitCode {
    let seed = match std::env::args().nth(1).map(|s| s.parse::<u64>()) {
        None => 0,
        Some(Ok(seed)) => seed,
        Some(Err(err)) => {
            eprintln!("error: the seed must be a non-negative integer ({err})");
            return ExitCode::FAILURE;
        }
    };
    match run(seed) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err}");
            ExitCode::FAILURE
        }
    }
}

fn run(seed: u64) -> Result<(), Box<dyn std::error::Error>> {
    let config = SyntheticConfig::with_seed(seed);
    let started = Instant::now();
    let data = synthetic_dataset(&config)?;
    let d = &data.dataset;
    println!(
        "Synthetic campaign, seed {seed}: {} walks, {} contacts; windows train / validation / test = {} / {} / {} ({:.1} s)",
        data.walks.len(),
        data.contacts.len(),
        d.train.len(),
        d.validation.len(),
        d.test.len(),
        started.elapsed().as_secs_f64()
    );

    let mut train = d.train.clone();
    let stats = ChannelStats::from_training(&train);
    stats.normalise(&mut train);
    let model = NearestCentroid::fit(&train, d.info.class_count());

    // The live path: per-foot segmentation of the continuous stream.
    let segmenter_config = ContactSegmenterConfig::synthetic_ft();
    let mut segmenters: Vec<ContactSegmenter> = (0..FEET)
        .map(|_| ContactSegmenter::new(segmenter_config))
        .collect::<Result<_, _>>()?;
    let mut confirmed_truth = [GroundTruth::UNKNOWN; FEET];
    let mut confirmed_walk = [0u32; FEET];
    let mut onsets: Vec<Vec<u64>> = vec![Vec::new(); FEET];
    let mut truth: Vec<Vec<TrueContact>> = vec![Vec::new(); FEET];
    let mut live = ConfusionMatrix::new(d.info.class_count());
    let mut window = vec![0f32; segmenter_config.window_length * segmenter_config.channels];
    let streamed = Instant::now();
    let mut samples = 0u64;
    for tick in SyntheticStream::new(&config)? {
        for (foot, reading) in tick.feet.iter().enumerate() {
            samples += 1;
            let segmenter = &mut segmenters[foot];
            let was_stance = segmenter.in_stance();
            if let Some(found) = segmenter.push(&reading.values) {
                onsets[foot].push(found.first_index);
                window.copy_from_slice(found.values);
                let label = confirmed_truth[foot];
                if data.walks[confirmed_walk[foot] as usize].split == Split::Test && label.is_stance() {
                    window
                        .chunks_mut(segmenter_config.channels)
                        .for_each(|s| stats.normalise_sample(s));
                    live.record(usize::from(label.terrain), model.predict(&window))?;
                }
            }
            if !was_stance && segmenters[foot].in_stance() {
                confirmed_truth[foot] = reading.truth;
                confirmed_walk[foot] = reading.walk;
            }
            if let Some(contact) = reading.ended {
                truth[foot].push(TrueContact {
                    onset: contact.onset_tick,
                    end: contact.end_tick,
                });
            }
        }
    }
    let stream_seconds = streamed.elapsed().as_secs_f64();

    let mut matcher = ContactMatcher::new(5);
    let mut rows = Vec::new();
    for foot in 0..FEET {
        let mut one = ContactMatcher::new(5);
        one.add_stream(&truth[foot], &onsets[foot]);
        matcher.add_stream(&truth[foot], &onsets[foot]);
        rows.push(segmentation_row(FOOT_NAMES[foot], &one.evaluation()));
    }
    let all = matcher.evaluation();
    rows.push(segmentation_row("all", &all));
    println!(
        "\nContact segmentation ({} samples of 4 feet in {stream_seconds:.1} s, {:.2} us per sample including the physics):\n",
        samples,
        1e6 * stream_seconds / samples as f64
    );
    print!(
        "{}",
        markdown_table(
            &[
                "foot",
                "true contacts",
                "found",
                "missed",
                "false",
                "onset error mean",
                "median",
                "|p99|",
                "|max|"
            ],
            &rows
        )
    );

    let mut test = d.test.clone();
    stats.normalise(&mut test);
    let offline = ClassificationReport::new(&d.info.class_names, &model.evaluate(&test));
    println!("\nNearest centroid on the test walks, windows cut at the true contacts:\n");
    print!("{}", offline.to_markdown());
    let online = ClassificationReport::new(&d.info.class_names, &live);
    println!("\nNearest centroid on the test walks, windows found by the segmenter:\n");
    print!("{}", online.to_markdown());
    Ok(())
}

fn segmentation_row(name: &str, e: &common::segmentation::SegmentationEvaluation) -> Vec<String> {
    vec![
        name.to_owned(),
        e.true_contacts.to_string(),
        format!("{} ({:.2} %)", e.found, 100.0 * e.found_share),
        e.missed.to_string(),
        e.false_contacts.to_string(),
        format!("{:+.2}", e.onset_error_mean),
        e.onset_error_median.to_string(),
        e.onset_error_abs_p99.to_string(),
        e.onset_error_abs_max.to_string(),
    ]
}
