//! A run's settings: a TOML file, command-line overrides on top, and the argument lists of the
//! three processes they turn into.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The `[publisher]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PublisherConfig {
    /// A data set directory written by `terrain synth`; the synthetic stream when absent.
    pub data: Option<PathBuf>,
    /// A BorealTC directory, replayed run by run (with `runs` or `fold`).
    pub borealtc: Option<PathBuf>,
    /// BorealTC runs by name (`SNOW/03`).
    pub runs: Vec<String>,
    /// BorealTC: the test runs of this fold of `terrain cv`'s recording-disjoint folds.
    pub fold: Option<usize>,
    /// BorealTC: how many folds that protocol has (the publisher's default 5 when absent).
    pub folds: Option<usize>,
    pub seed: u64,
    /// train, validation or test.
    pub split: Option<String>,
    /// Seconds of stream time to replay.
    pub duration: Option<f64>,
    /// Synthetic: at most this many walks per terrain.
    pub walks_per_terrain: Option<usize>,
    /// Synthetic: each walk cut to at most this many seconds.
    pub walk_seconds: Option<f64>,
    pub speed: f64,
    pub max: bool,
    /// `MODALITY=VALUE` biases, in training standard deviations.
    pub bias: Vec<String>,
    /// `MODALITY=VALUE` loads while the foot is in stance, in training standard deviations.
    pub load: Vec<String>,
    /// `MODALITY=RANGE` uniform noise, in training standard deviations.
    pub noise: Vec<String>,
    /// More arguments, passed as they are.
    pub args: Vec<String>,
}

impl Default for PublisherConfig {
    fn default() -> Self {
        Self {
            data: None,
            borealtc: None,
            runs: Vec::new(),
            fold: None,
            folds: None,
            seed: 0,
            split: Some("test".into()),
            duration: None,
            walks_per_terrain: None,
            walk_seconds: None,
            speed: 1.0,
            max: false,
            bias: Vec::new(),
            load: Vec::new(),
            noise: Vec::new(),
            args: Vec::new(),
        }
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
    pub args: Vec<String>,
}

impl Default for ClassifierConfig {
    fn default() -> Self {
        Self {
            model: PathBuf::from("models/haptr2-light.onnx"),
            engine: terrain_inference::EngineChoice::Auto,
            spin: false,
            args: Vec::new(),
        }
    }
}

/// The `[recorder]` table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderConfig {
    pub args: Vec<String>,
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
        }
    }
}

impl PipelineConfig {
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// What `pipeline demo` runs: a tour of the eight terrains in real time, 2.5 s of the first
    /// held-out walk on each (walks the shipped model never saw), 20 s in all.
    pub fn demo() -> Self {
        let mut config = Self {
            out: PathBuf::from("runs/demo"),
            ..Self::default()
        };
        config.publisher.walks_per_terrain = Some(1);
        config.publisher.walk_seconds = Some(2.5);
        config
    }

    /// The argument lists of publisher, classifier and recorder.
    pub fn commands(&self) -> ProcessArgs {
        let p = &self.publisher;
        let mut publisher = vec!["--seed".to_owned(), p.seed.to_string()];
        if let Some(data) = &p.data {
            publisher.extend(["--data".to_owned(), data.display().to_string()]);
        }
        if let Some(dir) = &p.borealtc {
            publisher.extend(["--borealtc".to_owned(), dir.display().to_string()]);
        }
        if !p.runs.is_empty() {
            publisher.extend(["--runs".to_owned(), p.runs.join(",")]);
        }
        if let Some(fold) = p.fold {
            publisher.extend(["--fold".to_owned(), fold.to_string()]);
        }
        if let Some(folds) = p.folds {
            publisher.extend(["--folds".to_owned(), folds.to_string()]);
        }
        // A split names synthetic walks or data set windows; BorealTC runs are chosen by name or fold.
        if let Some(split) = p.split.as_ref().filter(|_| p.borealtc.is_none()) {
            publisher.extend(["--split".to_owned(), split.clone()]);
        }
        if let Some(duration) = p.duration {
            publisher.extend(["--duration".to_owned(), duration.to_string()]);
        }
        if let Some(n) = p.walks_per_terrain {
            publisher.extend(["--walks-per-terrain".to_owned(), n.to_string()]);
        }
        if let Some(s) = p.walk_seconds {
            publisher.extend(["--walk-seconds".to_owned(), s.to_string()]);
        }
        if p.max {
            publisher.push("--max".to_owned());
        } else {
            publisher.extend(["--speed".to_owned(), p.speed.to_string()]);
        }
        for bias in &p.bias {
            publisher.extend(["--bias".to_owned(), bias.clone()]);
        }
        for load in &p.load {
            publisher.extend(["--load".to_owned(), load.clone()]);
        }
        for noise in &p.noise {
            publisher.extend(["--noise".to_owned(), noise.clone()]);
        }
        publisher.extend(p.args.iter().cloned());

        let model = self.classifier.model.display().to_string();
        let mut classifier = vec!["--model".to_owned(), model.clone()];
        if self.classifier.engine != terrain_inference::EngineChoice::Auto {
            classifier.extend(["--engine".to_owned(), self.classifier.engine.to_string()]);
        }
        if self.classifier.spin {
            classifier.push("--spin".to_owned());
        }
        classifier.extend(self.classifier.args.iter().cloned());

        let mut recorder = vec![
            "--model".to_owned(),
            model,
            "--out".to_owned(),
            self.out.display().to_string(),
        ];
        recorder.extend(self.recorder.args.iter().cloned());
        ProcessArgs {
            publisher,
            classifier,
            recorder,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct ProcessArgs {
    pub publisher: Vec<String>,
    pub classifier: Vec<String>,
    pub recorder: Vec<String>,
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
        assert_eq!(config.publisher.split.as_deref(), Some("test"));
        let args = config.commands();
        assert_eq!(
            args.publisher,
            ["--seed", "0", "--split", "test", "--max", "--bias", "force=0.5"]
        );
        assert_eq!(args.classifier, ["--model", "m.onnx", "--engine", "tract"]);
        assert_eq!(args.recorder, ["--model", "m.onnx", "--out", "runs/x"]);
        let err = toml::from_str::<PipelineConfig>("[publisher]\nsped = 2.0\n").unwrap_err();
        assert!(err.to_string().contains("sped"), "{err}");
    }

    #[test]
    fn the_example_file_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("example.toml");
        let config = PipelineConfig::from_file(&path).unwrap();
        assert_eq!(config.publisher.duration, Some(30.0));
        assert_eq!(config.out, PathBuf::from("runs/example"));
    }
}
