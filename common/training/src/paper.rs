//! `terrain paper`: the HAPTR2 paper's evaluation regenerated on one data set by one command.
//!
//! Every method and variant is trained here (or taken from a model file trained on the same
//! data), tested once on the test split through its model file (Table 1), replayed through the
//! real pipeline, whose classifier measures single-window latency (Table 2), and HAPTR2 Light
//! with and without its Modality Attention Layer is compared (Table 3) and swept through the
//! paper's perturbations, applied by the publisher so that they cross shared memory like real
//! readings. Writes `report.json`, `report.md` and the PNG figures into the output directory.

use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use common::dataset_files::{LoadedDataset, load_dataset};
use common::metrics::{ClassificationReport, LatencySummary, markdown_table};
use indicatif::{ProgressBar, ProgressStyle};
use recorder::report::{ModalityWeight, RunReport};
use serde::Serialize;
use terrain_inference::TerrainModel;

use crate::augment::Augmentation;
use crate::commands::{ModelArgs, ModelKind, TrainArgs, check_fit, evaluate, fit_and_test};
use crate::data_digest::data_digest;
use crate::haptr2::Variant;
use crate::plots::{self, LabelledPoint, LineChart, Series};

/// Everything `terrain paper` is asked.
#[derive(Debug, Clone, clap::Args)]
pub struct PaperArgs {
    /// A directory written by `terrain synth`, or synthetic:SEED.
    #[arg(long)]
    pub data: String,
    /// Where report.json, report.md, the figures, the model files and the live runs go.
    #[arg(long)]
    pub out: PathBuf,
    /// A few minutes: one variant per method, one training window in 8, one epoch, live runs
    /// of 2.5 s on each terrain, three points per sweep. For checking the command, not for
    /// its numbers.
    #[arg(long)]
    pub quick: bool,
    /// Directories of model files to use instead of training (repeatable): a file is used when
    /// its record (`FILE.json`) says it was trained on the same --data and the same windows
    /// (its data digest; a generator that changed since makes other windows). OUT/models is always
    /// looked at first, so a run that was stopped keeps the models it finished (a model stopped
    /// half-way is trained again from its start).
    #[arg(long)]
    pub reuse: Vec<PathBuf>,
    /// Only these rows of Table 1, by name (comma-separated), for example
    /// `haptr2-light,haptr2-light-nomal` to rerun the sweeps alone; both HAPTR2 Light variants
    /// must be among them, since the sweeps compare them.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// The networks' training recipe (the classical methods are fitted to the windows as they
    /// are); a reused network must have been trained with the same one.
    #[command(flatten)]
    pub augmentation: Augmentation,
    /// The pipeline launcher of the live runs (default: `pipeline` beside this executable).
    #[arg(long)]
    pub pipeline: Option<PathBuf>,
    /// The iceoryx2 prefix of the live runs, which run one after another (default: a fresh
    /// one per run).
    #[arg(long)]
    pub prefix: Option<String>,
    /// The command line, for the report (set by the binary, not an option).
    #[arg(skip)]
    pub command_line: String,
}

/// One row of Table 1: a method and variant, and how to make it.
#[derive(Debug, Clone)]
struct Method {
    /// The model's display name (`haptr2-light-nomal`), which its metadata must give.
    name: &'static str,
    spec: ModelArgs,
}

fn method(name: &'static str, kind: ModelKind, variant: Variant, set: impl FnOnce(&mut ModelArgs)) -> Method {
    let mut spec = ModelArgs {
        kind,
        variant,
        ..ModelArgs::default()
    };
    set(&mut spec);
    Method { name, spec }
}

const WITH_MAL: &str = "haptr2-light";
const WITHOUT_MAL: &str = "haptr2-light-nomal";

