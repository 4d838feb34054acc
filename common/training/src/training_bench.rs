//! The training step of a network, burn against the HAPTR2 authors' PyTorch (the architecture of
//! SPEC 4.1 in `scripts/haptr2_torch_step.py`, the reference a user would pick), at each thread
//! count in turn, in interleaved rounds so that a noisy neighbour slows both alike. burn's
//! threads are a rayon pool of that size (its fused attention and its own kernels run in it),
//! PyTorch's `torch.set_num_threads` and OpenMP's.

use std::error::Error;

use common::metrics::{LatencySummary, latency_histogram};
use serde::Serialize;
use terrain_data::dataset_files::LoadedDataset;

use crate::haptr2::HaptrVersion;
use crate::network::NetworkConfig;
use crate::python_child::PythonChild;
use crate::train::TimedSteps;

/// PyTorch's side, run with the user's Python.
const TORCH_SCRIPT: &str = include_str!("../scripts/haptr2_torch_step.py");
/// Rounds per thread count; each runs burn's steps, then PyTorch's.
const ROUNDS: usize = 4;
/// Untimed steps first (PyTorch's script warms up by as many).
const WARM_UP: usize = 3;

/// One thread count's figures, in microseconds per step.
#[derive(Debug, Clone, Serialize)]
pub struct TrainingStepFigures {
    pub threads: usize,
    pub batch_size: usize,
    pub burn: LatencySummary,
    pub pytorch: Option<LatencySummary>,
    /// burn's p50 over PyTorch's; at most 1 is the target.
    pub burn_over_pytorch: Option<f64>,
}

/// Times `steps` training steps per engine and thread count; notes say what ran and why
/// PyTorch did not, where it did not.
pub fn training_steps(
    network: &NetworkConfig,
    data: &LoadedDataset,
    batch_size: usize,
    steps: usize,
    threads: &[usize],
    python: &str,
    notes: &mut Vec<String>,
) -> Result<Vec<TrainingStepFigures>, Box<dyn Error>> {
    let mut figures = Vec::new();
    let per_round = steps.div_ceil(ROUNDS);
    for &n in threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build()?;
        let mut burn = TimedSteps::new(network, data, batch_size);
        let mut torch = match torch_reference(network, batch_size, n, python) {
            Ok(child) => {
                if figures.is_empty() {
                    notes.push(format!(
                        "PyTorch {} ({} parameters; the same architecture, AdamW, class-weighted cross-entropy, batch {batch_size})",
                        child.ready.split_whitespace().next().unwrap_or("?"),
                        child.ready.split_whitespace().nth(1).unwrap_or("?"),
                    ));
                }
                Some(child)
            }
            Err(reason) => {
                notes.push(format!("PyTorch skipped at {n} thread(s): {reason}"));
                None
            }
        };
        pool.install(|| burn.run(WARM_UP));
        let (mut burn_times, mut torch_times) = (latency_histogram(), latency_histogram());
        for _ in 0..ROUNDS {
            for t in pool.install(|| burn.run(per_round)) {
                burn_times.saturating_record(t.max(1));
            }
            if let Some(child) = torch.as_mut() {
                for t in child.durations(&per_round.to_string(), per_round)? {
                    torch_times.saturating_record(t.max(1));
                }
            }
        }
        let burn = LatencySummary::from_nanos(&burn_times);
        let pytorch = torch.is_some().then(|| LatencySummary::from_nanos(&torch_times));
        figures.push(TrainingStepFigures {
            threads: n,
            batch_size,
            burn,
            pytorch,
            burn_over_pytorch: pytorch.map(|p| burn.p50 / p.p50),
        });
    }
    Ok(figures)
}

/// The PyTorch child for `network`, which must be HAPTR2 (the one architecture the script has).
fn torch_reference(
    network: &NetworkConfig,
    batch_size: usize,
    threads: usize,
    python: &str,
) -> Result<PythonChild, String> {
    let NetworkConfig::Haptr(config) = network else {
        return Err("the PyTorch reference is HAPTR2's".into());
    };
    if config.version != HaptrVersion::V2 {
        return Err("the PyTorch reference is HAPTR2's, not HAPTR v1's".into());
    }
    let modalities: Vec<String> = config
        .modalities
        .iter()
        .map(|r| format!("{}-{}", r.start, r.end))
        .collect();
    let args = [
        threads.to_string(),
        config.variant.name().to_owned(),
        u8::from(config.modality_attention).to_string(),
        config.window_length.to_string(),
        config.channels.to_string(),
        config.classes.to_string(),
        modalities.join(","),
        batch_size.to_string(),
    ];
    PythonChild::start(python, TORCH_SCRIPT, &args, b"", "torch", threads)
}

/// The figures as Markdown rows: p50 / p99 per engine and thread count, and the ratio.
pub fn markdown(figures: &[TrainingStepFigures]) -> String {
    let ms = |s: &LatencySummary| format!("{:.1} / {:.1}", s.p50 / 1000.0, s.p99 / 1000.0);
    let rows: Vec<Vec<String>> = figures
        .iter()
        .map(|f| {
            vec![
                f.threads.to_string(),
                f.batch_size.to_string(),
                ms(&f.burn),
                f.pytorch.as_ref().map_or("-".into(), ms),
                f.burn_over_pytorch.map_or("-".into(), |r| format!("{r:.2}x")),
                f.burn.count.to_string(),
            ]
        })
        .collect();
    common::metrics::markdown_table(
        &[
            "threads",
            "batch",
            "burn step p50 / p99 ms",
            "PyTorch step p50 / p99 ms",
            "burn / PyTorch p50",
            "steps each",
        ],
        &rows,
    )
}
