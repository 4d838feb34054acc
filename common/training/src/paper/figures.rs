//! The report's PNG figures.

use std::error::Error;
use std::path::Path;

use crate::plots::{self, LabelledPoint, LineChart, Series};

use super::plan::{WITH_MAL, WITHOUT_MAL};
use super::report::{MethodResult, PaperReport, SweepPoint, SweepResult, percent};

pub(super) fn draw_figures(report: &PaperReport, out: &Path) -> Result<Vec<String>, Box<dyn Error>> {
    let mut figures = Vec::new();
    let mut save = |name: &str| {
        figures.push(name.to_owned());
        out.join(name)
    };
    let point = |m: &MethodResult, x: f64| LabelledPoint {
        label: format!("  {}", m.name),
        group: m.model.clone(),
        x,
        y: percent(m.test.accuracy),
    };
    let data = &report.data;
    plots::log_x_scatter(
        &save("accuracy-vs-parameters.png"),
        &format!("Test accuracy against model size ({data})"),
        "trainable parameters (networks) or stored values (classical models), log scale",
        "test accuracy Acc (%)",
        &report
            .methods
            .iter()
            .map(|m| point(m, m.parameters as f64))
            .collect::<Vec<_>>(),
    )?;
    plots::log_x_scatter(
        &save("accuracy-vs-latency.png"),
        &format!("Test accuracy against live single-window inference ({data})"),
        "classifier inference p50 (ms), log scale",
        "test accuracy Acc (%)",
        &report
            .methods
            .iter()
            .map(|m| point(m, m.live.inference_us.p50 / 1e3))
            .collect::<Vec<_>>(),
    )?;
    let with_mal = report
        .methods
        .iter()
        .find(|m| m.name == WITH_MAL)
        .expect("HAPTR2 Light is a method");
    plots::confusion_heat_map(
        &save("confusion-haptr2-light.png"),
        &format!(
            "HAPTR2 Light (MAL), test split: Acc {:.1} %, Acc_min {:.1} %",
            percent(with_mal.test.accuracy),
            percent(with_mal.test.acc_min)
        ),
        &with_mal.test.classes,
        &with_mal.test.confusion,
    )?;
    let label = |name: &str| {
        if name == WITH_MAL {
            "with MAL"
        } else {
            "without MAL"
        }
    };
    let accuracy_series = |sweep: &SweepResult, name: &str, suffix: &str| Series {
        name: format!("HAPTR2 Light {}{suffix}", label(name)),
        points: sweep
            .points
            .iter()
            .filter(|p| p.model == name)
            .map(|p| (p.value, percent(p.live.accuracy)))
            .collect(),
    };
    let sweep = |key: &str| {
        report
            .sweeps
            .iter()
            .find(|s| s.sweep.key == key)
            .expect("the three sweeps ran")
    };
    let load = sweep("load-force");
    plots::line_chart(
        &save("robustness-load.png"),
        &LineChart {
            title: "Live accuracy under a payload on the forces (publisher --load, stance only)".into(),
            x_label: "load added to each force channel (training standard deviations)".into(),
            y_label: "live accuracy Acc (%)".into(),
            y_range: 0.0..100.0,
            series: [WITH_MAL, WITHOUT_MAL]
                .iter()
                .map(|n| accuracy_series(load, n, ""))
                .collect(),
        },
    )?;
    let noise: Vec<Series> = ["force", "torque"]
        .iter()
        .flat_map(|modality| {
            let s = sweep(&format!("noise-{modality}"));
            [WITH_MAL, WITHOUT_MAL].map(|n| accuracy_series(s, n, &format!(", noise on {modality}s")))
        })
        .collect();
    plots::line_chart(
        &save("robustness-noise.png"),
        &LineChart {
            title: "Live accuracy under uniform noise (publisher --noise)".into(),
            x_label: "noise range on each channel of the modality (training standard deviations)".into(),
            y_label: "live accuracy Acc (%)".into(),
            y_range: 0.0..100.0,
            series: noise,
        },
    )?;
    let attention: Vec<LineChart> = report
        .sweeps
        .iter()
        .map(|s| {
            let runs: Vec<&SweepPoint> = s.points.iter().filter(|p| p.model == WITH_MAL).collect();
            let modalities: Vec<String> = runs
                .first()
                .map(|p| {
                    p.live
                        .modality_weights
                        .iter()
                        .map(|w| w.modality.clone())
                        .collect()
                })
                .unwrap_or_default();
            LineChart {
                title: s.sweep.describe(),
                x_label: format!("{} (training standard deviations)", s.sweep.kind.option()),
                y_label: "mean attention weight".into(),
                y_range: 0.0..1.0,
                series: modalities
                    .iter()
                    .enumerate()
                    .map(|(i, modality)| Series {
                        name: format!("weight of {modality}"),
                        points: runs
                            .iter()
                            .map(|p| {
                                (
                                    p.value,
                                    p.live.modality_weights.get(i).map_or(f64::NAN, |w| w.mean),
                                )
                            })
                            .collect(),
                    })
                    .collect(),
            }
        })
        .collect();
    plots::line_charts(
        &save("attention.png"),
        "HAPTR2 Light: the Modality Attention Layer's mean weight per modality, live",
        &attention,
    )?;
    Ok(figures)
}
