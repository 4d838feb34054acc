//! A run's settings: a TOML file, command-line overrides on top ([`RunArgs`]), and the
//! argument lists of the three processes they turn into.

use std::path::{Path, PathBuf};

use clap::ArgMatches;

use publisher::options::ReplayOptions;
use serde::{Deserialize, Serialize};

/// Who writes the run's readings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PublisherKind {
    /// The run's own publisher process, replaying its source.
    #[default]
    Replay,
    /// A writer outside the run (a sensor driver, a Python program: docs/interface.md): the
    /// launcher starts the classifier and the recorder and waits for it.
    External,
}

/// The `[publisher]` table: who writes the readings (`kind`), the publisher's replay options
/// (declared once, in [`ReplayOptions`]) and any other publisher arguments.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PublisherConfig {
    pub kind: PublisherKind,
    #[serde(flatten)]
    pub replay: ReplayOptions,
    /// More arguments, passed as they are.
    pub args: Vec<String>,
}

// By hand: serde's `flatten` would pass an unknown key (a typo) silently; here `args` is taken
// out and the rest must be replay options, each known.
impl<'de> Deserialize<'de> for PublisherConfig {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut table = toml::Table::deserialize(deserializer)?;
        let args = match table.remove("args") {
            Some(value) => Vec::<String>::deserialize(value).map_err(D::Error::custom)?,
            None => Vec::new(),
        };
        let kind = match table.remove("kind") {
            Some(value) => PublisherKind::deserialize(value).map_err(D::Error::custom)?,
            None => PublisherKind::default(),
        };
        let replay = ReplayOptions::deserialize(toml::Value::Table(table)).map_err(D::Error::custom)?;
        Ok(Self { kind, replay, args })
    }
}

/// The `[classifier]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassifierConfig {
    pub model: PathBuf,
    /// `auto`, `native` or `tract`.
    pub engine: terrain_inference::EngineChoice,
    pub spin: bool,
    /// Outside readers of the lossless `terrain/predictions` the classifier waits for besides
    /// the recorder: a reader the run must not go without. One that stalls stops the run,
    /// named; other outside readers take `terrain/predictions/live`, which never holds the
    /// classifier up.
    pub prediction_readers: usize,
    pub args: Vec<String>,
}

impl Default for ClassifierConfig {
    fn default() -> Self {
        Self {
            model: PathBuf::from("models/haptr2-light.onnx"),
            engine: terrain_inference::EngineChoice::Auto,
            spin: false,
            prediction_readers: 0,
            args: Vec::new(),
        }
    }
}

/// The `[recorder]` table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderConfig {
    /// Every sensor reading into `run.mcap` too (the recorder then reads the samples as a
    /// second reader, and the publisher waits for both).
    pub record_samples: bool,
    pub args: Vec<String>,
}

/// The `[bridge]` table: with it, the run also starts `bridge forward`, which puts the
/// predictions on Zenoh for other machines (its own binary, beside the launcher).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeConfig {
    /// The robot's name in the key expressions (`terrain/<robot>/predictions`).
    pub robot: String,
    /// More `bridge forward` arguments, passed as they are (`--connect=tcp/10.0.0.2:7447`).
    pub args: Vec<String>,
    /// The readings of one tick in this many also on `terrain/<robot>/samples/<stream>`: the
    /// publisher hands them to a lossy service that the bridge reads (`--monitor-every`).
    pub samples_every: Option<u64>,
    /// Mutual TLS: the fleet's CA certificate, the robot's certificate (its common name the
    /// robot's name) and its key, all PEM (`--tls-ca`, `--tls-cert`, `--tls-key`).
    pub tls_ca: Option<PathBuf>,
    pub tls_cert: Option<PathBuf>,
    pub tls_key: Option<PathBuf>,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            robot: "robot".into(),
            args: Vec::new(),
            samples_every: None,
            tls_ca: None,
            tls_cert: None,
            tls_key: None,
        }
    }
}

