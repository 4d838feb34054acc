//! The report: what every method and sweep point gave, as JSON and as Markdown tables.

use std::path::PathBuf;

use common::metrics::{ClassificationReport, markdown_table};
use serde::Serialize;

use super::live::LiveResult;
use super::plan::{Sweep, WITH_MAL, WITHOUT_MAL};

#[derive(Debug, Serialize)]
pub(super) struct MethodResult {
    pub(super) name: String,
    pub(super) model: String,
    pub(super) variant: String,
    pub(super) modality_attention: bool,
    /// Trainable parameters (networks) or stored values (classical models).
    pub(super) parameters: usize,
    pub(super) file: PathBuf,
    /// Seconds spent training or fitting here; `None` for a reused file.
    pub(super) training_seconds: Option<f64>,
    /// The command that made the file, from its training record.
    pub(super) made_by: Option<String>,
    pub(super) test: ClassificationReport,
    pub(super) live: LiveResult,
}

#[derive(Debug, Serialize)]
pub(super) struct SweepPoint {
    pub(super) value: f64,
    pub(super) model: String,
    pub(super) live: LiveResult,
}

#[derive(Debug, Serialize)]
pub(super) struct SweepResult {
    #[serde(flatten)]
    pub(super) sweep: Sweep,
    /// In training standard deviations of each channel of the modality.
    pub(super) unit: &'static str,
    pub(super) points: Vec<SweepPoint>,
}

#[derive(Debug, Serialize)]
pub(super) struct PaperReport {
    pub(super) command: String,
    pub(super) data: String,
    pub(super) quick: bool,
    /// The networks' training recipe, in words.
    pub(super) recipe: String,
    /// One training window in this many (and validation window), 1 for all.
    pub(super) train_every: usize,
    pub(super) test_windows: usize,
    /// What each live run replays of the test split.
    pub(super) live_replay: String,
    pub(super) seconds: f64,
    pub(super) methods: Vec<MethodResult>,
    pub(super) sweeps: Vec<SweepResult>,
    pub(super) figures: Vec<String>,
}

pub(super) fn percent(v: Option<f64>) -> f64 {
    v.map_or(f64::NAN, |v| 100.0 * v)
}

