//! `terrain bench`: single-window latency of one model file on every engine that runs it
//! (native, tract, and onnxruntime in a Python child process where it is importable), one
//! thread each, in interleaved rounds so that a noisy neighbour slows them all alike; then,
//! for networks, the burn training step of the architecture, and for DTW-KNN the pruned
//! against the brute-force search.

use std::error::Error;
use std::path::{Path, PathBuf};
use std::time::Instant;

use common::dataset::WindowSet;
use common::metrics::{LatencySummary, latency_histogram};
use common::model::ModelMetadata;
use hdrhistogram::Histogram;
use serde::Serialize;
use terrain_inference::native::Isa;
use terrain_inference::{Engine, EngineChoice, TerrainModel};

use crate::evaluation::{benchmark_windows, check_fit};
use crate::network::NetworkConfig;
use crate::python_child::PythonChild;
use crate::training_bench::{TrainingStepFigures, training_steps};

/// onnxruntime's side of the benchmark, run with the user's Python.
const ONNXRUNTIME_SCRIPT: &str = include_str!("../scripts/onnxruntime_bench.py");

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[arg(long)]
    pub model: PathBuf,
    /// auto: every engine that runs the file (native where it implements it, tract, and
    /// onnxruntime); native or tract: that engine and onnxruntime.
    #[arg(long, default_value_t)]
    pub engine: EngineChoice,
    /// Rounds; each times every engine in turn.
    #[arg(long, default_value_t = 20)]
    pub rounds: usize,
    /// Single-window inferences per engine and round.
    #[arg(long, default_value_t = 100)]
    pub per_round: usize,
    /// Training steps to time per engine and thread count (after 3 warm-up steps); 0 for none.
    #[arg(long, default_value_t = 20)]
    pub train_steps: usize,
    /// Thread counts of the training-step comparison with PyTorch, one after the other.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub train_threads: Vec<usize>,
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// The Python that runs onnxruntime (skipped, with a note, when it cannot import it).
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
}

/// One engine's figures, in microseconds.
#[derive(Debug, Clone, Serialize)]
pub struct EngineFigures {
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub count: u64,
    /// p50 over onnxruntime's p50, when onnxruntime ran.
    pub p50_over_onnxruntime: Option<f64>,
    /// p99 over this engine's own p50: the spread.
    pub p99_over_p50: f64,
}

#[derive(Debug, Serialize)]
pub struct BenchReport {
    pub model: String,
    pub path: String,
    /// The instruction set of the native kernels, when the native engine ran.
    pub native_isa: Option<&'static str>,
    /// Engine name -> figures, in the order they ran in each round.
    pub engines: serde_json::Map<String, serde_json::Value>,
    pub notes: Vec<String>,
    /// The training step, burn and PyTorch, per thread count.
    pub training: Vec<TrainingStepFigures>,
}

/// A timed engine: a name and a way to run `n` windows from `start` into a histogram.
enum Runner {
    Rust(Box<TerrainModel>),
    OnnxRuntime(OnnxRuntime),
}

