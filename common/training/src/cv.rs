//! `terrain cv`: cross-validation on a published data set, per fold trained (chosen on the
//! fold's validation set) and tested once, then aggregated as the published tables do (the
//! folds' predictions pooled into one confusion matrix: Acc, lowest per-class recall), with
//! the per-fold spread beside it and the published numbers beside ours.
//!
//! A long run resumes after a stop (`--resume`): each finished fold leaves its result beside its
//! model (`fold-K.result.json`), read back instead of trained again; a network fold stopped
//! mid-training continues from its checkpoint (saved every epoch, with the per-epoch history).
//! Each network fold also draws its learning curve (`fold-K.curve.png`), and every finished
//! fold prints the time left. `--jobs N` trains N folds at once (of either protocol), each on
//! its own thread; a fold's training depends on nothing the others do.

use std::error::Error;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError};
use std::time::Instant;

use common::dataset::DatasetInfo;
use common::metrics::{ClassificationReport, ConfusionMatrix, markdown_table};
use serde::{Deserialize, Serialize};
use terrain_data::dataset_files::LoadedDataset;
use terrain_data::folds::{FoldUnit, PooledWindows};
use terrain_data::published::borealtc::{BorealTc, BorealTcProtocol};
use terrain_data::published::putany::{self, read_putany};
use terrain_data::published::qcat::read_qcat;

use crate::fit::{TrainArgs, fit_and_test};
use crate::model_args::ModelArgs;
use crate::plots::{LineChart, Series, line_charts};
use crate::train::EpochRecord;

/// The published data sets `terrain cv` reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PublishedDataset {
    /// The PUTany pickle (train_ds / val_ds / test_ds, signal_stats).
    Putany,
    /// A directory of {terrain}_{speed}_legSensors_{imu,raw}.csv files.
    Qcat,
    /// A directory of class folders with imu_XX.csv and pro_XX.csv per run.
    Borealtc,
}

impl PublishedDataset {
    /// The published protocol's fold count.
    fn default_folds(self) -> usize {
        match self {
            PublishedDataset::Qcat => 10,
            PublishedDataset::Putany | PublishedDataset::Borealtc => 5,
        }
    }
}

/// Which protocols to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ProtocolChoice {
    /// The published folds (BorealTC: over 5 s partitions; QCAT: over steps; PUTany: over
    /// windows).
    Published,
    /// Whole recordings held out per fold (BorealTC runs, QCAT trials): how the model does
    /// on a new run.
    Recording,
    /// PUTany's own train / validation / test split (the paper's Table 1 setting).
    Fixed,
    /// BorealTC and QCAT: published and recording; PUTany: fixed and published.
    Both,
}

/// One protocol to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Protocol {
    Folds(FoldUnit),
    Fixed,
}

impl Protocol {
    fn name(self) -> &'static str {
        match self {
            Protocol::Folds(unit) => unit.name(),
            Protocol::Fixed => "fixed-split",
        }
    }
}

impl ProtocolChoice {
    fn protocols(self, dataset: PublishedDataset) -> Result<Vec<Protocol>, String> {
        let putany = dataset == PublishedDataset::Putany;
        Ok(match self {
            ProtocolChoice::Published => vec![Protocol::Folds(FoldUnit::Published)],
            ProtocolChoice::Recording if putany => {
                return Err(
                    "--protocol recording: the PUTany pickle does not say which walk a window came \
                            from; use fixed or published"
                        .into(),
                );
            }
            ProtocolChoice::Recording => vec![Protocol::Folds(FoldUnit::Recording)],
            ProtocolChoice::Fixed if putany => vec![Protocol::Fixed],
            ProtocolChoice::Fixed => {
                return Err(
                    "--protocol fixed: only PUTany has a fixed split; use published or recording".into(),
                );
            }
            ProtocolChoice::Both if putany => vec![Protocol::Fixed, Protocol::Folds(FoldUnit::Published)],
            ProtocolChoice::Both => vec![
                Protocol::Folds(FoldUnit::Published),
                Protocol::Folds(FoldUnit::Recording),
            ],
        })
    }
}

