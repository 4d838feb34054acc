//! `terrain table`: every model file given, evaluated on one data set's test split and timed on
//! single windows, beside the HAPTR2 paper's Table 1 (PUTany accuracy) and Table 2 (CPU latency)
//! figures. Writes `table.json` and `table.md`.

use std::error::Error;
use std::path::{Path, PathBuf};

use common::metrics::{ClassificationReport, LatencySummary, markdown_table};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use terrain_data::dataset_files::load_dataset;
use terrain_inference::TerrainModel;

use crate::evaluation::{benchmark_windows, check_fit, evaluate, time_inference};

/// The paper's figures for one method and variant, where it gives them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PaperFigures {
    /// PUTany test accuracy and lowest per-class recall, %.
    pub acc: Option<f64>,
    pub acc_min: Option<f64>,
    /// Single-sample CPU inference, ms (i7-9750H, PyTorch / sktime).
    pub cpu_ms: Option<f64>,
    /// Parameters as the paper quotes them.
    pub parameters: Option<usize>,
}

/// SPEC 5's paper anchors, by metadata model name and variant.
pub fn paper_figures(model: &str, variant: &str, modality_attention: bool) -> PaperFigures {
    let f = |acc, acc_min, cpu_ms, parameters| PaperFigures {
        acc,
        acc_min,
        cpu_ms,
        parameters,
    };
    match (model, variant) {
        // The paper quotes HAPTR2's parameter count without the MAL's 700.
        ("haptr2", "light") if modality_attention => f(Some(91.7), Some(80.7), Some(1.38), Some(12_568)),
        ("haptr2", "base") if modality_attention => f(Some(92.2), None, Some(2.25), Some(23_352)),
        ("haptr2", "large") if modality_attention => f(Some(92.7), None, Some(3.99), Some(44_920)),
        ("tcn", "light") => f(None, None, Some(1.37), None),
        ("cnn-rnn", _) => f(Some(93.0), Some(86.7), Some(11.68), None),
        ("rocket", _) => f(Some(84.9), None, Some(180.62), None),
        ("dtw-knn", "full") => f(Some(74.0), None, Some(1619.86), None),
        _ => PaperFigures::default(),
    }
}

#[derive(Debug, Serialize)]
struct TableRow {
    model: String,
    file: PathBuf,
    /// Trainable parameters (networks) or stored values (classical models).
    size: usize,
    test: ClassificationReport,
    latency_us: LatencySummary,
    paper: PaperFigures,
}

#[derive(Debug, Serialize)]
struct Table<'a> {
    data: &'a str,
    test_windows: usize,
    latency_windows: &'static str,
    inferences: usize,
    rows: Vec<TableRow>,
}

pub fn table(models: &[PathBuf], data: &str, inferences: usize, out: &Path) -> Result<(), Box<dyn Error>> {
    let loaded = load_dataset(data)?;
    let timing = benchmark_windows()?;
    let bar = ProgressBar::new(models.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} models {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let mut rows = Vec::new();
    for path in models {
        let model = TerrainModel::load(path, 1)?;
        let meta = model.metadata().clone();
        bar.set_message(meta.display_name());
        check_fit(&model, &loaded.dataset.info, data)?;
        let test = ClassificationReport::new(
            &loaded.dataset.info.class_names,
            &evaluate(&model, &loaded.dataset.test)?,
        );
        let latency = LatencySummary::from_nanos(&time_inference(&model, &timing.dataset.train, inferences)?);
        rows.push(TableRow {
            model: meta.display_name(),
            file: path.clone(),
            size: meta.parameters,
            test,
            latency_us: latency,
            paper: paper_figures(&meta.model, &meta.variant, meta.modality_attention),
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    let table = Table {
        data,
        test_windows: loaded.dataset.test.len(),
        latency_windows: "synthetic seed 99 (no model saw it)",
        inferences,
        rows,
    };
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let json = out.join("table.json");
    std::fs::write(&json, serde_json::to_string_pretty(&table)?)?;
    let md = out.join("table.md");
    std::fs::write(&md, to_markdown(&table))?;
    print!("{}", to_markdown(&table));
    println!("\nwrote {} and {}", json.display(), md.display());
    Ok(())
}

fn to_markdown(table: &Table<'_>) -> String {
    let percent = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.1}"));
    let body: Vec<Vec<String>> = table
        .rows
        .iter()
        .map(|r| {
            vec![
                format!("`{}`", r.model),
                percent(r.test.accuracy.map(|a| 100.0 * a)),
                r.test.acc_min_cell(1),
                r.size.to_string(),
                format!("{:.3}", r.latency_us.p50 / 1e3),
                format!("{:.3}", r.latency_us.p99 / 1e3),
                percent(r.paper.acc),
                percent(r.paper.acc_min),
                r.paper.cpu_ms.map_or("-".into(), |v| format!("{v:.2}")),
                r.paper.parameters.map_or("-".into(), |v| v.to_string()),
            ]
        })
        .collect();
    format!(
        "Test split of `{}` ({} windows); latency: one window per call on one thread, {} calls on {}.\n\
         Paper: HAPTR2 paper, PUTany test split and i7-9750H CPU.\n\n{}",
        table.data,
        table.test_windows,
        table.inferences,
        table.latency_windows,
        markdown_table(
            &[
                "model",
                "Acc %",
                "Acc_min % (class)",
                "parameters / values",
                "p50 ms",
                "p99 ms",
                "paper Acc %",
                "paper Acc_min %",
                "paper CPU ms",
                "paper parameters",
            ],
            &body,
        )
    )
}
