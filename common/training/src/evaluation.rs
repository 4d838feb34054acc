//! A model file on a data set's windows: its confusion matrix, whether it fits the data, its
//! single-window latency; `terrain eval`.

use std::error::Error;
use std::path::Path;

use common::dataset::{DatasetInfo, WindowSet};
use common::metrics::{ClassificationReport, ConfusionMatrix};
use rayon::prelude::*;
use terrain_data::dataset_files::{LoadedDataset, load_dataset};
use terrain_data::synthetic::{SyntheticConfig, synthetic_dataset};
use terrain_inference::{EngineChoice, TerrainModel};

/// Classifies every window of `set` through the model file, one window per call (the
/// windows shared out over rayon's threads).
pub fn evaluate(model: &TerrainModel, set: &WindowSet) -> Result<ConfusionMatrix, Box<dyn Error>> {
    let predicted: Vec<usize> = (0..set.len())
        .into_par_iter()
        .map(|i| {
            let window = set.window(i);
            model
                .infer(window.as_slice().expect("contiguous windows"))
                .map(|inference| inference.classes[0])
        })
        .collect::<Result<_, _>>()?;
    let mut matrix = ConfusionMatrix::new(model.metadata().class_count());
    for (&label, &class) in set.labels.iter().zip(&predicted) {
        matrix.record(usize::from(label), class)?;
    }
    Ok(matrix)
}

/// Checks that a model takes the data set's windows and names its classes.
pub fn check_fit(model: &TerrainModel, info: &DatasetInfo, data: &str) -> Result<(), String> {
    let m = model.metadata();
    let path = model.path().display();
    if m.window_length != info.window_length || m.channel_count() != info.channel_count() {
        return Err(format!(
            "{path} takes windows of {} x {}, the data set {data} has {} x {}",
            m.window_length,
            m.channel_count(),
            info.window_length,
            info.channel_count()
        ));
    }
    if m.class_names != info.class_names {
        return Err(format!(
            "{path} names the classes {:?}, the data set {data} has {:?}",
            m.class_names, info.class_names
        ));
    }
    Ok(())
}

/// `terrain eval`: the test split's report, printed and optionally written as JSON.
pub fn eval(
    model_path: &Path,
    engine: EngineChoice,
    data: &str,
    json: Option<&Path>,
) -> Result<(), Box<dyn Error>> {
    let model = TerrainModel::load_with(model_path, 1, engine)?;
    if let Some(reason) = model.fallback() {
        eprintln!("running tract, not the native engine: {reason}");
    }
    let loaded = load_dataset(data)?;
    check_fit(&model, &loaded.dataset.info, data)?;
    let report = ClassificationReport::new(
        &loaded.dataset.info.class_names,
        &evaluate(&model, &loaded.dataset.test)?,
    );
    println!(
        "{} ({} engine) on the test split of {}:\n",
        model.metadata().display_name(),
        model.engine(),
        loaded.dataset.info.name
    );
    print!("{}", report.to_markdown());
    if let Some(path) = json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}

/// Single-window inference latency on this thread, in nanoseconds: `inferences` calls on the
/// windows of `set` in turn, after 100 untimed calls that warm caches and scratch buffers.
pub fn time_inference(
    model: &TerrainModel,
    set: &WindowSet,
    inferences: usize,
) -> Result<hdrhistogram::Histogram<u64>, Box<dyn Error>> {
    let mut latency = common::metrics::latency_histogram();
    for i in 0..inferences + 100 {
        let window = set.window(i % set.len());
        let input = window.as_slice().expect("contiguous windows");
        let started = std::time::Instant::now();
        let inference = model.infer(input)?;
        let elapsed = started.elapsed();
        std::hint::black_box(inference);
        if i >= 100 {
            latency.saturating_record(elapsed.as_nanos() as u64);
        }
    }
    Ok(latency)
}

/// Windows of a synthetic campaign no model was trained on (seed 99), for benchmarks.
pub fn benchmark_windows() -> Result<LoadedDataset, Box<dyn Error>> {
    let mut config = SyntheticConfig::with_seed(99);
    config.walks_per_terrain = [3; 8];
    config.walk_duration_s = (8.0, 10.0);
    Ok(LoadedDataset::from_dataset(synthetic_dataset(&config)?.dataset))
}