/// A whole run, as in a TOML file (every key optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Report directory.
    pub out: PathBuf,
    /// iceoryx2 prefix; a fresh one per run when absent.
    pub prefix: Option<String>,
    /// Seconds a process may take to become ready.
    pub ready_timeout: f64,
    pub publisher: PublisherConfig,
    pub classifier: ClassifierConfig,
    pub recorder: RecorderConfig,
    /// Absent: no bridge.
    pub bridge: Option<BridgeConfig>,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            out: PathBuf::from("runs/latest"),
            prefix: None,
            ready_timeout: 60.0,
            publisher: PublisherConfig::default(),
            classifier: ClassifierConfig::default(),
            recorder: RecorderConfig::default(),
            bridge: None,
        }
    }
}

impl PipelineConfig {
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let text =
            common::input_file::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// What `pipeline demo` runs: a tour of the eight terrains in real time, 2.5 s of the first
    /// held-out walk on each (walks the shipped model never saw), 20 s in all.
    pub fn demo() -> Self {
        let mut config = Self {
            out: PathBuf::from("runs/demo"),
            ..Self::default()
        };
        config.publisher.replay.walks_per_terrain = Some(1);
        config.publisher.replay.walk_seconds = Some(2.5);
        config
    }

    /// The argument lists of publisher, classifier and recorder.
    pub fn commands(&self) -> ProcessArgs {
        let mut publisher = self.publisher.replay.to_args();
        if let Some(every) = self.bridge.as_ref().and_then(|b| b.samples_every) {
            publisher.push(format!("--monitor-every={every}"));
        }
        publisher.extend(self.publisher.args.iter().cloned());

        let model = self.classifier.model.display().to_string();
        let mut classifier = vec!["--model".to_owned(), model.clone()];
        if self.classifier.engine != terrain_inference::EngineChoice::Auto {
            classifier.extend(["--engine".to_owned(), self.classifier.engine.to_string()]);
        }
        if self.classifier.spin {
            classifier.push("--spin".to_owned());
        }
        if self.classifier.prediction_readers > 0 {
            // The recorder, and the declared readers.
            classifier.push(format!("--readers={}", 1 + self.classifier.prediction_readers));
        }
        classifier.extend(self.classifier.args.iter().cloned());

        let mut recorder = vec![
            "--model".to_owned(),
            model,
            "--out".to_owned(),
            self.out.display().to_string(),
        ];
        if self.recorder.record_samples {
            recorder.push("--record-samples".to_owned());
            publisher.push("--readers=2".to_owned());
        }
        recorder.extend(self.recorder.args.iter().cloned());
        let bridge = self.bridge.as_ref().map(|b| {
            let mut args = vec![
                "forward".to_owned(),
                format!("--robot={}", b.robot),
                format!("--model={}", self.classifier.model.display()),
            ];
            for (option, path) in [
                ("tls-ca", &b.tls_ca),
                ("tls-cert", &b.tls_cert),
                ("tls-key", &b.tls_key),
            ] {
                if let Some(path) = path {
                    args.push(format!("--{option}={}", path.display()));
                }
            }
            args.extend(b.args.iter().cloned());
            args
        });
        ProcessArgs {
            publisher: (self.publisher.kind == PublisherKind::Replay).then_some(publisher),
            classifier,
            recorder,
            bridge,
        }
    }
}

/// Overrides on top of the TOML file (or the defaults).
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// A TOML file with `out`, `prefix`, and `[publisher]`, `[classifier]`, `[recorder]` tables.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The classifier's engine: auto, native or tract.
    #[arg(long)]
    pub engine: Option<terrain_inference::EngineChoice>,
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub prefix: Option<String>,
    /// The classifier polls instead of sleeping.
    #[arg(long)]
    pub spin: bool,
    /// Who writes the readings: the run's own publisher (replay), or a writer outside the run
    /// (external) that the launcher waits for (the file's `[publisher] kind`).
    #[arg(long, value_name = "KIND")]
    pub publisher: Option<PublisherKind>,
    /// The recorder writes every sensor reading into run.mcap too.
    #[arg(long)]
    pub record_samples: bool,
    /// Outside readers of terrain/predictions the classifier waits for besides the recorder
    /// (the file's `[classifier] prediction_readers`); one that stalls stops the run, named.
    #[arg(long, value_name = "N")]
    pub prediction_readers: Option<usize>,
    /// Also start the Zenoh bridge, under this robot name (the file's `[bridge]` arguments stay).
    #[arg(long, value_name = "ROBOT")]
    pub bridge: Option<String>,
    /// The publisher's options; each one given here replaces the file's.
    #[command(flatten)]
    pub replay: ReplayOptions,
}