/// The paper's methods and variants. Epoch budgets are what a 2-core machine affords; each
/// network is chosen on validation, so a budget bounds the training, not the choice.
fn methods(quick: bool) -> Vec<Method> {
    use ModelKind::*;
    use Variant::*;
    if quick {
        let one_epoch = |m: &mut ModelArgs| m.epochs = 1;
        return vec![
            method(WITH_MAL, Haptr2, Light, one_epoch),
            method(WITHOUT_MAL, Haptr2, Light, |m| {
                m.epochs = 1;
                m.no_mal = true;
            }),
            method("tcn-light", Tcn, Light, one_epoch),
            method("cnn-rnn-standard", CnnRnn, Light, one_epoch),
            method("dtw-knn-band-16", DtwKnn, Light, |m| m.band = Some(16)),
            method("rocket-per-channel", Rocket, Light, |m| m.kernels = 200),
            method("minirocket-multivariate", Minirocket, Light, |m| m.features = 840),
        ];
    }
    let epochs = |n: usize| move |m: &mut ModelArgs| m.epochs = n;
    vec![
        method(WITH_MAL, Haptr2, Light, epochs(30)),
        method(WITHOUT_MAL, Haptr2, Light, |m| {
            m.epochs = 30;
            m.no_mal = true;
        }),
        method("haptr2-base", Haptr2, Base, epochs(6)),
        method("haptr2-large", Haptr2, Large, epochs(3)),
        method("haptr-light", Haptr, Light, epochs(10)),
        method("haptr-base", Haptr, Base, epochs(6)),
        method("tcn-light", Tcn, Light, epochs(10)),
        method("tcn-base", Tcn, Base, epochs(20)),
        method("tcn-large", Tcn, Large, epochs(4)),
        method("cnn-rnn-standard", CnnRnn, Light, epochs(6)),
        method("dtw-knn-full", DtwKnn, Light, |_| {}),
        method("dtw-knn-band-16", DtwKnn, Light, |m| m.band = Some(16)),
        method("rocket-per-channel", Rocket, Light, |_| {}),
        method("minirocket-multivariate", Minirocket, Light, |_| {}),
    ]
}

/// The rows `--only` names (all of them without it); an unknown name, or a choice without both
/// HAPTR2 Light variants, is refused.
fn chosen_methods(all: Vec<Method>, only: &[String]) -> Result<Vec<Method>, String> {
    if only.is_empty() {
        return Ok(all);
    }
    let known: Vec<&str> = all.iter().map(|m| m.name).collect();
    if let Some(unknown) = only.iter().find(|n| !known.contains(&n.as_str())) {
        return Err(format!(
            "--only {unknown}: not a method of this run; the methods are {}",
            known.join(", ")
        ));
    }
    for needed in [WITH_MAL, WITHOUT_MAL] {
        if !only.iter().any(|n| n == needed) {
            return Err(format!(
                "--only must include {needed}: the sweeps compare {WITH_MAL} with {WITHOUT_MAL}"
            ));
        }
    }
    Ok(all
        .into_iter()
        .filter(|m| only.iter().any(|n| n == m.name))
        .collect())
}

/// The publisher's perturbations the paper sweeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum Perturbation {
    /// A payload: added in stance only (`--load`).
    Load,
    /// Uniform noise (`--noise`).
    Noise,
}

impl Perturbation {
    /// The publisher's option, without its dashes.
    fn option(self) -> &'static str {
        match self {
            Perturbation::Load => "load",
            Perturbation::Noise => "noise",
        }
    }
}

/// A perturbation swept over its values, as the publisher applies it.
#[derive(Debug, Clone, Serialize)]
struct Sweep {
    /// `load-force`, `noise-torque`: names the runs and the figures' panels.
    key: String,
    kind: Perturbation,
    modality: &'static str,
    values: Vec<f64>,
}

impl Sweep {
    fn new(kind: Perturbation, modality: &'static str, values: Vec<f64>) -> Self {
        Self {
            key: format!("{}-{modality}", kind.option()),
            kind,
            modality,
            values,
        }
    }

    fn describe(&self) -> String {
        match self.kind {
            Perturbation::Load => format!("load on {} in stance", self.modality),
            Perturbation::Noise => format!("uniform noise on {}", self.modality),
        }
    }
}

/// The paper's Figs. 11 and 12: a payload of up to 2 standard deviations on the forces, and
/// uniform noise of range up to 0.25 on the forces, then the torques.
fn sweeps(quick: bool) -> Vec<Sweep> {
    let steps = |high: f64, n: usize| {
        (0..n)
            .map(|i| high * i as f64 / (n - 1) as f64)
            .collect::<Vec<_>>()
    };
    let (load, noise) = if quick { (3, 3) } else { (9, 6) };
    vec![
        Sweep::new(Perturbation::Load, "force", steps(2.0, load)),
        Sweep::new(Perturbation::Noise, "force", steps(0.25, noise)),
        Sweep::new(Perturbation::Noise, "torque", steps(0.25, noise)),
    ]
}