/// Everything `terrain cv` is asked.
#[derive(Debug, Clone, clap::Args)]
pub struct CvArgs {
    #[arg(long, value_enum)]
    pub dataset: PublishedDataset,
    /// The data set as published (BorealTC: its directory).
    pub path: PathBuf,
    #[command(flatten)]
    pub spec: ModelArgs,
    /// Folds (default: the published protocol's, 5 for BorealTC and PUTany, 10 for QCAT).
    #[arg(long)]
    pub folds: Option<usize>,
    #[arg(long, value_enum, default_value_t = ProtocolChoice::Both)]
    pub protocol: ProtocolChoice,
    /// Shuffles the published protocol's units into folds.
    #[arg(long, default_value_t = 0)]
    pub fold_seed: u64,
    /// Run only the first N folds of each protocol (a quick look; the report says so).
    #[arg(long)]
    pub run_folds: Option<usize>,
    /// Keep every N-th training and validation window (BorealTC's 1.7 s windows every 0.1 s
    /// overlap by 94 %, so N > 1 trains faster on nearly the same information); every test
    /// window is always scored.
    #[arg(long, default_value_t = 1)]
    pub train_every: usize,
    /// Where fold models, report.json and report.md go.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue a run into the same --out that stopped: finished folds are read back, a fold
    /// in progress continues from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Folds trained at once, each on its own thread with the cores shared out: a network's
    /// training step gains little from a second thread, so two jobs on two cores finish about
    /// twice as soon. Each job holds one fold's windows. A fold's result depends on the threads
    /// it had, so a run repeats with the same --jobs on the same machine.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// The command line, for the report (set by the binary, not an option).
    #[arg(skip)]
    pub command_line: String,
}

/// A published result to print beside ours.
#[derive(Debug, Clone, Serialize)]
pub struct PublishedResult {
    pub model: &'static str,
    pub accuracy_percent: f64,
    pub lowest_recall_percent: f64,
    pub lowest_recall_class: &'static str,
}

/// BorealTC's published 5-fold results (on the full data set; this copy lacks three runs).
pub const BOREALTC_PUBLISHED: [PublishedResult; 5] = [
    published("CNN on spectrograms (Hamming window)", 93.96, 83.89, "asphalt"),
    published("Mamba", 93.51, 84.08, "asphalt"),
    published("LSTM", 82.47, 75.64, "snow"),
    published("CLSTM", 78.65, 70.87, "snow"),
    published("SVM", 78.04, 64.06, "snow"),
];

