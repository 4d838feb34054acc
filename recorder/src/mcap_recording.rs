//! `run.mcap`: the run as MCAP, the format rosbag2 records by default and Foxglove opens.
//!
//! - One channel per stream and kind: `/terrain/stream/N/prediction` (class, probabilities by
//!   class name, modality weights, latency stages, ground truth) and, with `--record-samples`,
//!   `/terrain/stream/N/sample` (every reading: its channels, its time, its ground truth).
//! - JSON messages with a JSON Schema per channel whose fields are plain numbers, so that
//!   Foxglove's Plot panel draws `/terrain/stream/0/prediction.probability.sand` or
//!   `/terrain/stream/0/sample.values[2]` (a normal force) without a plugin.
//! - `log_time` is the pipeline's clock, `CLOCK_MONOTONIC` in ns (the latencies are differences
//!   of it); the `clock` metadata record pairs one monotonic instant with the wall-clock time
//!   (`unix_ns`) to convert.
//!
//! A long run's recording is a set of files (`run.mcap`, `run_1.mcap`, ...; [`Split`]), each
//! whole, so that the writer's memory, which grows with a file's summary, stays bounded.
//!
//! A recorder killed by SIGKILL leaves a file without summary or footer, which the `mcap` crate
//! still reads up to its last whole chunk: a chunk is finished at least once a second
//! ([`McapRecording::finish_chunk`] on the recorder's one-second tick), so at most the last
//! second of messages is lost (`predictions.jsonl` keeps every prediction).
//!
//! ```
//! use common::messages::{GroundTruth, ModelId, Prediction, RunId, MAX_CLASSES, MAX_MODALITIES};
//! use recorder::mcap_recording::{McapRecording, RecordingNames, Split};
//!
//! let path = std::env::temp_dir().join(format!("doc-{}.mcap", std::process::id()));
//! let names = RecordingNames {
//!     model: "haptr2-light".into(),
//!     classes: vec!["sand".into(), "rocks".into()],
//!     modalities: vec![("force".into(), 0..3), ("torque".into(), 3..6)],
//!     attention: true,
//! };
//! let mut recording = McapRecording::create(&path, names, Split::NEVER).unwrap();
//! let (mut probabilities, mut modality_weights) = ([0.0; MAX_CLASSES], [0.0; MAX_MODALITIES]);
//! probabilities[..2].copy_from_slice(&[0.25, 0.75]);
//! modality_weights[..2].copy_from_slice(&[0.6, 0.4]);
//! let prediction = Prediction {
//!     window_sequence: 3,
//!     first_sample_sequence: 100,
//!     last_sample_sequence: 259,
//!     last_sample_publish_ns: 1_000,
//!     last_sample_receive_ns: 2_000,
//!     inference_start_ns: 3_000,
//!     inference_end_ns: 5_500,
//!     publish_time_ns: 6_000,
//!     publisher_run: RunId(10),
//!     classifier_run: RunId(20),
//!     model: ModelId::new("haptr2-light", 1),
//!     stream_id: 2,
//!     class: 1,
//!     class_count: 2,
//!     evaluation_truth: GroundTruth::stance(0, 17),
//!     probabilities,
//!     modality_weights,
//!     engine: 0,
//!     reserved: 0,
//! };
//! recording.add_prediction(&prediction, 8_000).unwrap();
//! assert_eq!(recording.finish().unwrap(), [path.clone()]);
//!
//! let file = std::io::BufReader::new(std::fs::File::open(&path).unwrap());
//! let messages: Vec<_> = mcap::io::MessageReader::new(file).collect::<Result<_, _>>().unwrap();
//! assert_eq!(messages[0].channel.topic, "/terrain/stream/2/prediction");
//! assert_eq!(messages[0].log_time, 8_000);
//! let json: serde_json::Value = serde_json::from_slice(&messages[0].data).unwrap();
//! assert_eq!(json["class"], "rocks");
//! assert_eq!(json["probability"]["rocks"], 0.75);
//! assert_eq!(json["latency_us"]["end_to_end"], 7.0);
//! assert_eq!(json["truth"]["contact"], 17);
//! std::fs::remove_file(&path).unwrap();
//! ```

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::clock::monotonic_ns;
use common::messages::{GroundTruth, Prediction, SensorSample};
use common::recording_files::split_path;
use mcap::records::{MessageHeader, Metadata};
use serde::Serialize;
use serde_json::{Map, Value, json};