/// What the pipeline measured in one run.
#[derive(Debug, Clone, Serialize)]
struct LiveResult {
    /// The run's directory (its report.json, report.md, predictions.jsonl and log).
    run: PathBuf,
    predictions: u64,
    lost: u64,
    accuracy: Option<f64>,
    acc_min: Option<f64>,
    acc_min_class: Option<String>,
    /// The classifier's single-window inference, microseconds.
    inference_us: LatencySummary,
    /// Last reading published to prediction received, microseconds (queueing included: the
    /// runs replay as fast as the classifier takes the readings).
    end_to_end_us: LatencySummary,
    modality_weights: Vec<ModalityWeight>,
}

impl LiveResult {
    fn new(run: PathBuf, report: &RunReport) -> Self {
        let c = &report.classification;
        Self {
            run,
            predictions: report.predictions_received,
            lost: report.lost,
            accuracy: c.accuracy,
            acc_min: c.acc_min,
            acc_min_class: c.acc_min_class.clone(),
            inference_us: report.latency_us.inference,
            end_to_end_us: report.latency_us.end_to_end,
            modality_weights: report.modality_weights.clone(),
        }
    }
}

#[derive(Debug, Serialize)]
struct MethodResult {
    name: String,
    model: String,
    variant: String,
    modality_attention: bool,
    /// Trainable parameters (networks) or stored values (classical models).
    parameters: usize,
    file: PathBuf,
    /// Seconds spent training or fitting here; `None` for a reused file.
    training_seconds: Option<f64>,
    /// The command that made the file, from its training record.
    made_by: Option<String>,
    test: ClassificationReport,
    live: LiveResult,
}

#[derive(Debug, Serialize)]
struct SweepPoint {
    value: f64,
    model: String,
    live: LiveResult,
}

#[derive(Debug, Serialize)]
struct SweepResult {
    #[serde(flatten)]
    sweep: Sweep,
    /// In training standard deviations of each channel of the modality.
    unit: &'static str,
    points: Vec<SweepPoint>,
}

#[derive(Debug, Serialize)]
struct PaperReport {
    command: String,
    data: String,
    quick: bool,
    /// The networks' training recipe, in words.
    recipe: String,
    /// One training window in this many (and validation window), 1 for all.
    train_every: usize,
    test_windows: usize,
    /// What each live run replays of the test split.
    live_replay: String,
    seconds: f64,
    methods: Vec<MethodResult>,
    sweeps: Vec<SweepResult>,
    figures: Vec<String>,
}

/// What the live runs replay, in the launcher's options, and in words: the whole test split,
/// or in quick mode a tour of every terrain (the first 2.5 s of one walk on each; 20 s of a
/// data set directory's stitched windows).
fn replay_args(data: &str, quick: bool) -> (Vec<String>, String) {
    let owned = |args: &[&str]| args.iter().map(|a| (*a).to_owned()).collect::<Vec<_>>();
    let mut args = owned(&["--max", "--split", "test"]);
    let words = match (data.strip_prefix("synthetic:"), quick) {
        (Some(seed), quick) => {
            args.extend(owned(&["--seed", seed]));
            if quick {
                args.extend(owned(&["--walks-per-terrain", "1", "--walk-seconds", "2.5"]));
                "the first 2.5 s of one test walk on each terrain"
            } else {
                "the whole test split"
            }
        }
        (None, quick) => {
            args.extend(owned(&["--data", data]));
            if quick {
                args.extend(owned(&["--duration", "20"]));
                "20 s of the test split's stitched windows"
            } else {
                "the whole test split"
            }
        }
    };
    (args, words.to_owned())
}

fn pipeline_launcher(given: Option<&Path>) -> Result<PathBuf, String> {
    let path = match given {
        Some(path) => path.to_owned(),
        None => std::env::current_exe()
            .map_err(|e| format!("cannot find this executable: {e}"))?
            .with_file_name("pipeline"),
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(format!(
            "the pipeline launcher {} is missing: build it (cargo build --release -p pipeline) or give --pipeline",
            path.display()
        ))
    }
}

/// A run of the real pipeline on the test split, as fast as the classifier takes readings.
struct LiveRunner {
    launcher: PathBuf,
    replay: Vec<String>,
    dir: PathBuf,
}