const fn published(
    model: &'static str,
    accuracy_percent: f64,
    lowest_recall_percent: f64,
    lowest_recall_class: &'static str,
) -> PublishedResult {
    PublishedResult {
        model,
        accuracy_percent,
        lowest_recall_percent,
        lowest_recall_class,
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct FoldResult {
    fold: usize,
    train_windows: usize,
    validation_windows: usize,
    test_windows: usize,
    /// Recordings (runs, trials) in the test fold.
    test_recordings: usize,
    model_file: PathBuf,
    test: ClassificationReport,
}

#[derive(Debug, Serialize)]
struct ProtocolResult {
    protocol: &'static str,
    folds: usize,
    folds_run: usize,
    /// Every fold's test predictions in one confusion matrix.
    pooled: ClassificationReport,
    /// Mean and population standard deviation of the folds' accuracies.
    fold_accuracy_mean: f64,
    fold_accuracy_std: f64,
    per_fold: Vec<FoldResult>,
}

#[derive(Debug, Serialize)]
struct CvReport<'a> {
    command: &'a str,
    dataset: PublishedDataset,
    path: &'a Path,
    windows: usize,
    recordings: usize,
    train_every: usize,
    fold_seed: u64,
    protocols: Vec<ProtocolResult>,
    published: &'a [PublishedResult],
    published_note: &'a str,
    /// Protocols asked for that could not run, and why.
    failed: Vec<ProtocolFailure>,
}

#[derive(Debug, Serialize)]
struct ProtocolFailure {
    protocol: &'static str,
    reason: String,
}

/// PUTany test accuracy in the HAPTR2 paper (SPEC 5): its fixed split, not folds.
pub const PUTANY_PUBLISHED: [PublishedResult; 2] = [
    published("HAPTR2 Light (paper, fixed split)", 91.7, 80.7, "-"),
    published("CNN-RNN (paper, fixed split)", 93.0, 86.7, "-"),
];

/// A published data set as read: every window pooled, and PUTany's own split.
struct PublishedData {
    pool: PooledWindows,
    fixed: Option<LoadedDataset>,
    published: &'static [PublishedResult],
    note: &'static str,
}

/// Every window of the data set at `path`, and what to compare with.
fn read_published(dataset: PublishedDataset, path: &Path) -> Result<PublishedData, Box<dyn Error>> {
    match dataset {
        PublishedDataset::Putany => {
            let fixed = read_putany(path)?;
            Ok(PublishedData {
                pool: putany::pooled_windows(&fixed),
                fixed: Some(fixed),
                published: &PUTANY_PUBLISHED,
                note: "published: the HAPTR2 paper's PUTany test split (Table 1), chosen by the authors' \
                       script on test accuracy; compare with our fixed-split row",
            })
        }
        PublishedDataset::Qcat => Ok(PublishedData {
            pool: read_qcat(path)?,
            fixed: None,
            published: &[],
            note: "no published QCAT figures are recorded in this project's reference",
        }),
        PublishedDataset::Borealtc => {
            let data = BorealTc::read(path)?;
            let published = data.is_published_set();
            Ok(PublishedData {
                pool: data.pooled_windows(&BorealTcProtocol::default()),
                fixed: None,
                published: if published { &BOREALTC_PUBLISHED } else { &[] },
                note: if published {
                    "published: 5-fold over 5 s partitions of the full BorealTC (116 min); this copy may \
                     lack runs (see its SUBSET.md), so the comparison is close to, not identical with, \
                     the published setting"
                } else {
                    "no published figures: this directory has BorealTC's layout but not the published \
                     data set's five class folders at 100 Hz, so BorealTC's table does not apply to it"
                },
            })
        }
    }
}

pub fn cv(args: &CvArgs) -> Result<(), Box<dyn Error>> {
    if args.train_every == 0 {
        return Err("--train-every 0: expected at least 1 (every window)".into());
    }
    if args.jobs == 0 {
        return Err("--jobs 0: expected at least 1 (one fold at a time)".into());
    }
    let protocols_asked = args.protocol.protocols(args.dataset)?;
    let folds = args.folds.unwrap_or(args.dataset.default_folds());
    let data = read_published(args.dataset, &args.path)?;
    let pool = &data.pool;
    let info = &pool.info;
    let recordings = distinct(&pool.windows.groups);
    println!(
        "{}: {} windows of {} x {} from {recordings} recordings, classes {}",
        info.name,
        pool.windows.len(),
        info.window_length,
        info.channel_count(),
        info.class_names.join(", ")
    );
    let folds_run = args.run_folds.unwrap_or(folds).min(folds);
    let several = protocols_asked.len() > 1;
    let mut plans = Vec::new();
    let mut failed = Vec::new();
    // With two protocols asked, one that cannot run does not cost the other's report.
    let mut fail = |protocol: Protocol, e: String| {
        eprintln!("\n{}: could not run: {e}", protocol.name());
        failed.push(ProtocolFailure {
            protocol: protocol.name(),
            reason: e,
        });
    };
    for protocol in protocols_asked {
        match plan_protocol(args, &data, protocol, folds, folds_run) {
            Ok(plan) => plans.push(plan),
            Err(e) if several => fail(protocol, e.to_string()),
            Err(e) => return Err(e),
        }
    }
    let mut protocols = Vec::new();
    for (plan, outcome) in plans.iter().zip(run_folds(args, &data, &plans)?) {
        match outcome.and_then(|folds| protocol_result(plan, info, folds).map_err(|e| e.to_string())) {
            Ok(result) => protocols.push(result),
            Err(e) if several => fail(plan.protocol, e),
            Err(e) => return Err(e.into()),
        }
    }
    let report = CvReport {
        command: &args.command_line,
        dataset: args.dataset,
        path: &args.path,
        windows: pool.windows.len(),
        recordings,
        train_every: args.train_every,
        fold_seed: args.fold_seed,
        protocols,
        published: data.published,
        published_note: data.note,
        failed,
    };
    let markdown = report_markdown(&report, &args.spec);
    std::fs::create_dir_all(&args.out)?;
    write_atomically(
        &args.out.join("report.json"),
        &serde_json::to_string_pretty(&report)?,
    )?;
    write_atomically(&args.out.join("report.md"), &markdown)?;
    println!("\n{markdown}\nwrote {}", args.out.join("report.md").display());
    match report.failed.as_slice() {
        [] => Ok(()),
        failed => Err(format!(
            "{} could not run (the report holds the other protocol's results): {}",
            failed.iter().map(|f| f.protocol).collect::<Vec<_>>().join(", "),
            failed
                .iter()
                .map(|f| f.reason.as_str())
                .collect::<Vec<_>>()
                .join("; ")
        )
        .into()),
    }
}

/// A protocol's folds, cut and checked before any of them trains.
struct ProtocolPlan {
    protocol: Protocol,
    /// The fold of every pooled window (none for PUTany's fixed split).
    fold_of_window: Option<Vec<usize>>,
    folds: usize,
    folds_run: usize,
}

impl ProtocolPlan {
    /// Training runs: the folds asked, or the one fixed split.
    fn runs(&self) -> usize {
        if self.fold_of_window.is_some() {
            self.folds_run
        } else {
            1
        }
    }
}

/// Assigns the windows to folds and cuts every fold once: a fold without a class's training
/// windows refuses the protocol before any training.
fn plan_protocol(
    args: &CvArgs,
    data: &PublishedData,
    protocol: Protocol,
    folds: usize,
    folds_run: usize,
) -> Result<ProtocolPlan, Box<dyn Error>> {
    let plan = ProtocolPlan {
        protocol,
        fold_of_window: match protocol {
            Protocol::Fixed => None,
            Protocol::Folds(unit) => Some(data.pool.assign_folds(unit, folds, args.fold_seed)?),
        },
        folds,
        folds_run,
    };
    for k in 0..plan.runs() {
        fold_data(args, data, &plan, k)?;
    }
    Ok(plan)
}

/// Fold `k` of `plan`, thinned as asked, with its name (`fold-K`, or `fixed`). Cut when its
/// turn comes: holding every fold at once would keep as many copies of the pool.
fn fold_data(
    args: &CvArgs,
    data: &PublishedData,
    plan: &ProtocolPlan,
    k: usize,
) -> Result<(String, LoadedDataset), Box<dyn Error>> {
    let info = &data.pool.info;
    let (name, mut fold) = match &plan.fold_of_window {
        None => (
            "fixed".to_owned(),
            data.fixed
                .clone()
                .expect("the fixed split is PUTany's, read with it"),
        ),
        Some(fold_of_window) => (
            format!("fold-{k}"),
            LoadedDataset::from_dataset(data.pool.fold(fold_of_window, k, plan.folds)),
        ),
    };
    let dataset = &mut fold.dataset;
    if args.train_every > 1 {
        let thin = |n: usize| (0..n).step_by(args.train_every).collect::<Vec<_>>();
        dataset.train = dataset.train.select(&thin(dataset.train.len()));
        dataset.validation = dataset.validation.select(&thin(dataset.validation.len()));
    }
    let missing: Vec<&str> = dataset
        .train
        .class_counts(info.class_count())
        .iter()
        .zip(&info.class_names)
        .filter(|(n, _)| **n == 0)
        .map(|(_, c)| c.as_str())
        .collect();
    if !missing.is_empty() || dataset.validation.is_empty() || dataset.test.is_empty() {
        let why = match plan.protocol {
            Protocol::Fixed => "the data set's own split lacks them".to_owned(),
            Protocol::Folds(_) => format!("too few recordings for {} folds", plan.folds),
        };
        return Err(format!(
            "{} {name}: {} test and {} validation windows, no training windows of {missing:?}: {why}",
            plan.protocol.name(),
            dataset.test.len(),
            dataset.validation.len(),
        )
        .into());
    }
    Ok((name, fold))
}

/// A fold's result, or the error that ended it.
type FoldOutcome = Result<FoldResult, String>;
/// A protocol's fold results, or the first error of one of its folds.
type ProtocolOutcome = Result<Vec<FoldResult>, String>;

/// Every fold of every plan, `args.jobs` at a time, each job on its own thread and rayon pool
/// (the cores shared out between the jobs). Per plan, its folds' results in fold order, or the
/// first error of one of its folds; a plan with a failed fold starts no more folds, and the
/// folds already training finish and leave their results for `--resume`.
fn run_folds(
    args: &CvArgs,
    data: &PublishedData,
    plans: &[ProtocolPlan],
) -> Result<Vec<ProtocolOutcome>, Box<dyn Error>> {
    let work: Vec<(usize, usize)> = plans
        .iter()
        .enumerate()
        .flat_map(|(p, plan)| (0..plan.runs()).map(move |k| (p, k)))
        .collect();
    let jobs = args.jobs.clamp(1, work.len().max(1));
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let pools = (0..jobs)
        .map(|_| {
            rayon::ThreadPoolBuilder::new()
                .num_threads((cores / jobs).max(1))
                .build()
        })
        .collect::<Result<Vec<_>, _>>()?;
    let next = AtomicUsize::new(0);
    let outcomes: Mutex<Vec<Vec<Option<FoldOutcome>>>> =
        Mutex::new(plans.iter().map(|plan| vec![None; plan.runs()]).collect());
    let clock = Mutex::new(FoldClock {
        trained_seconds: Vec::new(),
        left: work.len(),
        jobs,
    });
    std::thread::scope(|s| {
        for pool in &pools {
            s.spawn(|| {
                while let Some(&(p, k)) = work.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let plan = &plans[p];
                    let failed_before = outcomes.lock().unwrap_or_else(PoisonError::into_inner)[p]
                        .iter()
                        .any(|o| matches!(o, Some(Err(_))));
                    if failed_before {
                        clock
                            .lock()
                            .unwrap_or_else(PoisonError::into_inner)
                            .finished(FoldEnd::NotRun);
                        continue;
                    }
                    let started = Instant::now();
                    // On the pool's thread: every rayon operation of the fold stays in its pool.
                    let outcome =
                        pool.install(|| run_fold(args, data, plan, k, jobs > 1).map_err(|e| e.to_string()));
                    let end = match &outcome {
                        Ok((_, true)) => FoldEnd::Trained(started.elapsed().as_secs_f64()),
                        Ok((_, false)) => FoldEnd::ReadBack,
                        Err(e) => {
                            eprintln!("\n{} fold {k}: {e}", plan.protocol.name());
                            FoldEnd::Failed
                        }
                    };
                    let line = clock.lock().unwrap_or_else(PoisonError::into_inner).finished(end);
                    println!("{} fold {k}: {line}", plan.protocol.name());
                    outcomes.lock().unwrap_or_else(PoisonError::into_inner)[p][k] =
                        Some(outcome.map(|(result, _)| result));
                }
            });
        }
    });
    Ok(outcomes
        .into_inner()
        .unwrap_or_else(PoisonError::into_inner)
        .into_iter()
        .map(|folds| {
            folds
                .into_iter()
                .map(|o| o.unwrap_or_else(|| Err("not run".to_owned())))
                .collect::<Result<Vec<_>, _>>()
        })
        .collect())
}

