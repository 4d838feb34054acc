//! `terrain paper --quick` end to end: every method trained, tested and run live through the
//! real pipeline, the robustness sweeps replayed with the publisher's perturbations, and every
//! table and figure written and readable.

use std::path::Path;
use std::time::Duration;

use e2e::{Process, RunFiles, binary, read_report, scratch, shared_memory_files, unique_prefix};
use serde_json::Value;

/// Width and the share of pixels that are not near-white, of a PNG file.
fn decode_png(path: &Path) -> (u32, f64) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap_or_else(|e| panic!("{}: not a PNG: {e}", path.display()));
    let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut pixels).unwrap();
    let channels = info.color_type.samples();
    let inked = pixels
        .chunks(channels)
        .filter(|p| p.iter().take(3).any(|&v| v < 200))
        .count();
    (info.width, inked as f64 / (info.width * info.height) as f64)
}

fn names(values: &Value) -> Vec<&str> {
    values
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap())
        .collect()
}

#[test]
fn the_quick_paper_run_writes_every_table_and_figure() {
    let out = scratch("paper");
    let prefix = unique_prefix("paper");
    let _cleanup = RunFiles(prefix.clone());
    let pipeline = binary("pipeline");
    let mut paper = Process::start(
        "terrain",
        &[
            "paper",
            "--data",
            "synthetic:0",
            "--quick",
            "--out",
            out.to_str().unwrap(),
            "--prefix",
            &prefix,
            "--pipeline",
            pipeline.to_str().unwrap(),
        ],
        &prefix,
    );
    let status = paper.wait(Duration::from_secs(1200));
    assert!(status.success(), "{}", paper.stderr_text());

    let report = read_report(&out);
    assert_eq!(report["quick"], true);
    let test_windows = report["test_windows"].as_u64().unwrap();
    assert_eq!(test_windows, 1554, "the whole test split of seed 0");
    let methods = &report["methods"];
    assert_eq!(
        names(methods),
        [
            "haptr2-light",
            "haptr2-light-nomal",
            "tcn-light",
            "cnn-rnn-standard",
            "dtw-knn-band-16",
            "rocket-per-channel",
            "minirocket-multivariate"
        ]
    );
    for m in methods.as_array().unwrap() {
        let name = m["name"].as_str().unwrap();
        // Table 1: tested once on every test window.
        assert_eq!(m["test"]["total"].as_u64(), Some(test_windows), "{name}");
        let acc = m["test"]["accuracy"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&acc), "{name}: {acc}");
        assert!(
            m["training_seconds"].as_f64().is_some(),
            "{name}: trained in this run"
        );
        // Table 2: from the live classifier, every window of the tour, none lost.
        let live = &m["live"];
        let predictions = live["predictions"].as_u64().unwrap();
        assert!(
            predictions >= 80,
            "{name}: 8 terrains x 2.5 s of four feet, got {predictions}"
        );
        assert_eq!(live["lost"], 0, "{name}");
        assert_eq!(
            live["inference_us"]["count"].as_u64(),
            Some(predictions),
            "{name}"
        );
        let p50 = live["inference_us"]["p50"].as_f64().unwrap();
        let max = live["inference_us"]["max"].as_f64().unwrap();
        assert!(p50 > 0.0 && p50 <= max, "{name}: p50 {p50} us, max {max} us");
        let run = read_report(Path::new(live["run"].as_str().unwrap()));
        assert_eq!(run["predictions_received"].as_u64(), Some(predictions), "{name}");
        // Only the model with a Modality Attention Layer reports its weights, which sum to 1.
        let weights = live["modality_weights"].as_array().unwrap();
        if name == "haptr2-light" {
            let modalities: Vec<&str> = weights.iter().map(|w| w["modality"].as_str().unwrap()).collect();
            assert_eq!(modalities, ["force", "torque"]);
            let sum: f64 = weights.iter().map(|w| w["mean"].as_f64().unwrap()).sum();
            assert!((sum - 1.0).abs() < 1e-3, "weights sum to {sum}");
        } else {
            assert!(weights.is_empty(), "{name}: {weights:?}");
        }
    }
    // The live runs of the HAPTR2 pair are the sweeps' unperturbed points.
    let live_of = |name: &str| {
        methods
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["name"] == name)
            .unwrap()["live"]
            .clone()
    };
    let sweeps = report["sweeps"].as_array().unwrap();
    let keys: Vec<&str> = sweeps.iter().map(|s| s["key"].as_str().unwrap()).collect();
    assert_eq!(keys, ["load-force", "noise-force", "noise-torque"]);
    for sweep in sweeps {
        let key = sweep["key"].as_str().unwrap();
        let values: Vec<f64> = sweep["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let high = if key == "load-force" { 2.0 } else { 0.25 };
        assert_eq!(values, [0.0, high / 2.0, high], "{key}");
        let points = sweep["points"].as_array().unwrap();
        assert_eq!(points.len(), 6, "{key}: two models x three values");
        for p in points {
            let model = p["model"].as_str().unwrap();
            if p["value"] == 0.0 {
                assert_eq!(p["live"], live_of(model), "{key}: {model}");
            } else {
                assert_eq!(p["live"]["lost"], 0);
                assert_ne!(p["live"]["run"], live_of(model)["run"], "{key}: a run of its own");
            }
            // A load presses only in stance, so the segmenter finds the same contacts.
            if key == "load-force" {
                assert_eq!(
                    p["live"]["predictions"],
                    live_of(model)["predictions"],
                    "{model} at {}",
                    p["value"]
                );
            }
        }
    }

    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    for heading in [
        "## Table 1: accuracy",
        "## Table 2: live single-window latency",
        "## Table 3: HAPTR2 Light with and without the Modality Attention Layer",
        "## Robustness sweeps",
    ] {
        assert!(markdown.contains(heading), "report.md lacks {heading:?}");
    }
    let figures: Vec<&str> = report["figures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    assert_eq!(
        figures,
        [
            "accuracy-vs-parameters.png",
            "accuracy-vs-latency.png",
            "confusion-haptr2-light.png",
            "robustness-load.png",
            "robustness-noise.png",
            "attention.png"
        ]
    );
    for figure in figures {
        assert!(
            markdown.contains(&format!("]({figure})")),
            "report.md does not show {figure}"
        );
        let (width, inked) = decode_png(&out.join(figure));
        assert!(width >= 1000, "{figure}: {width} px wide");
        assert!(
            inked > 0.01,
            "{figure}: only {:.2} % of it is drawn",
            100.0 * inked
        );
    }
    assert!(
        shared_memory_files(&prefix).is_empty(),
        "{:?}",
        shared_memory_files(&prefix)
    );
    std::fs::remove_dir_all(&out).unwrap();
}