/// The names a recording gives to the numbers the messages carry.
#[derive(Debug, Clone)]
pub struct RecordingNames {
    pub model: String,
    pub classes: Vec<String>,
    /// Each modality with its channels (half-open), for the sample channels' metadata.
    pub modalities: Vec<(String, std::ops::Range<usize>)>,
    /// Whether the model weighs its modalities (a Modality Attention Layer): the predictions
    /// then carry a weight per modality.
    pub attention: bool,
}

/// Why the recording cannot go on: the file, and what failed.
#[derive(Debug, thiserror::Error)]
#[error("{}: {}", path.display(), cause(source))]
pub struct RecordingError {
    pub path: PathBuf,
    #[source]
    pub source: mcap::McapError,
}

/// What failed, said by the system where it was the system: mcap's own message for an I/O
/// error ("I/O error from writing, or reading a compression stream") hides whether the disk
/// is full or the folder gone.
fn cause(error: &mcap::McapError) -> String {
    match error {
        mcap::McapError::Io(io) => io.to_string(),
        other => other.to_string(),
    }
}

/// Topic of a stream's predictions.
pub fn prediction_topic(stream: u32) -> String {
    format!("/terrain/stream/{stream}/prediction")
}

/// Topic of a stream's readings.
pub fn sample_topic(stream: u32) -> String {
    format!("/terrain/stream/{stream}/sample")
}

/// When a recording goes on in a new file: MCAP's summary indexes every chunk of a file, so
/// the writer's memory grows with the file until it is finished. A long run's recording is a
/// set of whole files, as rosbag2 splits a bag by duration and size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Split {
    /// A file holds at most this much of the run (`None`: no bound).
    pub every: Option<Duration>,
    /// A file is finished once it holds this many bytes (`None`: no bound).
    pub bytes: Option<u64>,
}

impl Split {
    /// One file, however long the run.
    pub const NEVER: Split = Split {
        every: None,
        bytes: None,
    };
}

/// The recorder's MCAP recording, written as predictions (and readings) arrive: one file, or
/// a set of them ([`Split`]).
pub struct McapRecording {
    file: McapFile,
    names: RecordingNames,
    /// The modalities a prediction weighs (none without a Modality Attention Layer).
    weights: Vec<String>,
    split: Split,
    /// The set's first file, which names the others.
    first: PathBuf,
    /// The set's files finished so far.
    finished: Vec<PathBuf>,
    /// When the file under way was started.
    started: Instant,
}

/// The writer and what it has written, apart from the names, so that a message can borrow
/// the names while the file is written.
struct McapFile {
    writer: mcap::Writer<BufWriter<File>>,
    /// The file the writer writes, opened for reading too: written back from it if it is
    /// removed under the run.
    held: File,
    path: PathBuf,
    prediction_schema: u16,
    sample_schema: u16,
    /// The sample channels' `modalities` metadata: `force=0..3,torque=3..6`.
    modalities: String,
    /// Channel ids by kind and stream, created as streams appear.
    channels: BTreeMap<(Kind, u32), u16>,
    /// Reused for every message's JSON: a reading is written 1600 times a second.
    buffer: Vec<u8>,
    /// Messages since the last finished chunk.
    unchunked: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Prediction,
    Sample,
}

/// Numbers by name: a JSON object, serialised straight from the two lists.
struct NamedNumbers<'a>(&'a [String], &'a [f32]);

impl Serialize for NamedNumbers<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_map(self.0.iter().zip(self.1))
    }
}

#[derive(Serialize)]
struct TruthMessage<'a> {
    terrain: Option<&'a str>,
    terrain_index: Option<u16>,
    in_stance: u8,
    contact: Option<u32>,
}

#[derive(Serialize)]
struct LatencyMessage {
    end_to_end: f64,
    transport: f64,
    wait: f64,
    inference: f64,
    publish: f64,
    prediction_transport: f64,
}

#[derive(Serialize)]
struct PredictionMessage<'a> {
    stream: u32,
    window: u64,
    first_sample: u64,
    last_sample: u64,
    class: &'a str,
    class_index: u16,
    probability: NamedNumbers<'a>,
    modality_weight: NamedNumbers<'a>,
    latency_us: LatencyMessage,
    truth: TruthMessage<'a>,
    publisher_run: u64,
    classifier_run: u64,
}