/// How a fold's turn ended.
#[derive(Debug, Clone, Copy, PartialEq)]
enum FoldEnd {
    /// Trained here, in this many seconds.
    Trained(f64),
    /// Finished by an earlier run and read back.
    ReadBack,
    Failed,
    /// Not started: another fold of its protocol had failed.
    NotRun,
}

/// The time left of a cross-validation, from the folds trained so far.
struct FoldClock {
    trained_seconds: Vec<f64>,
    /// Folds whose turn has not come.
    left: usize,
    jobs: usize,
}

impl FoldClock {
    /// One more fold's turn is over; the line that says how, and how long the rest should
    /// take (only trained folds tell how long a fold takes).
    fn finished(&mut self, end: FoldEnd) -> String {
        self.left = self.left.saturating_sub(1);
        let done = match end {
            FoldEnd::Trained(s) => {
                self.trained_seconds.push(s);
                format!("done in {s:.0} s")
            }
            FoldEnd::ReadBack => "read back".to_owned(),
            FoldEnd::Failed => "failed".to_owned(),
            FoldEnd::NotRun => "not run".to_owned(),
        };
        if self.trained_seconds.is_empty() || self.left == 0 {
            return format!("{done}; {} fold(s) left", self.left);
        }
        let mean = self.trained_seconds.iter().sum::<f64>() / self.trained_seconds.len() as f64;
        // The folds left run `jobs` at a time.
        let rounds = self.left.div_ceil(self.jobs);
        format!(
            "{done}; {} fold(s) left, about {:.0} min",
            self.left,
            mean * rounds as f64 / 60.0
        )
    }
}