pub(super) fn to_markdown(r: &PaperReport) -> String {
    let pct = |v: Option<f64>| v.map_or("-".into(), |v| format!("{:.1}", 100.0 * v));
    let ms = |us: f64| format!("{:.3}", us / 1e3);
    let mut out = format!(
        "# The HAPTR2 paper's evaluation on `{}`\n\n`{}`: {:.0} s{}. The networks' training \
         batches perturbed: {}. Test split: {} windows, each \
         model tested once through its file, chosen on validation only. Live runs: the real \
         pipeline (publisher, classifier, recorder on iceoryx2 shared memory) replaying {} as \
         fast as the classifier takes it.\n\n",
        r.data,
        r.command,
        r.seconds,
        if r.quick {
            format!(
                " (quick mode: one training window in {}, one epoch; for checking the command, not for its numbers)",
                r.train_every
            )
        } else {
            String::new()
        },
        r.recipe,
        r.test_windows,
        r.live_replay,
    );
    out.push_str("## Table 1: accuracy\n\n");
    let rows: Vec<Vec<String>> = r
        .methods
        .iter()
        .map(|m| {
            vec![
                format!("`{}`", m.name),
                m.parameters.to_string(),
                pct(m.test.accuracy),
                m.test.acc_min_cell(1),
                m.test.macro_f1.map_or("-".into(), |f| format!("{f:.3}")),
                m.training_seconds.map_or_else(
                    || format!("reused: `{}`", m.file.display()),
                    |s| format!("trained here, {s:.0} s"),
                ),
            ]
        })
        .collect();
    out.push_str(&markdown_table(
        &[
            "method",
            "parameters / values",
            "Acc %",
            "Acc_min % (class)",
            "macro F1",
            "model",
        ],
        &rows,
    ));
    let reused: Vec<String> = r
        .methods
        .iter()
        .filter(|m| m.training_seconds.is_none())
        .map(|m| {
            format!(
                "- `{}`: `{}`\n",
                m.name,
                m.made_by.as_deref().unwrap_or("no record")
            )
        })
        .collect();
    if !reused.is_empty() {
        out.push_str("\nThe reused files were made by (from their training records):\n\n");
        out.push_str(&reused.concat());
    }
    out.push_str(
        "\n## Table 2: live single-window latency\n\nThe classifier's inference stage per window \
         (HdrHistogram, one window per call, one thread), from each method's live run; end to end \
         includes the queue of readings a replay at full speed builds.\n\n",
    );
    let rows: Vec<Vec<String>> = r
        .methods
        .iter()
        .map(|m| {
            let l = &m.live;
            vec![
                format!("`{}`", m.name),
                ms(l.inference_us.p50),
                ms(l.inference_us.p99),
                ms(l.inference_us.max),
                l.inference_us.count.to_string(),
                ms(l.end_to_end_us.p50),
                pct(l.accuracy),
            ]
        })
        .collect();
    out.push_str(&markdown_table(
        &[
            "method",
            "inference p50 ms",
            "p99 ms",
            "max ms",
            "windows",
            "end to end p50 ms",
            "live Acc %",
        ],
        &rows,
    ));
    out.push_str("\n## Table 3: HAPTR2 Light with and without the Modality Attention Layer\n\n");
    let worst = |name: &str, key: &str| {
        r.sweeps
            .iter()
            .find(|s| s.sweep.key == key)
            .and_then(|s| s.points.iter().rfind(|p| p.model == name))
            .map_or("-".into(), |p| pct(p.live.accuracy))
    };
    let rows: Vec<Vec<String>> = r
        .methods
        .iter()
        .filter(|m| m.name == WITH_MAL || m.name == WITHOUT_MAL)
        .map(|m| {
            vec![
                format!("`{}`", m.name),
                m.parameters.to_string(),
                pct(m.test.accuracy),
                pct(m.test.acc_min),
                ms(m.live.inference_us.p50),
                worst(&m.name, "load-force"),
                worst(&m.name, "noise-force"),
                worst(&m.name, "noise-torque"),
            ]
        })
        .collect();
    let last = |key: &str| {
        r.sweeps
            .iter()
            .find(|s| s.sweep.key == key)
            .and_then(|s| s.sweep.values.last().copied())
            .unwrap_or(f64::NAN)
    };
    out.push_str(&markdown_table(
        &[
            "model".to_owned(),
            "parameters".to_owned(),
            "Acc %".to_owned(),
            "Acc_min %".to_owned(),
            "inference p50 ms".to_owned(),
            format!("live Acc %, load {} on forces", last("load-force")),
            format!("noise {} on forces", last("noise-force")),
            format!("noise {} on torques", last("noise-torque")),
        ],
        &rows,
    ));
    out.push_str(
        "\n## Robustness sweeps\n\nLive accuracy (and the MAL model's mean attention weights) as \
         the publisher perturbs one modality, in training standard deviations of each channel. \
         The load is the paper's payload: added to the forces while the foot stands (a bias in \
         swing too would hold the contact segmenter in stance).\n\n",
    );
    for s in &r.sweeps {
        out.push_str(&format!("### {}\n\n", s.sweep.describe()));
        let rows: Vec<Vec<String>> = s
            .sweep
            .values
            .iter()
            .map(|&value| {
                let at = |name: &str| s.points.iter().find(|p| p.model == name && p.value == value);
                let weights = at(WITH_MAL).map_or("-".into(), |p| {
                    p.live
                        .modality_weights
                        .iter()
                        .map(|w| format!("{} {:.3}", w.modality, w.mean))
                        .collect::<Vec<_>>()
                        .join(", ")
                });
                vec![
                    format!("{value}"),
                    at(WITH_MAL).map_or("-".into(), |p| pct(p.live.accuracy)),
                    at(WITHOUT_MAL).map_or("-".into(), |p| pct(p.live.accuracy)),
                    weights,
                ]
            })
            .collect();
        out.push_str(&markdown_table(
            &["value", "with MAL Acc %", "without MAL Acc %", "MAL weights"],
            &rows,
        ));
        out.push('\n');
    }
    out.push_str("## Figures\n\n");
    for figure in &r.figures {
        out.push_str(&format!("![{figure}]({figure})\n\n"));
    }
    out
}