impl LiveRunner {
    fn run(&self, name: &str, model: &Path, perturbation: &[String]) -> Result<LiveResult, Box<dyn Error>> {
        let out = self.dir.join(name);
        let log_path = self.dir.join(format!("{name}.log"));
        let log = std::fs::File::create(&log_path)
            .map_err(|e| format!("cannot create {}: {e}", log_path.display()))?;
        let mut command = Command::new(&self.launcher);
        command
            .arg("run")
            .arg("--model")
            .arg(model)
            .arg("--out")
            .arg(&out)
            .args(&self.replay)
            .args(perturbation);
        let status = command
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .status()
            .map_err(|e| format!("cannot start {}: {e}", self.launcher.display()))?;
        if !status.success() {
            let text = std::fs::read_to_string(&log_path).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(5).collect();
            return Err(format!(
                "live run {name} failed ({status}); the end of {}:\n{}",
                log_path.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join("\n")
            )
            .into());
        }
        let report_path = out.join("report.json");
        let text =
            std::fs::read_to_string(&report_path).map_err(|e| format!("{}: {e}", report_path.display()))?;
        let report: RunReport =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", report_path.display()))?;
        if report.lost > 0 || !report.complete {
            return Err(format!(
                "live run {name}: {} predictions lost, complete: {} (see {})",
                report.lost,
                report.complete,
                log_path.display()
            )
            .into());
        }
        Ok(LiveResult::new(out, &report))
    }
}

/// The training record beside a model file (`FILE.json`), if it can be read.
fn training_record(path: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(path.with_extension("json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// A string field of the training record beside a model file.
fn record_field(path: &Path, field: &str) -> Option<String> {
    training_record(path)?[field].as_str().map(str::to_owned)
}

/// The training recipe a network's record names (`None` for a classical model's record).
fn trained_with(path: &Path) -> Option<Augmentation> {
    let record = training_record(path)?;
    let train = record.get("train")?;
    // Records written before recipes existed trained without one.
    Some(
        train
            .get("augmentation")
            .and_then(|a| serde_json::from_value(a.clone()).ok())
            .unwrap_or_default(),
    )
}

/// Model files in `dirs` trained on `data` whose windows had `digest`, by display name (the
/// first directory wins).
fn reusable_models(
    dirs: &[PathBuf],
    data: &str,
    digest: &str,
    recipe: &Augmentation,
) -> Vec<(String, PathBuf)> {
    let mut found: Vec<(String, PathBuf)> = Vec::new();
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "onnx" || x == "safetensors"))
            .collect();
        files.sort();
        for path in files {
            let name = match TerrainModel::load(&path, 1) {
                Ok(model) => model.metadata().display_name(),
                Err(e) => {
                    eprintln!("paper: not using {}: {e}", path.display());
                    continue;
                }
            };
            match (record_field(&path, "data"), record_field(&path, "data_digest")) {
                (Some(d), Some(g)) if d == data && g == digest => match trained_with(&path) {
                    // A classical model has no recipe; a network must have this one.
                    Some(used) if used != *recipe => eprintln!(
                        "paper: not using {} ({name}): trained with the recipe {}, this run's is {}",
                        path.display(),
                        used.describe(),
                        recipe.describe()
                    ),
                    _ if !found.iter().any(|(n, _)| *n == name) => found.push((name, path)),
                    _ => {}
                },
                (Some(d), _) if d == data => eprintln!(
                    "paper: not using {} ({name}): trained on {data}, but not on the windows it gives now \
                     (its record's data_digest differs or is missing)",
                    path.display()
                ),
                (other, _) => eprintln!(
                    "paper: not using {} ({name}): its record says it was trained on {}",
                    path.display(),
                    other.unwrap_or_else(|| "nothing readable".into())
                ),
            }
        }
    }
    found
}

/// Names the step the run is at: on the bar, or without a terminal (a log) as a line.
fn announce(bar: &ProgressBar, step: String) {
    if bar.is_hidden() {
        eprintln!(
            "paper: [{}/{}] {step}",
            bar.position() + 1,
            bar.length().unwrap_or(0)
        );
    }
    bar.set_message(step);
}

fn progress(len: u64) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