#[derive(Serialize)]
struct SampleMessage<'a> {
    stream: u32,
    sequence: u64,
    sensor_time_ns: u64,
    values: &'a [f32],
    truth: TruthMessage<'a>,
    publisher_run: u64,
}

fn number() -> Value {
    json!({ "type": "number" })
}

fn integer() -> Value {
    json!({ "type": "integer" })
}

/// An object whose properties are these names, each a number.
fn numbers_named<'a>(names: impl IntoIterator<Item = &'a String>) -> Value {
    let properties: Map<String, Value> = names.into_iter().map(|n| (n.clone(), number())).collect();
    json!({ "type": "object", "properties": properties })
}

fn truth_schema() -> Value {
    json!({
        "type": "object",
        "description": "Evaluation-only ground truth carried with the data",
        "properties": {
            "terrain": { "type": ["string", "null"] },
            "terrain_index": { "type": ["integer", "null"] },
            "in_stance": integer(),
            "contact": { "type": ["integer", "null"] },
        }
    })
}

impl McapFile {
    fn error(&self, source: mcap::McapError) -> RecordingError {
        RecordingError {
            path: self.path.clone(),
            source,
        }
    }

    /// The channel of `stream`'s messages of `kind`, added on first use.
    fn channel(&mut self, kind: Kind, stream: u32) -> Result<u16, RecordingError> {
        if let Some(&id) = self.channels.get(&(kind, stream)) {
            return Ok(id);
        }
        let mut metadata = BTreeMap::from([("stream".to_owned(), stream.to_string())]);
        let (schema, topic) = match kind {
            Kind::Prediction => (self.prediction_schema, prediction_topic(stream)),
            Kind::Sample => {
                metadata.insert("modalities".into(), self.modalities.clone());
                (self.sample_schema, sample_topic(stream))
            }
        };
        let id = self
            .writer
            .add_channel(schema, &topic, "json", &metadata)
            .map_err(|e| self.error(e))?;
        self.channels.insert((kind, stream), id);
        Ok(id)
    }

    /// Writes `message` as JSON on `stream`'s channel of `kind`. `sequence` is cut to MCAP's
    /// 32 bits; the message's own field keeps the full count.
    fn write(
        &mut self,
        kind: Kind,
        stream: u32,
        sequence: u64,
        (log_time, publish_time): (u64, u64),
        message: &impl Serialize,
    ) -> Result<(), RecordingError> {
        let header = MessageHeader {
            channel_id: self.channel(kind, stream)?,
            sequence: sequence as u32,
            log_time,
            publish_time,
        };
        self.buffer.clear();
        serde_json::to_writer(&mut self.buffer, message)
            .map_err(|e| mcap::McapError::Io(e.into()))
            .and_then(|()| self.writer.write_to_known_channel(&header, &self.buffer))
            .map_err(|e| self.error(e))?;
        self.unchunked += 1;
        Ok(())
    }
}

