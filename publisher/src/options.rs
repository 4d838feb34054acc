//! What the publisher replays and how: its options declared once, for its own command line,
//! the launcher's (`pipeline run` flattens them), and the `[publisher]` table of a run's TOML
//! file (the same names, snake_case).
//!
//! The defaults are clap's: [`ReplayOptions::default`] is an empty command line parsed. A run
//! merges a file and a command line with [`ReplayOptions::overridden_by`] (an option given on
//! the command line replaces the file's value, a list included), and the launcher hands the
//! result to the publisher process as arguments ([`ReplayOptions::to_args`]).
//!
//! ```
//! use clap::{Args, FromArgMatches};
//! use publisher::options::ReplayOptions;
//!
//! let file: ReplayOptions = toml::from_str("speed = 4.0\nbias = [\"force=0.5\"]").unwrap();
//! let command = ReplayOptions::augment_args(clap::Command::new("run"));
//! let matches = command.get_matches_from(["run", "--max", "--seed", "3"]);
//! let given = ReplayOptions::from_arg_matches(&matches).unwrap();
//! let merged = file.overridden_by(&given, &matches).unwrap();
//! // The command line's --seed and --max, the file's bias (and speed, unused with --max).
//! assert_eq!((merged.seed, merged.max, merged.bias.len()), (3, true, 1));
//! ```

use std::ops::RangeInclusive;
use std::path::PathBuf;

use clap::parser::ValueSource;
use clap::{ArgMatches, Args, CommandFactory, Parser};
use common::dataset::Split;
use serde::{Deserialize, Serialize};

use crate::perturbation::PerturbationSpec;
use crate::source::MAX_ROBOTS;

/// Which walks (synthetic) or windows (data set) to replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitChoice {
    Train,
    Validation,
    /// Walks and windows no model was trained or chosen on.
    Test,
    /// Every walk of the synthetic stream (a data set directory replays one split).
    All,
}

impl SplitChoice {
    /// The one split asked for; `None` for every walk.
    pub fn split(self) -> Option<Split> {
        match self {
            SplitChoice::Train => Some(Split::Train),
            SplitChoice::Validation => Some(Split::Validation),
            SplitChoice::Test => Some(Split::Test),
            SplitChoice::All => None,
        }
    }
}