/// Fold `k` of `plan`: read back when an earlier run finished it (with `--resume`), else
/// trained (continuing from its checkpoint) and tested; its result, and whether it was trained.
/// `labelled`: folds train side by side, so every line says which fold it is about.
fn run_fold(
    args: &CvArgs,
    data: &PublishedData,
    plan: &ProtocolPlan,
    k: usize,
    labelled: bool,
) -> Result<(FoldResult, bool), Box<dyn Error>> {
    let info = &data.pool.info;
    let protocol = plan.protocol.name();
    let (name, fold) = fold_data(args, data, plan, k)?;
    let dataset = &fold.dataset;
    let (train_windows, validation_windows, test_windows) =
        (dataset.train.len(), dataset.validation.len(), dataset.test.len());
    let test_recordings = distinct(&dataset.test.groups);
    println!(
        "\n{protocol} {name}: {train_windows} training, {validation_windows} validation, \
         {test_windows} test windows ({test_recordings} recordings)",
    );
    let model_file = args
        .out
        .join(protocol)
        .join(format!("{name}.{}", args.spec.file_extension()));
    let result_file = model_file.with_extension("result.json");
    let spec = format!("{:?}, train every {}", args.spec, args.train_every);
    let counts = [train_windows, validation_windows, test_windows];
    if args.resume
        && let Some(done) = finished_fold(&result_file, &spec, counts)?
    {
        println!(
            "{protocol} {name}: finished in an earlier run, read back from {}",
            result_file.display()
        );
        return Ok((done.result, false));
    }
    let checkpoint_dir = model_file.with_extension("checkpoint");
    let train_args = TrainArgs {
        spec: args.spec.clone(),
        data: format!("{} {name} ({protocol})", info.name),
        out: model_file.clone(),
        resume: args.resume && checkpoint_dir.join("state.json").is_file(),
        checkpoint_dir: Some(checkpoint_dir.clone()),
        command_line: args.command_line.clone(),
        progress_label: labelled.then(|| format!("{protocol} {name}")),
    };
    let fitted = fit_and_test(&train_args, &fold)?;
    if !fitted.history.is_empty() {
        learning_curve(
            &model_file.with_extension("curve.png"),
            &format!("{protocol} {name}"),
            &fitted.history,
        )?;
    }
    let result = FoldResult {
        fold: k,
        train_windows,
        validation_windows,
        test_windows,
        test_recordings,
        model_file,
        test: ClassificationReport::new(&info.class_names, &fitted.test),
    };
    let record = FinishedFold {
        spec,
        result: result.clone(),
    };
    write_atomically(&result_file, &serde_json::to_string_pretty(&record)?)?;
    // From now on the result is what a later run reads back: the checkpoint only served to
    // resume the training, and left behind it would be committed with the fold.
    match std::fs::remove_dir_all(&checkpoint_dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(format!("cannot remove {}: {e}", checkpoint_dir.display()).into());
        }
        _ => {}
    }
    Ok((result, true))
}