impl RunArgs {
    /// The run: `base` or the `--config` file, with what `matches` (this subcommand's) says
    /// was given on the command line on top.
    pub fn into_config(self, base: PipelineConfig, matches: &ArgMatches) -> Result<PipelineConfig, String> {
        let mut config = match &self.config {
            Some(path) => PipelineConfig::from_file(path)?,
            None => base,
        };
        if let Some(model) = self.model {
            config.classifier.model = model;
        }
        if let Some(engine) = self.engine {
            config.classifier.engine = engine;
        }
        if let Some(out) = self.out {
            config.out = out;
        }
        config.prefix = self.prefix.or(config.prefix);
        config.classifier.spin |= self.spin;
        if let Some(kind) = self.publisher {
            config.publisher.kind = kind;
        }
        config.recorder.record_samples |= self.record_samples;
        if let Some(readers) = self.prediction_readers {
            config.classifier.prediction_readers = readers;
        }
        if let Some(robot) = self.bridge {
            config.bridge.get_or_insert_with(BridgeConfig::default).robot = robot;
        }
        config.publisher.replay = config.publisher.replay.overridden_by(&self.replay, matches)?;
        config.publisher.replay.validate()?;
        if !config.classifier.model.is_file() {
            return Err(format!(
                "model {}: no such file (run from the repository root, or give --model)",
                config.classifier.model.display()
            ));
        }
        Ok(config)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct ProcessArgs {
    /// `None` with an external publisher.
    pub publisher: Option<Vec<String>>,
    pub classifier: Vec<String>,
    pub recorder: Vec<String>,
    /// `bridge` arguments, when the run has a bridge.
    pub bridge: Option<Vec<String>>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_partial_file_keeps_the_defaults_and_unknown_keys_are_refused() {
        let config: PipelineConfig = toml::from_str(
            "out = \"runs/x\"\n[publisher]\nmax = true\nbias = [\"force=0.5\"]\n[classifier]\nmodel = \"m.onnx\"\nengine = \"tract\"\n",
        )
        .unwrap();
        assert_eq!(config.out, PathBuf::from("runs/x"));
        let args = config.commands();
        // Only what differs from the publisher's defaults (the test split among them).
        assert_eq!(args.publisher.unwrap(), ["--bias=force=0.5", "--max"]);
        assert_eq!(args.classifier, ["--model", "m.onnx", "--engine", "tract"]);
        assert_eq!(args.recorder, ["--model", "m.onnx", "--out", "runs/x"]);
        let err = toml::from_str::<PipelineConfig>("[publisher]\nsped = 2.0\n").unwrap_err();
        assert!(err.to_string().contains("sped"), "{err}");
    }

    #[test]
    fn a_bridge_table_starts_bridge_forward_with_the_classifier_s_model() {
        let config: PipelineConfig = toml::from_str(
            "[classifier]\nmodel = \"m.onnx\"\n[bridge]\nrobot = \"anymal-1\"\nargs = [\"--connect=tls/10.0.0.2:7447\"]\ntls_ca = \"ca.pem\"\ntls_cert = \"anymal-1.pem\"\ntls_key = \"anymal-1.key\"\n",
        )
        .unwrap();
        assert_eq!(
            config.commands().bridge.unwrap(),
            [
                "forward",
                "--robot=anymal-1",
                "--model=m.onnx",
                "--tls-ca=ca.pem",
                "--tls-cert=anymal-1.pem",
                "--tls-key=anymal-1.key",
                "--connect=tls/10.0.0.2:7447"
            ]
        );
        assert_eq!(PipelineConfig::default().commands().bridge, None);
        assert!(
            !config
                .commands()
                .publisher
                .unwrap()
                .iter()
                .any(|a| a.starts_with("--monitor-every"))
        );
        let with_samples: PipelineConfig = toml::from_str("[bridge]\nsamples_every = 20\n").unwrap();
        assert!(
            with_samples
                .commands()
                .publisher
                .unwrap()
                .contains(&"--monitor-every=20".to_owned())
        );
        let err = toml::from_str::<PipelineConfig>("[bridge]\nrobto = \"x\"\n").unwrap_err();
        assert!(err.to_string().contains("robto"), "{err}");
    }

    #[test]
    fn a_command_line_option_replaces_the_file_s_and_the_rest_of_the_file_stays() {
        use clap::{Args, FromArgMatches};
        let dir = std::env::temp_dir().join(format!("pipeline-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("run.toml");
        std::fs::write(
            &file,
            "out = \"runs/file\"\n[publisher]\nseed = 4\nspeed = 2.0\nnoise = [\"torque=0.1\"]\n\
             [classifier]\nmodel = \"models/haptr2-light.onnx\"\n",
        )
        .unwrap();
        let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/haptr2-light.onnx");
        let command = RunArgs::augment_args(clap::Command::new("run"));
        let matches = command.get_matches_from([
            "run",
            "--config",
            file.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "--speed",
            "8",
            "--noise",
            "force=0.2",
        ]);
        let args = RunArgs::from_arg_matches(&matches).unwrap();
        let config = args.into_config(PipelineConfig::default(), &matches).unwrap();
        assert_eq!(config.out, PathBuf::from("runs/file"));
        assert_eq!(config.classifier.model, model);
        let replay = &config.publisher.replay;
        assert_eq!((replay.seed, replay.speed), (4, 8.0));
        assert_eq!(replay.noise, vec!["force=0.2".parse().unwrap()]);
        // What the publisher process is given.
        let publisher = config.commands().publisher.unwrap();
        assert_eq!(publisher, ["--noise=force=0.2", "--seed=4", "--speed=8.0"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn declared_prediction_readers_are_waited_for_beside_the_recorder() {
        let config: PipelineConfig = toml::from_str("[classifier]\nprediction_readers = 2\n").unwrap();
        let classifier = config.commands().classifier;
        assert!(classifier.contains(&"--readers=3".to_owned()), "{classifier:?}");
        let none = PipelineConfig::default().commands().classifier;
        assert!(!none.iter().any(|a| a.starts_with("--readers")), "{none:?}");
    }

    #[test]
    fn an_external_publisher_is_not_started_and_its_kind_is_checked() {
        let config: PipelineConfig = toml::from_str("[publisher]\nkind = \"external\"\n").unwrap();
        assert_eq!(config.publisher.kind, PublisherKind::External);
        assert_eq!(config.commands().publisher, None);
        let err = toml::from_str::<PipelineConfig>("[publisher]\nkind = \"outside\"\n").unwrap_err();
        assert!(err.to_string().contains("outside"), "{err}");
    }

    #[test]
    fn the_example_file_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("example.toml");
        let config = PipelineConfig::from_file(&path).unwrap();
        assert_eq!(config.publisher.replay.duration, Some(30.0));
        assert_eq!(config.out, PathBuf::from("runs/example"));
        // Its [bridge] table, commented out, parses once uncommented.
        let text = std::fs::read_to_string(&path).unwrap();
        let (before, bridge) = text.split_once("# [bridge]").unwrap();
        let bridge: Vec<&str> = bridge
            .lines()
            .skip(1)
            .map_while(|line| line.strip_prefix("# "))
            .collect();
        let with_bridge = format!("{before}[bridge]\n{}\n", bridge.join("\n"));
        let config: PipelineConfig = toml::from_str(&with_bridge).unwrap();
        let args = config.commands().bridge.unwrap();
        assert!(
            args.contains(&"--tls-ca=/etc/terrain/fleet-ca.pem".to_owned()),
            "{args:?}"
        );
        assert!(
            args.contains(&"--connect=tls/192.168.1.10:7447".to_owned()),
            "{args:?}"
        );
    }
}