pub fn bench(args: &BenchArgs) -> Result<(), Box<dyn Error>> {
    let data = benchmark_windows()?;
    let windows = &data.dataset.train;
    let mut notes = Vec::new();
    let first = TerrainModel::load_with(&args.model, 1, args.engine)?;
    check_fit(&first, &data.dataset.info, "synthetic (seed 99)")?;
    let meta = first.metadata().clone();
    if let Some(reason) = first.fallback() {
        notes.push(format!("native engine not used: {reason}"));
    }
    let native_isa = first.native().map(|n| n.isa().name());
    let mut runners: Vec<(String, Runner)> = Vec::new();
    let also_tract = args.engine == EngineChoice::Auto && first.engine() == Engine::Native;
    // The native engine also on the lesser instruction sets this CPU has (AVX2 + FMA where the
    // best is AVX-512: what most robot computers run), named by their set.
    let lesser: Vec<Isa> = match first.native() {
        Some(native) => Isa::available()
            .into_iter()
            .filter(|isa| isa.name() != native.isa().name() && !matches!(isa, Isa::Portable))
            .collect(),
        None => Vec::new(),
    };
    runners.push((first.engine().to_string(), Runner::Rust(Box::new(first))));
    for isa in lesser {
        let model = TerrainModel::load_with(&args.model, 1, EngineChoice::Native)?.with_native_isa(isa);
        runners.push((format!("native ({})", isa.name()), Runner::Rust(Box::new(model))));
    }
    if also_tract {
        let tract = TerrainModel::load_with(&args.model, 1, EngineChoice::Tract)?;
        runners.push(("tract".into(), Runner::Rust(Box::new(tract))));
    }
    if runners[0].0 != Engine::Classical.name() {
        match OnnxRuntime::start(&args.python, &args.model, windows, &meta) {
            Ok(ort) => {
                notes.push(format!(
                    "onnxruntime {} (one thread, {})",
                    ort.version, args.python
                ));
                runners.push(("onnxruntime".into(), Runner::OnnxRuntime(ort)));
            }
            Err(reason) => notes.push(format!("onnxruntime skipped: {reason}")),
        }
    }

    let mut histograms: Vec<Histogram<u64>> = runners.iter().map(|_| latency_histogram()).collect();
    // Round 0 warms caches, buffers and the CPU clock; it is not recorded.
    let windows_count = windows.len();
    for round in 0..=args.rounds {
        for ((_, runner), histogram) in runners.iter_mut().zip(&mut histograms) {
            let start = (round * args.per_round) % windows_count;
            let times = runner.time(windows, start, args.per_round)?;
            if round > 0 {
                for t in times {
                    histogram.saturating_record(t.max(1));
                }
            }
        }
    }
    // onnxruntime runs last in each round; its answers are checked against the first engine's.
    if let ([(_, Runner::Rust(model)), ..], [.., (_, Runner::OnnxRuntime(ort))]) = runners.split_at_mut(1) {
        notes.extend(ort.check_parity(model, windows)?);
    }
    let summaries: Vec<LatencySummary> = histograms.iter().map(LatencySummary::from_nanos).collect();
    let reference = runners
        .iter()
        .position(|(name, _)| name == "onnxruntime")
        .map(|i| summaries[i].p50);
    let mut engines = serde_json::Map::new();
    for ((name, _), s) in runners.iter().zip(&summaries) {
        let figures = EngineFigures {
            p50_us: s.p50,
            p90_us: s.p90,
            p99_us: s.p99,
            p999_us: s.p999,
            max_us: s.max,
            count: s.count,
            p50_over_onnxruntime: reference.map(|r| s.p50 / r),
            p99_over_p50: s.p99 / s.p50,
        };
        engines.insert(name.clone(), serde_json::to_value(figures)?);
    }

    let mut report = BenchReport {
        model: meta.display_name(),
        path: args.model.display().to_string(),
        native_isa,
        engines,
        notes,
        training: Vec::new(),
    };
    let mut extra_rows = Vec::new();
    if let Ok(network) = NetworkConfig::from_metadata(&meta)
        && args.train_steps > 0
    {
        report.training = training_steps(
            &network,
            &data,
            args.batch_size,
            args.train_steps,
            &args.train_threads,
            &args.python,
            &mut report.notes,
        )?;
    }
    let classical = match &runners[0].1 {
        Runner::Rust(model) => model.classical(),
        Runner::OnnxRuntime(_) => None,
    };
    if let Some(terrain_classical::ClassicalModel::DtwKnn(knn)) = classical {
        let (rows, note) = dtw_search(knn, &meta, windows, (args.rounds * args.per_round).min(50));
        extra_rows.extend(rows);
        report.notes.push(note);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report_markdown(&report, &extra_rows));
    }
    Ok(())
}