impl McapFile {
    /// Creates (or truncates) `path` and writes the header, the schemas and the `clock` and
    /// `run` metadata.
    fn create(path: &Path, names: &RecordingNames, weights: &[String]) -> Result<Self, RecordingError> {
        let error = |source| RecordingError {
            path: path.to_owned(),
            source,
        };
        let held = OpenOptions::new()
            .create(true)
            .read(true)
            .write(true)
            .truncate(true)
            .open(path)
            .map_err(|e| error(e.into()))?;
        let file = held.try_clone().map_err(|e| error(e.into()))?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Compression on the recorder's own thread: no threads of its own on the robot.
            .compression_threads(0);
        let mut writer = options.create(BufWriter::new(file)).map_err(error)?;
        let prediction_schema = json!({
            "title": "terrain prediction",
            "type": "object",
            "properties": {
                "stream": integer(),
                "window": integer(),
                "first_sample": integer(),
                "last_sample": integer(),
                "class": { "type": "string" },
                "class_index": integer(),
                "probability": numbers_named(&names.classes),
                "modality_weight": numbers_named(weights),
                "latency_us": numbers_named(&[
                    "end_to_end", "transport", "wait", "inference", "publish", "prediction_transport",
                ].map(String::from)),
                "truth": truth_schema(),
                "publisher_run": integer(),
                "classifier_run": integer(),
            }
        });
        let sample_schema = json!({
            "title": "terrain sensor reading",
            "type": "object",
            "properties": {
                "stream": integer(),
                "sequence": integer(),
                "sensor_time_ns": integer(),
                "values": { "type": "array", "items": number() },
                "truth": truth_schema(),
                "publisher_run": integer(),
            }
        });
        let schema = |writer: &mut mcap::Writer<_>, name: &str, schema: &Value| {
            writer.add_schema(name, "jsonschema", schema.to_string().as_bytes())
        };
        let prediction_schema =
            schema(&mut writer, "terrain.Prediction", &prediction_schema).map_err(error)?;
        let sample_schema = schema(&mut writer, "terrain.SensorReading", &sample_schema).map_err(error)?;
        // The wall clock of one monotonic instant, read back to back.
        let unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let clock = Metadata {
            name: "clock".into(),
            metadata: BTreeMap::from([
                ("log_time".into(), "CLOCK_MONOTONIC, ns".into()),
                ("monotonic_ns".into(), monotonic_ns().to_string()),
                ("unix_ns".into(), unix_ns.to_string()),
            ]),
        };
        writer.write_metadata(&clock).map_err(error)?;
        let run = Metadata {
            name: "run".into(),
            metadata: BTreeMap::from([
                ("model".into(), names.model.clone()),
                ("classes".into(), names.classes.join(",")),
            ]),
        };
        writer.write_metadata(&run).map_err(error)?;
        let modalities: Vec<String> = names
            .modalities
            .iter()
            .map(|(name, range)| format!("{name}={}..{}", range.start, range.end))
            .collect();
        Ok(Self {
            writer,
            held,
            path: path.to_owned(),
            prediction_schema,
            sample_schema,
            modalities: modalities.join(","),
            channels: BTreeMap::new(),
            buffer: Vec::new(),
            unchunked: 0,
        })
    }

    /// Writes the summary and the footer, and the file back to its path if it was removed
    /// under the run.
    fn finish(&mut self) -> Result<(), RecordingError> {
        self.writer.finish().map_err(|e| self.error(e))?;
        let written = self
            .held
            .metadata()
            .and_then(|m| crate::write_back::write_back(&self.held, &self.path, m.len()))
            .map_err(|e| self.error(e.into()))?;
        if let Some(bytes) = written {
            common::status!(
                "recorder: warning: {} was removed during the run; its {bytes} bytes were written back from the open file",
                self.path.display()
            );
        }
        Ok(())
    }
}

impl McapRecording {
    /// Creates (or truncates) `path`, the recording's first file, and writes its header and
    /// the `clock` and `run` metadata; the recording goes on in `path`'s `_1`, `_2`, ... files
    /// as `split` says ([`common::recording_files::split_path`]).
    pub fn create(path: &Path, names: RecordingNames, split: Split) -> Result<Self, RecordingError> {
        // Each file's writer allocates and frees a compression context: keep those blocks
        // out of the heap, or it grows with every file of the set.
        crate::heap::map_large_blocks();
        let weights: Vec<String> = match names.attention {
            true => names.modalities.iter().map(|(name, _)| name.clone()).collect(),
            false => Vec::new(),
        };
        Ok(Self {
            file: McapFile::create(path, &names, &weights)?,
            names,
            weights,
            split,
            first: path.to_owned(),
            finished: Vec::new(),
            started: Instant::now(),
        })
    }

    /// Adds a prediction received at `receive_ns` (its `log_time`).
    pub fn add_prediction(&mut self, p: &Prediction, receive_ns: u64) -> Result<(), RecordingError> {
        let us = |from: u64, to: u64| to.saturating_sub(from) as f64 / 1e3;
        let classes = &self.names.classes;
        let class = class_name(classes, p.class);
        let terrain = truth_terrain(classes, p.evaluation_truth);
        let message = PredictionMessage {
            stream: p.stream_id,
            window: p.window_sequence,
            first_sample: p.first_sample_sequence,
            last_sample: p.last_sample_sequence,
            class: &class,
            class_index: p.class,
            probability: NamedNumbers(classes, p.probabilities()),
            modality_weight: NamedNumbers(&self.weights, &p.modality_weights),
            latency_us: LatencyMessage {
                end_to_end: us(p.last_sample_publish_ns, receive_ns),
                transport: us(p.last_sample_publish_ns, p.last_sample_receive_ns),
                wait: us(p.last_sample_receive_ns, p.inference_start_ns),
                inference: us(p.inference_start_ns, p.inference_end_ns),
                publish: us(p.inference_end_ns, p.publish_time_ns),
                prediction_transport: us(p.publish_time_ns, receive_ns),
            },
            truth: truth(p.evaluation_truth, terrain.as_deref()),
            publisher_run: p.publisher_run.0,
            classifier_run: p.classifier_run.0,
        };
        let times = (receive_ns, p.publish_time_ns);
        self.file
            .write(Kind::Prediction, p.stream_id, p.window_sequence, times, &message)
    }