/// A protocol's folds pooled: one confusion matrix of every fold's test predictions, and the
/// folds' spread.
fn protocol_result(
    plan: &ProtocolPlan,
    info: &DatasetInfo,
    per_fold: Vec<FoldResult>,
) -> Result<ProtocolResult, Box<dyn Error>> {
    let mut pooled = ConfusionMatrix::new(info.class_count());
    for fold in &per_fold {
        pooled.add(&ConfusionMatrix::from_rows(&fold.test.confusion)?);
    }
    let accuracies: Vec<f64> = per_fold.iter().filter_map(|f| f.test.accuracy).collect();
    let mean = accuracies.iter().sum::<f64>() / accuracies.len().max(1) as f64;
    let variance =
        accuracies.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>() / accuracies.len().max(1) as f64;
    let (folds, folds_run) = match plan.protocol {
        Protocol::Fixed => (1, 1),
        Protocol::Folds(_) => (plan.folds, plan.folds_run),
    };
    Ok(ProtocolResult {
        protocol: plan.protocol.name(),
        folds,
        folds_run,
        pooled: ClassificationReport::new(&info.class_names, &pooled),
        fold_accuracy_mean: mean,
        fold_accuracy_std: variance.sqrt(),
        per_fold,
    })
}

/// A finished fold's result as written beside its model, with what it was trained with.
#[derive(Debug, Serialize, Deserialize)]
struct FinishedFold {
    /// The model arguments and thinning, to refuse a result of another run.
    spec: String,
    result: FoldResult,
}