fn report_markdown(report: &BenchReport, extra: &[(String, LatencySummary)]) -> String {
    let mut out = format!(
        "{} ({}), single window, one thread{}:\n\n",
        report.model,
        report.path,
        report
            .native_isa
            .map(|isa| format!(", native kernels {isa}"))
            .unwrap_or_default()
    );
    let mut rows = vec![];
    for (name, figures) in &report.engines {
        let f = |key: &str| figures[key].as_f64().unwrap_or(f64::NAN);
        let ratio = figures["p50_over_onnxruntime"]
            .as_f64()
            .map_or("-".to_owned(), |r| format!("{r:.2}x"));
        rows.push(vec![
            name.clone(),
            format!("{:.1}", f("p50_us")),
            format!("{:.1}", f("p99_us")),
            format!("{:.1}", f("p999_us")),
            format!("{:.1}", f("max_us")),
            figures["count"].to_string(),
            ratio,
            format!("{:.2}", f("p99_over_p50")),
        ]);
    }
    out.push_str(&common::metrics::markdown_table(
        &[
            "engine",
            "p50 us",
            "p99 us",
            "p99.9 us",
            "max us",
            "count",
            "p50 / onnxruntime",
            "p99 / p50",
        ],
        &rows,
    ));
    if !extra.is_empty() {
        out.push('\n');
        let rows: Vec<(&str, LatencySummary)> = extra.iter().map(|(n, s)| (n.as_str(), *s)).collect();
        out.push_str(&LatencySummary::markdown(&rows));
    }
    if !report.training.is_empty() {
        out.push_str("\nTraining step, burn and PyTorch, interleaved rounds:\n\n");
        out.push_str(&crate::training_bench::markdown(&report.training));
    }
    for note in &report.notes {
        out.push_str(&format!("\n{note}\n"));
    }
    out
}

impl Runner {
    /// Nanoseconds of `n` single-window inferences from window `start` on.
    fn time(&mut self, windows: &WindowSet, start: usize, n: usize) -> Result<Vec<u64>, Box<dyn Error>> {
        match self {
            Runner::Rust(model) => {
                let mut buffers = model.buffers();
                let mut times = Vec::with_capacity(n);
                for i in 0..n {
                    let window = windows.window((start + i) % windows.len());
                    let input = window.as_slice().expect("contiguous windows");
                    let began = Instant::now();
                    std::hint::black_box(model.infer_into(input, &mut buffers)?);
                    times.push(began.elapsed().as_nanos() as u64);
                }
                Ok(times)
            }
            Runner::OnnxRuntime(ort) => ort.time(start, n),
        }
    }
}

/// onnxruntime in a Python child process, fed the same windows.
struct OnnxRuntime {
    child: PythonChild,
    version: String,
}

impl OnnxRuntime {
    fn start(python: &str, model: &Path, windows: &WindowSet, meta: &ModelMetadata) -> Result<Self, String> {
        let (length, channels) = (meta.window_length, meta.channel_count());
        let mut bytes = format!("{} {length} {channels}\n", windows.len()).into_bytes();
        for i in 0..windows.len() {
            bytes.extend(windows.window(i).iter().flat_map(|v| v.to_le_bytes()));
        }
        let args = [model.display().to_string()];
        let child = PythonChild::start(python, ONNXRUNTIME_SCRIPT, &args, &bytes, "onnxruntime", 1)?;
        Ok(Self {
            version: child.ready.clone(),
            child,
        })
    }

    fn time(&mut self, start: usize, n: usize) -> Result<Vec<u64>, Box<dyn Error>> {
        self.child.durations(&format!("{n} {start}"), n)
    }

    fn check_parity(
        &mut self,
        model: &TerrainModel,
        windows: &WindowSet,
    ) -> Result<Vec<String>, Box<dyn Error>> {
        let mut worst = 0f32;
        for start in (0..windows.len()).step_by((windows.len() / 8).max(1)) {
            let line = self.child.ask(&format!("probe {start}"))?;
            let theirs: Vec<f32> = line
                .split_whitespace()
                .map(str::parse)
                .collect::<Result<_, _>>()?;
            let window = windows.window(start);
            let ours = model.infer(window.as_slice().expect("contiguous windows"))?;
            for (a, b) in theirs.iter().zip(&ours.probabilities) {
                worst = worst.max((a - b).abs());
            }
        }
        Ok(vec![format!(
            "onnxruntime and the {} engine differ by at most {worst:.1e} on the probabilities of 8 windows",
            model.engine()
        )])
    }
}