/// The source, what of it to replay, its pacing and its perturbations.
#[derive(Debug, Clone, PartialEq, Args, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayOptions {
    /// A data set directory written by `terrain synth` (its windows are stitched into streams
    /// with swing gaps); the built-in synthetic stream when absent.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// A PUTany pickle: its windows stitched into streams with swing gaps, as --data.
    #[arg(long)]
    pub putany: Option<PathBuf>,
    /// A BorealTC directory: its runs replayed as IMU + wheel streams, one per run.
    #[arg(long)]
    pub borealtc: Option<PathBuf>,
    /// A QCAT directory: its trials replayed as recorded (forces + IMU), one stream per trial,
    /// for the classifier's contact segmenter to find the steps in.
    #[arg(long)]
    pub qcat: Option<PathBuf>,
    /// An MCAP file the recorder wrote with --record-samples: its readings replayed.
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// --mcap: replay a file that stops being MCAP part-way (a recorder killed mid-chunk, or
    /// damage) up to where it stops; its streams end as cut short and the report is incomplete.
    #[arg(long)]
    pub allow_truncated: bool,
    /// A live F/T sensor speaking ATI's Net F/T RDT protocol over UDP at HOST or HOST:PORT (port
    /// 49152 when absent): one stream of Fx, Fy, Fz in N, Tx, Ty, Tz in N·m, at the sensor's pace.
    #[arg(long, value_name = "HOST[:PORT]")]
    pub netft: Option<String>,
    /// Net F/T: the sensor's counts per N (its calibration, on its web page).
    #[arg(long, default_value_t = 1_000_000.0)]
    pub netft_counts_per_force: f64,
    /// Net F/T: the sensor's counts per N·m.
    #[arg(long, default_value_t = 1_000_000.0)]
    pub netft_counts_per_torque: f64,
    /// Net F/T: the rate the sensor is set to stream at, in Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub netft_rate: f64,
    /// Net F/T: seconds without a reading after which the sensor has stopped and the stream
    /// ends.
    #[arg(long, default_value_t = 1.0)]
    pub netft_silence: f64,
    /// The recordings to replay, by name: BorealTC runs (SNOW/03,ICE/10) or QCAT trials as
    /// TERRAIN_SPEED/TRIAL (2_1/0,5_1/0).
    #[arg(long, value_delimiter = ',')]
    pub runs: Vec<String>,
    /// BorealTC: replay the test runs of this fold of `terrain cv`'s recording-disjoint protocol.
    #[arg(long)]
    pub fold: Option<usize>,
    /// BorealTC: the folds of that protocol.
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Seed of the synthetic stream.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The walks (synthetic) or windows (data set, PUTany) to replay; BorealTC runs are chosen
    /// by --runs or --fold, QCAT trials by --runs instead.
    #[arg(long, value_enum, default_value_t = SplitChoice::Test)]
    pub split: SplitChoice,
    /// Stop after this many seconds of stream time.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Synthetic: replay the selected walks again and again, the sensor noise fresh on each
    /// lap, until --duration (a soak longer than the test split's 300 s).
    #[arg(long = "loop")]
    pub r#loop: bool,
    /// Synthetic: at most this many walks per terrain.
    #[arg(long)]
    pub walks_per_terrain: Option<usize>,
    /// Synthetic: cut each walk to at most this many seconds (a quick tour of the terrains).
    #[arg(long)]
    pub walk_seconds: Option<f64>,
    /// Synthetic: robots walking at once, each on the campaign of the next seed, four
    /// streams each (a load test of up to 64 streams).
    #[arg(long, default_value_t = 1)]
    pub robots: usize,
    /// Synthetic: each foot's sample rate in Hz (default the campaign's 400).
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Replay speed relative to real time.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// As fast as the readers take it, without losing a reading (--speed is then unused).
    #[arg(long)]
    pub max: bool,
    /// Add a constant bias to a modality, in training standard deviations (repeatable).
    #[arg(long, value_name = "MODALITY=VALUE")]
    pub bias: Vec<PerturbationSpec>,
    /// Add a load to a modality while the foot is truly in stance, in training standard
    /// deviations (repeatable): the paper's payload, which a sensor offset (`--bias`) is not.
    #[arg(long, value_name = "MODALITY=VALUE")]
    pub load: Vec<PerturbationSpec>,
    /// Add uniform noise in [-RANGE, RANGE] training standard deviations (repeatable).
    #[arg(long, value_name = "MODALITY=RANGE")]
    pub noise: Vec<PerturbationSpec>,
    /// Streams a data set's windows are dealt to.
    #[arg(long, default_value_t = 4)]
    pub streams: usize,
    /// Swing gap between stitched windows, in samples.
    #[arg(long, default_value_t = 80)]
    pub gap: usize,
}

/// Replay speeds: from a hundredth of real time (5 s of stream in under 9 minutes) to 10,000
/// times; a slower pace would send nothing for as long as anyone waits.
const SPEEDS: RangeInclusive<f64> = 0.01..=10_000.0;
/// Sample rates of the synthetic feet (the simulator's own bounds).
const SYNTHETIC_RATES: RangeInclusive<f64> = 100.0..=8000.0;
/// Swing between stitched windows, in samples: 2,500 s at 400 Hz.
const MAX_GAP: usize = 1_000_000;

/// An empty command line, parsed: the defaults.
#[derive(Parser)]
struct Defaults {
    #[command(flatten)]
    options: ReplayOptions,
}

impl Default for ReplayOptions {
    #[expect(
        clippy::expect_used,
        reason = "every option has a default or is optional, which the tests parse"
    )]
    fn default() -> Self {
        Defaults::try_parse_from(["publisher"])
            .expect("every option has a default or is optional")
            .options
    }
}