    /// Adds a reading received at `receive_ns` (its `log_time`).
    pub fn add_sample(&mut self, s: &SensorSample, receive_ns: u64) -> Result<(), RecordingError> {
        let terrain = truth_terrain(&self.names.classes, s.evaluation_truth);
        let message = SampleMessage {
            stream: s.stream_id,
            sequence: s.sequence,
            sensor_time_ns: s.sensor_time_ns,
            values: s.channels(),
            truth: truth(s.evaluation_truth, terrain.as_deref()),
            publisher_run: s.publisher_run.0,
        };
        let times = (receive_ns, s.publish_time_ns);
        self.file
            .write(Kind::Sample, s.stream_id, s.sequence, times, &message)
    }

    /// Finishes the chunk under way and hands it to the OS, so that a SIGKILL from now on
    /// loses none of it, and goes on in the set's next file once [`Split`] says so. Called once
    /// a second; a second without a message costs nothing.
    pub fn finish_chunk(&mut self) -> Result<(), RecordingError> {
        if self.file.unchunked == 0 {
            return Ok(());
        }
        self.file.writer.flush().map_err(|e| self.file.error(e))?;
        self.file.unchunked = 0;
        let long = self
            .split
            .every
            .is_some_and(|every| self.started.elapsed() >= every);
        let large = match self.split.bytes {
            Some(bytes) => {
                self.file
                    .held
                    .metadata()
                    .map_err(|e| self.file.error(e.into()))?
                    .len()
                    >= bytes
            }
            None => false,
        };
        if long || large {
            let next = split_path(&self.first, self.finished.len() + 1);
            let next = McapFile::create(&next, &self.names, &self.weights)?;
            let mut done = std::mem::replace(&mut self.file, next);
            done.finish()?;
            self.finished.push(done.path);
            self.started = Instant::now();
        }
        Ok(())
    }

    /// Finishes the file under way: every file of the set is whole. Returns the set's files,
    /// in order; a file finished earlier that is gone is an error, naming it.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, RecordingError> {
        self.file.finish()?;
        if let Some(gone) = self.finished.iter().find(|path| !path.is_file()) {
            return Err(RecordingError {
                path: gone.clone(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "removed during the run, after it was finished (its recording is lost)",
                )
                .into(),
            });
        }
        self.finished.push(self.file.path);
        Ok(self.finished)
    }
}

fn class_name(classes: &[String], class: u16) -> Cow<'_, str> {
    match classes.get(usize::from(class)) {
        Some(name) => Cow::Borrowed(name),
        None => Cow::Owned(format!("class {class}")),
    }
}

/// The name of the true terrain, when the data carries one.
fn truth_terrain(classes: &[String], truth: GroundTruth) -> Option<Cow<'_, str>> {
    (truth.terrain != GroundTruth::NO_TERRAIN).then(|| class_name(classes, truth.terrain))
}

fn truth(truth: GroundTruth, terrain: Option<&str>) -> TruthMessage<'_> {
    TruthMessage {
        terrain,
        terrain_index: terrain.is_some().then_some(truth.terrain),
        in_stance: truth.in_stance,
        contact: truth.is_stance().then_some(truth.contact),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A full disk is named as such: `/dev/full` refuses every write with ENOSPC.
    #[test]
    fn a_full_disk_is_named_with_the_file() {
        let names = RecordingNames {
            model: "m".into(),
            classes: vec!["a".into(), "b".into()],
            modalities: Vec::new(),
            attention: false,
        };
        let failed = McapRecording::create(Path::new("/dev/full"), names, Split::NEVER)
            .and_then(McapRecording::finish);
        let message = failed.err().map(|e| e.to_string()).unwrap_or_default();
        assert!(
            message.starts_with("/dev/full: No space left on device"),
            "{message}"
        );
    }
}