#[cfg(test)]
mod tests {
    use common::metrics::{ConfusionMatrix, LatencySummary};
    use common::run_report::ModalityWeight;

    use super::*;
    use crate::paper::plan::Perturbation;

    fn live(accuracy: f64, weights: &[(&str, f64)]) -> LiveResult {
        let latency = LatencySummary {
            p50: 250.0,
            p90: 300.0,
            p99: 400.0,
            p999: 450.0,
            max: 500.0,
            count: 10,
        };
        LiveResult {
            run: PathBuf::from("live/run"),
            predictions: 10,
            lost: 0,
            accuracy: Some(accuracy),
            acc_min: Some(0.5),
            acc_min_class: Some("pvc".into()),
            inference_us: latency,
            end_to_end_us: latency,
            modality_weights: weights
                .iter()
                .map(|&(modality, mean)| ModalityWeight {
                    modality: modality.into(),
                    mean,
                })
                .collect(),
        }
    }

    fn method(name: &str, trained: Option<f64>) -> MethodResult {
        let classes = ["tiles".to_owned(), "pvc".to_owned()];
        let confusion = ConfusionMatrix::from_rows(&[vec![3, 1], vec![1, 3]]).unwrap();
        MethodResult {
            name: name.into(),
            model: "haptr2".into(),
            variant: "light".into(),
            modality_attention: name == WITH_MAL,
            parameters: 13_268,
            file: PathBuf::from(format!("models/{name}.onnx")),
            training_seconds: trained,
            made_by: Some(format!("terrain train ({name})")),
            test: ClassificationReport::new(&classes, &confusion),
            live: live(0.8, &[]),
        }
    }

    #[test]
    fn the_markdown_holds_every_table_with_the_sweeps_last_points_and_the_reused_files() {
        let point = |value, model: &str, accuracy, weights: &[(&str, f64)]| SweepPoint {
            value,
            model: model.into(),
            live: live(accuracy, weights),
        };
        let report = PaperReport {
            command: "terrain paper --data synthetic:0".into(),
            data: "synthetic:0".into(),
            quick: false,
            recipe: "none".into(),
            train_every: 1,
            test_windows: 8,
            live_replay: "the whole test split".into(),
            seconds: 60.0,
            methods: vec![method(WITH_MAL, Some(42.0)), method(WITHOUT_MAL, None)],
            sweeps: vec![SweepResult {
                sweep: Sweep::new(Perturbation::Load, "force", vec![0.0, 2.0]),
                unit: "training standard deviations",
                points: vec![
                    point(0.0, WITH_MAL, 0.8, &[]),
                    point(2.0, WITH_MAL, 0.6, &[("force", 0.2), ("torque", 0.8)]),
                    point(0.0, WITHOUT_MAL, 0.7, &[]),
                    point(2.0, WITHOUT_MAL, 0.5, &[]),
                ],
            }],
            figures: vec!["attention.png".into()],
        };
        let markdown = to_markdown(&report);
        for expected in [
            // Table 1: test accuracy 6 of 8, the lowest recall with its class, how it was made.
            "| `haptr2-light` | 13268 | 75.0 | 75.0 (tiles) | 0.750 | trained here, 42 s |",
            "| `haptr2-light-nomal` | 13268 | 75.0 | 75.0 (tiles) | 0.750 | reused: `models/haptr2-light-nomal.onnx` |",
            "- `haptr2-light-nomal`: `terrain train (haptr2-light-nomal)`",
            // Table 2: milliseconds.
            "| `haptr2-light` | 0.250 | 0.400 | 0.500 | 10 | 0.250 | 80.0 |",
            // Table 3: each model at the sweep's last point; a sweep not run is "-".
            "live Acc %, load 2 on forces",
            "| `haptr2-light` | 13268 | 75.0 | 75.0 | 0.250 | 60.0 | - | - |",
            "| `haptr2-light-nomal` | 13268 | 75.0 | 75.0 | 0.250 | 50.0 | - | - |",
            // The sweep, point by point, with the MAL's weights.
            "### load on force in stance",
            "| 2 | 60.0 | 50.0 | force 0.200, torque 0.800 |",
            "![attention.png](attention.png)",
        ] {
            assert!(markdown.contains(expected), "missing {expected:?} in\n{markdown}");
        }
    }
}