/// The result a previous run left at `path`, if any; refused when it was trained with other
/// arguments or on other windows than `counts` (train, validation, test), or when its model
/// file is gone.
fn finished_fold(
    path: &Path,
    spec: &str,
    counts: [usize; 3],
) -> Result<Option<FinishedFold>, Box<dyn Error>> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display()).into()),
    };
    let done: FinishedFold = serde_json::from_str(&text)
        .map_err(|e| format!("{}: {e} (expected the result of a finished fold)", path.display()))?;
    let r = &done.result;
    let stored = [r.train_windows, r.validation_windows, r.test_windows];
    if done.spec != spec || stored != counts {
        return Err(format!(
            "{}: written by another run ({}; windows {stored:?}), this one is {spec}; windows {counts:?}: \
             remove it, or run into another --out",
            path.display(),
            done.spec
        )
        .into());
    }
    if !r.model_file.is_file() {
        return Ok(None);
    }
    Ok(Some(done))
}

/// A network fold's learning curve: training loss and validation accuracy per epoch.
fn learning_curve(path: &Path, title: &str, history: &[EpochRecord]) -> Result<(), Box<dyn Error>> {
    let epochs = |value: fn(&EpochRecord) -> f64| -> Vec<(f64, f64)> {
        history.iter().map(|e| (e.epoch as f64, value(e))).collect()
    };
    let highest_loss = history.iter().map(|e| e.train_loss).fold(0.0, f64::max);
    let charts = [
        LineChart {
            title: "training loss".into(),
            x_label: "epoch".into(),
            y_label: "cross-entropy".into(),
            y_range: 0.0..(highest_loss * 1.1).max(1e-3),
            series: vec![Series {
                name: "train".into(),
                points: epochs(|e| e.train_loss),
            }],
        },
        LineChart {
            title: "validation".into(),
            x_label: "epoch".into(),
            y_label: "%".into(),
            y_range: 0.0..100.0,
            series: vec![
                Series {
                    name: "Acc".into(),
                    points: epochs(|e| 100.0 * e.validation_accuracy),
                },
                Series {
                    name: "Acc_min".into(),
                    points: epochs(|e| 100.0 * e.validation_acc_min),
                },
            ],
        },
    ];
    line_charts(path, title, &charts)?;
    Ok(())
}

/// How many distinct values `groups` holds.
fn distinct(groups: &[u32]) -> usize {
    let mut groups = groups.to_vec();
    groups.sort_unstable();
    groups.dedup();
    groups.len()
}

/// The command-line spelling of an option's value (`minirocket`, `borealtc`).
fn value_name(value: &impl clap::ValueEnum) -> String {
    value
        .to_possible_value()
        .map_or_else(String::new, |p| p.get_name().to_owned())
}

/// Writes through a temporary file and a rename, so a reader never sees half a report.
fn write_atomically(path: &Path, text: &str) -> Result<(), Box<dyn Error>> {
    let partial = path.with_extension("partial");
    std::fs::write(&partial, text)?;
    std::fs::rename(&partial, path)?;
    Ok(())
}

fn percent(value: Option<f64>) -> String {
    value.map_or("-".into(), |v| format!("{:.2}", 100.0 * v))
}