impl ReplayOptions {
    /// Refuses options that contradict each other or are out of range, naming them. Checked
    /// here rather than by clap, because a run's options come from a file and a command line.
    pub fn validate(&self) -> Result<(), String> {
        let sources = [
            ("--data", self.data.is_some()),
            ("--putany", self.putany.is_some()),
            ("--borealtc", self.borealtc.is_some()),
            ("--qcat", self.qcat.is_some()),
            ("--mcap", self.mcap.is_some()),
            ("--netft", self.netft.is_some()),
        ];
        let given: Vec<&str> = sources
            .iter()
            .filter(|(_, given)| *given)
            .map(|(name, _)| *name)
            .collect();
        if given.len() > 1 {
            return Err(format!(
                "{}: expected one source, not several",
                given.join(" and ")
            ));
        }
        if self.borealtc.is_none() && self.fold.is_some() {
            return Err("--fold chooses BorealTC runs: expected --borealtc DIR".into());
        }
        if self.borealtc.is_none() && self.qcat.is_none() && !self.runs.is_empty() {
            return Err(
                "--runs chooses BorealTC runs or QCAT trials: expected --borealtc DIR or --qcat DIR".into(),
            );
        }
        if self.qcat.is_some() && self.runs.is_empty() {
            return Err("--qcat needs --runs TERRAIN_SPEED/TRIAL,...: which trials to replay".into());
        }
        if self.fold.is_some() && !self.runs.is_empty() {
            return Err("--runs and --fold: expected one way to choose the runs, not both".into());
        }
        if self.borealtc.is_some() && self.fold.is_none() && self.runs.is_empty() {
            return Err("--borealtc needs --runs NAMES or --fold K: which runs to replay".into());
        }
        for (name, given) in [
            ("--data", self.data.is_some()),
            ("--putany", self.putany.is_some()),
        ] {
            if given && self.split == SplitChoice::All {
                return Err(format!(
                    "--split all with {name}: a data set replays one split (train, validation or test)"
                ));
            }
        }
        if self.r#loop && !given.is_empty() {
            return Err(format!(
                "--loop: only the synthetic stream loops (expected no {})",
                given.join(" or ")
            ));
        }
        for (name, given_here) in [("--robots", self.robots != 1), ("--rate", self.rate.is_some())] {
            if given_here && !given.is_empty() {
                return Err(format!(
                    "{name}: only the synthetic stream has robots and a rate of its own (expected no {})",
                    given.join(" or ")
                ));
            }
        }
        if self.r#loop && self.duration.is_none() {
            return Err("--loop needs --duration SECONDS: the looped replay would never end".into());
        }
        self.check_values()
    }

    /// Refuses a number out of range, naming it. A value that is not a number (`nan` on the
    /// command line or in a file) is refused here, before a merge would turn it into a JSON
    /// null.
    fn check_values(&self) -> Result<(), String> {
        if !SPEEDS.contains(&self.speed) {
            return Err(format!(
                "--speed {}: expected a factor from {} to {} of real time (--max replays as fast as the readers take it)",
                self.speed,
                SPEEDS.start(),
                SPEEDS.end()
            ));
        }
        if !(1..=MAX_ROBOTS).contains(&self.robots) {
            return Err(format!(
                "--robots {}: expected 1 to {MAX_ROBOTS} (four streams each)",
                self.robots
            ));
        }
        if let Some(rate) = self.rate
            && !SYNTHETIC_RATES.contains(&rate)
        {
            return Err(format!(
                "--rate {rate}: expected {} to {} Hz",
                SYNTHETIC_RATES.start(),
                SYNTHETIC_RATES.end()
            ));
        }
        if self.streams == 0 {
            return Err("--streams 0: expected at least one stream".into());
        }
        if self.gap > MAX_GAP {
            return Err(format!(
                "--gap {}: expected at most {MAX_GAP} samples of swing between windows",
                self.gap
            ));
        }
        for (name, value) in [("duration", self.duration), ("walk-seconds", self.walk_seconds)] {
            if let Some(v) = value
                && !(v.is_finite() && v > 0.0)
            {
                return Err(format!("--{name} {v}: expected a positive number of seconds"));
            }
        }
        Ok(())
    }

    /// These options (a file's, or the defaults) with every one that `matches` says was given
    /// on the command line replaced by its value in `given` (parsed from those matches).
    pub fn overridden_by(&self, given: &ReplayOptions, matches: &ArgMatches) -> Result<Self, String> {
        self.check_values()?;
        given.check_values()?;
        let (mut merged, given) = (self.table(), given.table());
        for arg in Defaults::command().get_arguments() {
            let id = arg.get_id().as_str();
            if matches.value_source(id) == Some(ValueSource::CommandLine)
                && let Some(value) = given.get(id)
            {
                merged.insert(id.to_owned(), value.clone());
            }
        }
        serde_json::from_value(serde_json::Value::Object(merged)).map_err(|e| e.to_string())
    }

    /// The publisher arguments that give these options: every option that differs from its
    /// default, as `--name=value` (so that a value starting with '-' stays a value).
    pub fn to_args(&self) -> Vec<String> {
        let defaults = Self::default().table();
        let mut args = Vec::new();
        for (name, value) in self.table() {
            if defaults.get(&name) == Some(&value) {
                continue;
            }
            let flag = format!("--{}", name.replace('_', "-"));
            match value {
                serde_json::Value::Bool(true) => args.push(flag),
                serde_json::Value::Array(items) => {
                    args.extend(items.iter().map(|item| format!("{flag}={}", plain(item))))
                }
                serde_json::Value::Null | serde_json::Value::Bool(false) => {}
                other => args.push(format!("{flag}={}", plain(&other))),
            }
        }
        args
    }

    /// The options by name, as the TOML table and clap's argument ids name them.
    fn table(&self) -> serde_json::Map<String, serde_json::Value> {
        match serde_json::to_value(self) {
            Ok(serde_json::Value::Object(map)) => map,
            // Plain fields of numbers, strings, paths and lists always serialise.
            _ => unreachable!("ReplayOptions serialises as a table"),
        }
    }
}