/// Times the pruned and the brute-force neighbour search on the first `queries` windows of
/// `set` (z-scored as the model file says), checks they agree; rows and a note.
fn dtw_search(
    knn: &terrain_classical::DtwKnn,
    meta: &ModelMetadata,
    set: &WindowSet,
    queries: usize,
) -> (Vec<(String, LatencySummary)>, String) {
    let mut pruned = latency_histogram();
    let mut brute = latency_histogram();
    let mut search = terrain_classical::SearchCounts::default();
    let (mut asked, mut identical) = (0usize, 0usize);
    for i in 0..queries.min(set.len()) {
        let mut query: Vec<f32> = set.window(i).iter().copied().collect();
        query
            .chunks_mut(meta.channel_count())
            .for_each(|s| meta.normalisation.normalise_sample(s));
        let started = Instant::now();
        let (found, counts) = knn.neighbours(&query);
        pruned.saturating_record(started.elapsed().as_nanos() as u64);
        let started = Instant::now();
        let expected = knn.neighbours_brute_force(&query);
        brute.saturating_record(started.elapsed().as_nanos() as u64);
        asked += 1;
        search += counts;
        identical += usize::from(found == expected);
    }
    let (pruned, brute) = (
        LatencySummary::from_nanos(&pruned),
        LatencySummary::from_nanos(&brute),
    );
    let n = knn.labels().len() as f64 * asked as f64;
    let note = format!(
        "DTW-KNN over {} training windows, {asked} queries: brute force / pruned p50 = {:.1}x. \
         Per query and candidate: {:.1} % never looked at past LB_Kim, {:.1} % pruned by LB_Keogh \
         (query envelope), {:.1} % by LB_Keogh (candidate envelope), {:.1} % DTW started of which \
         {:.1} % abandoned early; the same neighbours as the brute force in every query: {}.",
        knn.labels().len(),
        brute.p50 / pruned.p50,
        100.0 * search.stopped_by_kim as f64 / n,
        100.0 * search.pruned_by_keogh_query as f64 / n,
        100.0 * search.pruned_by_keogh_candidate as f64 / n,
        100.0 * search.dtw_started as f64 / n,
        100.0 * search.dtw_abandoned as f64 / search.dtw_started.max(1) as f64,
        identical == asked,
    );
    (
        vec![
            ("DTW search, pruned".to_owned(), pruned),
            ("DTW search, brute force".to_owned(), brute),
        ],
        note,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figures(p50: f64, reference: f64) -> serde_json::Value {
        serde_json::to_value(EngineFigures {
            p50_us: p50,
            p90_us: p50 * 1.2,
            p99_us: p50 * 1.5,
            p999_us: p50 * 2.0,
            max_us: p50 * 3.0,
            count: 2000,
            p50_over_onnxruntime: Some(p50 / reference),
            p99_over_p50: 1.5,
        })
        .unwrap()
    }

    #[test]
    fn the_report_gives_each_engine_its_percentiles_and_ratio_to_onnxruntime() {
        let mut engines = serde_json::Map::new();
        engines.insert("native".into(), figures(200.0, 400.0));
        engines.insert("onnxruntime".into(), figures(400.0, 400.0));
        let report = BenchReport {
            model: "haptr2-light".into(),
            path: "m.onnx".into(),
            native_isa: Some("avx2+fma"),
            engines,
            notes: vec!["onnxruntime 1.32.0".into()],
            training: Vec::new(),
        };
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["engines"]["native"]["p50_us"], 200.0);
        assert_eq!(json["engines"]["native"]["p99_us"], 300.0);
        assert_eq!(json["engines"]["native"]["p999_us"], 400.0);
        assert_eq!(json["engines"]["native"]["p50_over_onnxruntime"], 0.5);
        let text = report_markdown(&report, &[]);
        assert!(text.contains("native kernels avx2+fma"), "{text}");
        assert!(
            text.contains("| native | 200.0 | 300.0 | 400.0 | 600.0 | 2000 | 0.50x | 1.50 |"),
            "{text}"
        );
        assert!(text.contains("onnxruntime 1.32.0"), "{text}");
    }

    #[test]
    fn a_python_that_cannot_run_is_a_note_not_a_failure() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/haptr2-light.onnx");
        let meta = common::model_file::read_metadata_and_id(&shipped).unwrap().0;
        let set = WindowSet::empty(meta.window_length, meta.channel_count());
        let err = OnnxRuntime::start("/nonexistent/python3", &shipped, &set, &meta)
            .err()
            .unwrap();
        assert!(err.contains("cannot start /nonexistent/python3"), "{err}");
    }
}