fn report_markdown(report: &CvReport<'_>, spec: &ModelArgs) -> String {
    let model = match spec.classical_spec() {
        Some(_) => value_name(&spec.kind),
        None => format!(
            "{} {}{}",
            value_name(&spec.kind),
            value_name(&spec.variant),
            if spec.no_mal { " without the MAL" } else { "" }
        ),
    };
    let mut md = format!(
        "# Cross-validation: {model} on {}\n\n`{}`\n\n{} windows from {} recordings; {}.\n\n",
        value_name(&report.dataset),
        report.command,
        report.windows,
        report.recordings,
        if report.train_every > 1 {
            format!(
                "one training and validation window in {} kept, every test window scored",
                report.train_every
            )
        } else {
            "every window used".to_owned()
        }
    );
    let mut rows = Vec::new();
    for p in &report.protocols {
        rows.push(vec![
            format!(
                "ours, {}{}",
                p.protocol,
                if p.folds_run < p.folds {
                    format!(" (first {} of {} folds)", p.folds_run, p.folds)
                } else if p.folds > 1 {
                    format!(" ({} folds)", p.folds)
                } else {
                    String::new()
                }
            ),
            percent(p.pooled.accuracy),
            p.pooled.acc_min_cell(2),
            format!(
                "{:.2} +- {:.2}",
                100.0 * p.fold_accuracy_mean,
                100.0 * p.fold_accuracy_std
            ),
        ]);
    }
    for r in report.published {
        rows.push(vec![
            format!("published: {}", r.model),
            format!("{:.2}", r.accuracy_percent),
            format!("{:.2} ({})", r.lowest_recall_percent, r.lowest_recall_class),
            "-".into(),
        ]);
    }
    md.push_str(&markdown_table(
        &["", "Acc %", "lowest recall % (class)", "fold Acc % (mean +- std)"],
        &rows,
    ));
    md.push_str(&format!("\n{}.\n", report.published_note));
    for f in &report.failed {
        md.push_str(&format!("\n**{} could not run**: {}.\n", f.protocol, f.reason));
    }
    for p in &report.protocols {
        md.push_str(&format!("\n## {}, pooled over its folds\n\n", p.protocol));
        md.push_str(&p.pooled.to_markdown());
        let fold_rows: Vec<Vec<String>> = p
            .per_fold
            .iter()
            .map(|f| {
                vec![
                    f.fold.to_string(),
                    f.train_windows.to_string(),
                    f.validation_windows.to_string(),
                    f.test_windows.to_string(),
                    f.test_recordings.to_string(),
                    percent(f.test.accuracy),
                    f.test.acc_min_cell(2),
                ]
            })
            .collect();
        md.push_str("\nPer fold:\n\n");
        md.push_str(&markdown_table(
            &[
                "fold",
                "train",
                "validation",
                "test",
                "test recordings",
                "Acc %",
                "Acc_min % (class)",
            ],
            &fold_rows,
        ));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_left_counts_trained_folds_only_and_the_jobs_running_them() {
        let mut clock = FoldClock {
            trained_seconds: Vec::new(),
            left: 5,
            jobs: 2,
        };
        // A fold read back took no training time: nothing to estimate from yet.
        assert_eq!(clock.finished(FoldEnd::ReadBack), "read back; 4 fold(s) left");
        // 3 folds left, 2 at a time: two rounds of 10 minutes.
        assert_eq!(
            clock.finished(FoldEnd::Trained(600.0)),
            "done in 600 s; 3 fold(s) left, about 20 min"
        );
        // A failed fold says so and does not count as a fold's duration.
        assert_eq!(
            clock.finished(FoldEnd::Failed),
            "failed; 2 fold(s) left, about 10 min"
        );
        clock.finished(FoldEnd::NotRun);
        assert_eq!(
            clock.finished(FoldEnd::Trained(900.0)),
            "done in 900 s; 0 fold(s) left"
        );
    }

    #[test]
    fn a_learning_curve_is_drawn_as_a_png() {
        let history: Vec<EpochRecord> = (0..4)
            .map(|epoch| EpochRecord {
                epoch,
                train_loss: 2.0 / (epoch + 1) as f64,
                validation_accuracy: 0.2 * epoch as f64,
                validation_acc_min: 0.1 * epoch as f64,
                learning_rate: 1e-3,
                seconds: 1.0,
            })
            .collect();
        let path = std::env::temp_dir().join(format!("terrain-curve-{}.png", std::process::id()));
        learning_curve(&path, "fold-0", &history).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_file(&path).unwrap();
    }
}