/// A JSON scalar as the command line writes it (strings without quotes).
fn plain(value: &serde_json::Value) -> String {
    match value {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::FromArgMatches;

    fn parse(args: &[&str]) -> (ReplayOptions, ArgMatches) {
        let matches = Defaults::command()
            .try_get_matches_from(std::iter::once("publisher").chain(args.iter().copied()))
            .unwrap();
        (Defaults::from_arg_matches(&matches).unwrap().options, matches)
    }

    #[test]
    fn a_number_that_is_not_one_is_named_before_the_merge() {
        let (given, matches) = parse(&["--speed", "nan"]);
        let err = ReplayOptions::default()
            .overridden_by(&given, &matches)
            .unwrap_err();
        assert!(
            err.starts_with("--speed NaN: expected a factor from 0.01"),
            "{err}"
        );
    }

    #[test]
    fn the_command_line_replaces_what_it_gives_and_keeps_the_rest_of_the_file() {
        let file: ReplayOptions = toml::from_str(
            "seed = 7\nsplit = \"validation\"\nspeed = 4.0\nbias = [\"force=0.5\"]\nnoise = [\"torque=0.1\"]",
        )
        .unwrap();
        let (given, matches) = parse(&["--seed", "0", "--bias", "torque=1", "--walk-seconds", "2.5"]);
        let merged = file.overridden_by(&given, &matches).unwrap();
        // Given on the command line, even at its default value: the command line's.
        assert_eq!(merged.seed, 0);
        assert_eq!(merged.bias, vec!["torque=1".parse().unwrap()]);
        assert_eq!(merged.walk_seconds, Some(2.5));
        // Not given: the file's, not clap's default.
        assert_eq!(merged.split, SplitChoice::Validation);
        assert_eq!(merged.speed, 4.0);
        assert_eq!(merged.noise, vec!["torque=0.1".parse().unwrap()]);
        // Nothing given: the file as it is.
        let (none, matches) = parse(&[]);
        assert_eq!(file.overridden_by(&none, &matches).unwrap(), file);
    }

    #[test]
    fn the_arguments_parse_back_to_the_same_options() {
        let options: ReplayOptions = toml::from_str(
            "borealtc = \"data/b\"\nruns = [\"SNOW/03\", \"ICE/10\"]\nsplit = \"all\"\nduration = 0.5\nmax = true\nload = [\"force=2\"]\ngap = 10",
        )
        .unwrap();
        let args = options.to_args();
        assert!(args.contains(&"--split=all".to_owned()), "{args:?}");
        let strs: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_eq!(parse(&strs).0, options);
        assert!(ReplayOptions::default().to_args().is_empty());
        // A flag whose name is a Rust keyword: the same name in the file and on the line.
        let looped: ReplayOptions = toml::from_str("loop = true\nduration = 3600.0").unwrap();
        assert_eq!(looped.to_args(), ["--duration=3600.0", "--loop"]);
        assert_eq!(parse(&["--loop", "--duration=3600"]).0, looped);
    }

    #[test]
    fn contradictions_are_refused_by_name() {
        let options = |toml: &str| toml::from_str::<ReplayOptions>(toml).unwrap().validate();
        assert_eq!(options(""), Ok(()));
        assert_eq!(options("robots = 16\nrate = 2000.0"), Ok(()));
        for (toml, named) in [
            ("data = \"a\"\nborealtc = \"b\"", "--data and --borealtc"),
            ("runs = [\"SNOW/03\"]", "expected --borealtc DIR or --qcat DIR"),
            ("fold = 1", "--fold chooses BorealTC runs"),
            ("qcat = \"q\"", "--qcat needs --runs"),
            ("putany = \"p.pkl\"\nqcat = \"q\"", "--putany and --qcat"),
            ("putany = \"p.pkl\"\nsplit = \"all\"", "--split all with --putany"),
            ("borealtc = \"b\"\nfold = 1\nruns = [\"SNOW/03\"]", "not both"),
            ("borealtc = \"b\"", "--borealtc needs --runs NAMES or --fold K"),
            ("data = \"a\"\nsplit = \"all\"", "--split all"),
            ("speed = -1.0", "--speed -1"),
            (
                "speed = 1e-6",
                "--speed 0.000001: expected a factor from 0.01 to 10000",
            ),
            ("speed = nan", "--speed NaN: expected a factor"),
            (
                "gap = 1000000000000000",
                "--gap 1000000000000000: expected at most 1000000",
            ),
            ("streams = 0", "--streams 0"),
            ("duration = 0.0", "--duration 0"),
            ("loop = true", "--loop needs --duration"),
            (
                "loop = true\nduration = 9.0\ndata = \"a\"",
                "only the synthetic stream loops",
            ),
            ("robots = 17", "--robots 17: expected 1 to 16"),
            ("robots = 0", "--robots 0: expected 1 to 16"),
            ("rate = 50.0", "--rate 50: expected 100 to 8000 Hz"),
            ("rate = nan", "--rate NaN: expected 100 to 8000 Hz"),
            (
                "robots = 2\nmcap = \"run.mcap\"",
                "--robots: only the synthetic stream has robots and a rate",
            ),
            (
                "rate = 800.0\nborealtc = \"b\"\nfold = 1",
                "--rate: only the synthetic stream has robots and a rate",
            ),
        ] {
            let err = options(toml).unwrap_err();
            assert!(err.contains(named), "{toml}: {err}");
        }
    }

    #[test]
    fn defaults_are_clap_s_and_a_file_s_unknown_key_is_refused() {
        let defaults = ReplayOptions::default();
        assert_eq!(
            (defaults.split, defaults.speed, defaults.folds),
            (SplitChoice::Test, 1.0, 5)
        );
        assert_eq!(toml::from_str::<ReplayOptions>("").unwrap(), defaults);
        let err = toml::from_str::<ReplayOptions>("sped = 2.0").unwrap_err();
        assert!(err.to_string().contains("sped"), "{err}");
        let err = toml::from_str::<ReplayOptions>("bias = [\"force\"]").unwrap_err();
        assert!(err.to_string().contains("MODALITY=VALUE"), "{err}");
    }
}
