//! `terrain paper`: the HAPTR2 paper's evaluation regenerated on one data set by one command.
//!
//! Every method and variant is trained here (or taken from a model file trained on the same
//! data), tested once on the test split through its model file (Table 1), replayed through the
//! real pipeline, whose classifier measures single-window latency (Table 2), and HAPTR2 Light
//! with and without its Modality Attention Layer is compared (Table 3) and swept through the
//! paper's perturbations, applied by the publisher so that they cross shared memory like real
//! readings. Writes `report.json`, `report.md` and the PNG figures into the output directory.
//!
//! - `plan`: the methods and the sweeps;
//! - `reuse`: model files trained before on the same windows with the same recipe;
//! - `live`: the pipeline runs and what they measured;
//! - `report`: report.json and report.md;
//! - `figures`: the PNG figures.

mod figures;
mod live;
mod plan;
mod report;
mod reuse;

use std::error::Error;
use std::path::{Path, PathBuf};
use std::time::Instant;

use common::metrics::ClassificationReport;
use indicatif::{ProgressBar, ProgressStyle};
use terrain_data::dataset_files::{LoadedDataset, load_dataset};
use terrain_inference::TerrainModel;

use crate::augment::Augmentation;
use crate::data_digest::data_digest;
use crate::evaluation::{check_fit, evaluate};
use crate::fit::{TrainArgs, fit_and_test};

use figures::draw_figures;
use live::{LiveRunner, pipeline_launcher, replay_args};
use plan::{Method, WITH_MAL, WITHOUT_MAL, chosen_methods, methods, sweeps};
use report::{MethodResult, PaperReport, SweepPoint, SweepResult, to_markdown};
use reuse::{record_field, reusable_models};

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
        progress_label: None,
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