pub fn paper(args: &PaperArgs) -> Result<(), Box<dyn Error>> {
    let started = Instant::now();
    let launcher = pipeline_launcher(args.pipeline.as_deref())?;
    let mut data = load_dataset(&args.data)?;
    let train_every = if args.quick { 8 } else { 1 };
    if train_every > 1 {
        let dataset = &mut data.dataset;
        let thin = |n: usize| (0..n).step_by(train_every).collect::<Vec<_>>();
        dataset.train = dataset.train.select(&thin(dataset.train.len()));
        dataset.validation = dataset.validation.select(&thin(dataset.validation.len()));
    }
    let info = &data.dataset.info;
    for needed in ["force", "torque"] {
        if !info.modalities.iter().any(|m| m.name == needed) {
            return Err(format!(
                "{}: the paper's sweeps perturb forces and torques, and this data set has no {needed:?} modality",
                args.data
            )
            .into());
        }
    }
    let models_dir = args.out.join(if args.quick { "models-quick" } else { "models" });
    let live_dir = args.out.join("live");
    for dir in [&models_dir, &live_dir] {
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    let mut reuse_dirs = vec![models_dir.clone()];
    reuse_dirs.extend(args.reuse.iter().cloned());
    args.augmentation.validate()?;
    let reusable = reusable_models(&reuse_dirs, &args.data, &data_digest(&data), &args.augmentation);

    let methods: Vec<Method> = chosen_methods(methods(args.quick), &args.only)?
        .into_iter()
        .map(|mut m| {
            if m.spec.classical_spec().is_none() {
                m.spec.augmentation = args.augmentation.clone();
            }
            m
        })
        .collect();
    let sweeps = sweeps(args.quick);
    let perturbed_runs: usize = sweeps
        .iter()
        .map(|s| s.values.iter().filter(|v| **v > 0.0).count())
        .sum();
    let bar = progress((2 * methods.len() + 2 * perturbed_runs) as u64);
    let (mut replay, live_replay) = replay_args(&args.data, args.quick);
    if let Some(prefix) = &args.prefix {
        replay.extend(["--prefix".to_owned(), prefix.clone()]);
    }
    let live = LiveRunner {
        launcher,
        replay,
        dir: live_dir,
    };

    let mut results = Vec::new();
    for m in &methods {
        announce(&bar, format!("{}: training or loading", m.name));
        let (file, training_seconds, test) = obtain(m, &data, &args.data, &models_dir, &reusable, &bar)?;
        bar.inc(1);
        announce(&bar, format!("{}: live run", m.name));
        let model = TerrainModel::load(&file, 1)?;
        let meta = model.metadata();
        let live_result = live.run(m.name, &file, &[])?;
        bar.inc(1);
        results.push(MethodResult {
            name: m.name.to_owned(),
            model: meta.model.clone(),
            variant: meta.variant.clone(),
            modality_attention: meta.modality_attention,
            parameters: meta.parameters,
            made_by: record_field(&file, "command"),
            file,
            training_seconds,
            test,
            live: live_result,
        });
    }

    let mut sweep_results = Vec::new();
    for sweep in &sweeps {
        let mut points = Vec::new();
        for name in [WITH_MAL, WITHOUT_MAL] {
            let method = results
                .iter()
                .find(|r| r.name == name)
                .expect("both HAPTR2 Light variants are methods");
            for &value in &sweep.values {
                let live_result = if value == 0.0 {
                    method.live.clone()
                } else {
                    announce(&bar, format!("{name}: {} {value}", sweep.describe()));
                    let flag = [
                        format!("--{}", sweep.kind.option()),
                        format!("{}={value}", sweep.modality),
                    ];
                    let run = live.run(&format!("{name}-{}-{value}", sweep.key), &method.file, &flag)?;
                    bar.inc(1);
                    run
                };
                points.push(SweepPoint {
                    value,
                    model: name.to_owned(),
                    live: live_result,
                });
            }
        }
        sweep_results.push(SweepResult {
            sweep: sweep.clone(),
            unit: "training standard deviations",
            points,
        });
    }
    bar.finish_and_clear();

    let mut report = PaperReport {
        command: args.command_line.clone(),
        data: args.data.clone(),
        quick: args.quick,
        recipe: args.augmentation.describe(),
        train_every,
        test_windows: data.dataset.test.len(),
        live_replay,
        seconds: 0.0,
        methods: results,
        sweeps: sweep_results,
        figures: Vec::new(),
    };
    report.figures = draw_figures(&report, &args.out)?;
    report.seconds = started.elapsed().as_secs_f64();
    let json = args.out.join("report.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)
        .map_err(|e| format!("{}: {e}", json.display()))?;
    let md = args.out.join("report.md");
    std::fs::write(&md, to_markdown(&report)).map_err(|e| format!("{}: {e}", md.display()))?;
    println!(
        "wrote {} and {} with {} figures in {:.0} s",
        json.display(),
        md.display(),
        report.figures.len(),
        report.seconds
    );
    Ok(())
}

/// The method's model file (reused, or trained here into `models_dir`), the seconds spent
/// training it, and its test report through the file.
fn obtain(
    m: &Method,
    data: &LoadedDataset,
    data_name: &str,
    models_dir: &Path,
    reusable: &[(String, PathBuf)],
    bar: &ProgressBar,
) -> Result<(PathBuf, Option<f64>, ClassificationReport), Box<dyn Error>> {
    let classes = &data.dataset.info.class_names;
    if let Some((_, path)) = reusable.iter().find(|(name, _)| name == m.name) {
        bar.suspend(|| eprintln!("paper: {}: using {}", m.name, path.display()));
        let model = TerrainModel::load(path, 1)?;
        check_fit(&model, &data.dataset.info, data_name)?;
        let test = ClassificationReport::new(classes, &evaluate(&model, &data.dataset.test)?);
        return Ok((path.clone(), None, test));
    }
    let out = models_dir.join(format!("{}.{}", m.name, m.spec.file_extension()));
    let train_args = TrainArgs {
        spec: m.spec.clone(),
        data: data_name.to_owned(),
        out: out.clone(),
        checkpoint_dir: None,
        resume: false,
        command_line: format!("terrain paper (method {})", m.name),
    };
    let started = Instant::now();
    let confusion = bar.suspend(|| fit_and_test(&train_args, data))?.test;
    let seconds = started.elapsed().as_secs_f64();
    let name = TerrainModel::load(&out, 1)?.metadata().display_name();
    if name != m.name {
        return Err(format!(
            "{}: the trained model calls itself {name}, expected {}",
            out.display(),
            m.name
        )
        .into());
    }
    Ok((out, Some(seconds), ClassificationReport::new(classes, &confusion)))
}

fn percent(v: Option<f64>) -> f64 {
    v.map_or(f64::NAN, |v| 100.0 * v)
}

fn draw_figures(report: &PaperReport, out: &Path) -> Result<Vec<String>, Box<dyn Error>> {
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

fn to_markdown(r: &PaperReport) -> String {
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
            .and_then(|s| s.points.iter().filter(|p| p.model == name).next_back())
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
    use super::*;

    fn names(methods: &[Method]) -> Vec<&'static str> {
        methods.iter().map(|m| m.name).collect()
    }

    #[test]
    fn only_keeps_the_named_rows_in_table_order() {
        let only = ["tcn-light", WITHOUT_MAL, WITH_MAL].map(String::from);
        let chosen = chosen_methods(methods(false), &only).unwrap();
        assert_eq!(names(&chosen), vec![WITH_MAL, WITHOUT_MAL, "tcn-light"]);
        assert_eq!(chosen_methods(methods(false), &[]).unwrap().len(), 14);
    }

    #[test]
    fn a_record_names_its_recipe_and_older_records_trained_without_one() {
        let dir = std::env::temp_dir().join(format!("terrain-paper-recipe-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, record: serde_json::Value| {
            std::fs::write(dir.join(format!("{name}.json")), record.to_string()).unwrap();
            dir.join(format!("{name}.onnx"))
        };
        let recipe = Augmentation {
            bias: 1.0,
            ..Augmentation::default()
        };
        let with = write(
            "with",
            serde_json::json!({"train": {"epochs": 3, "augmentation": recipe}}),
        );
        let older = write("older", serde_json::json!({"train": {"epochs": 3}}));
        let classical = write("classical", serde_json::json!({"fit": {}}));
        assert_eq!(trained_with(&with), Some(recipe));
        assert_eq!(trained_with(&older), Some(Augmentation::default()));
        assert_eq!(trained_with(&classical), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn only_refuses_unknown_names_and_a_choice_without_both_light_variants() {
        let unknown = chosen_methods(methods(false), &[WITH_MAL.into(), "haptr9".into()]).unwrap_err();
        assert!(
            unknown.contains("haptr9") && unknown.contains("minirocket-multivariate"),
            "{unknown}"
        );
        let one = chosen_methods(methods(false), &[WITH_MAL.into()]).unwrap_err();
        assert!(one.contains(WITHOUT_MAL), "{one}");
    }
}
