//! What the bridge puts on Zenoh: JSON, so that any Zenoh subscriber reads it, and complete,
//! so that another machine can publish each message again as the classifier sent it.

use common::engine::Engine;
use common::messages::{
    EndOfStream, GroundTruth, MAX_CLASSES, MAX_MODALITIES, ModelId, Prediction, PredictionsEnd, RunId,
    SensorSample,
};
use common::model::ModelMetadata;
use recorder::log::LoggedPrediction;

use crate::admission::{Reason, Refusal};
use serde::{Deserialize, Serialize};

/// `terrain/<robot>/predictions`: one [`BridgedPrediction`] per message.
pub fn predictions_key(robot: &str) -> String {
    format!("terrain/{robot}/predictions")
}

/// `terrain/<robot>/predictions/end`: one [`BridgedEnd`] per stream of a run, after the
/// stream's last prediction (the name of the iceoryx2 service it comes from, under the robot).
pub fn ends_key(robot: &str) -> String {
    format!("terrain/{robot}/predictions/end")
}

/// `terrain/<robot>/samples/<stream>`: one [`BridgedSample`] per reading the publisher handed
/// to the monitors (one tick in `--monitor-every`).
pub fn samples_key(robot: &str, stream: u32) -> String {
    format!("terrain/{robot}/samples/{stream}")
}

/// Every stream's `samples_key`.
pub fn all_samples_key(robot: &str) -> String {
    format!("terrain/{robot}/samples/*")
}

/// `terrain/<robot>/health`: one [`Health`] per second, and a last one when the bridge stops.
pub fn health_key(robot: &str) -> String {
    format!("terrain/{robot}/health")
}

/// `terrain/<robot>/model`: a queryable that answers with one [`ModelDescription`], so that a
/// subscriber knows what a prediction's probabilities and modality weights are without the
/// model file.
pub fn model_key(robot: &str) -> String {
    format!("terrain/{robot}/model")
}

/// `terrain/<robot>/predictions/latest`: a queryable that answers with one JSON array of the
/// latest [`BridgedPrediction`]s of each stream, oldest first, for a subscriber that joins late.
pub fn latest_key(robot: &str) -> String {
    format!("terrain/{robot}/predictions/latest")
}

/// Refuses a robot name that is not one chunk of a key expression.
pub fn check_robot(robot: &str) -> Result<(), String> {
    let bad = robot.is_empty() || robot.contains(['/', '*', '$', '?', '#', ' ']);
    if bad {
        return Err(format!(
            "--robot {robot:?}: expected one key-expression chunk (letters, digits, '-', '_'; no '/', '*', '$', '?', '#' or space)"
        ));
    }
    Ok(())
}

/// A prediction as the recorder logs it, with what the far side needs for the hop's latency
/// and for [`BridgedPrediction::to_prediction`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgedPrediction {
    /// The recorder's log line; its `end_to_end_us` is measured when the bridge took the
    /// prediction from shared memory.
    #[serde(flatten)]
    pub logged: LoggedPrediction,
    /// The model's name and the digest of its file, in hex, as the run report gives it.
    pub model: String,
    pub model_digest: String,
    /// `null` when the classifier did not say.
    pub engine: Option<Engine>,
    /// The robot's monotonic clock, ns: the window's last reading published, and taken by the
    /// classifier; its inference started and ended; the prediction sent.
    pub last_sample_publish_ns: u64,
    pub last_sample_receive_ns: u64,
    pub inference_start_ns: u64,
    pub inference_end_ns: u64,
    pub classifier_publish_ns: u64,
    /// When the bridge took it from shared memory (the same clock).
    pub bridge_receive_ns: u64,
    /// Models with a Modality Attention Layer: each modality's mean weight over the window.
    pub modality_weights: Vec<f32>,
}

impl BridgedPrediction {
    /// `classes` and `modalities` name the model's classes and count its modalities.
    pub fn new(p: &Prediction, classes: &[String], modalities: usize, receive_ns: u64) -> Self {
        Self {
            logged: LoggedPrediction::new(p, classes, receive_ns),
            model: p.model.name().to_owned(),
            model_digest: p.model.digest_hex(),
            engine: Engine::from_code(p.engine),
            last_sample_publish_ns: p.last_sample_publish_ns,
            last_sample_receive_ns: p.last_sample_receive_ns,
            inference_start_ns: p.inference_start_ns,
            inference_end_ns: p.inference_end_ns,
            classifier_publish_ns: p.publish_time_ns,
            bridge_receive_ns: receive_ns,
            modality_weights: p.modality_weights[..modalities.min(MAX_MODALITIES)].to_vec(),
        }
    }

    /// The prediction as the classifier sent it, with `model`'s class indices; a prediction of
    /// another model, or naming a class `classes` has not, is refused.
    pub fn to_prediction(&self, model: ModelId, classes: &[String]) -> Result<Prediction, Refusal> {
        let digest = model.digest_hex();
        if self.model != model.name() || self.model_digest != digest {
            return Err(Refusal::new(
                Reason::OtherModel,
                format!(
                    "a prediction of model {} ({}), but this machine's --model is {} ({digest}): give it the robot's model file",
                    self.model,
                    self.model_digest,
                    model.name()
                ),
            ));
        }
        let index = |field: &str, name: &str| {
            classes
                .iter()
                .position(|c| c == name)
                .and_then(|i| u16::try_from(i).ok())
                .ok_or_else(|| {
                    Refusal::new(
                        Reason::UnknownClass,
                        format!("{field} {name:?} is not one of the model's classes {classes:?}"),
                    )
                })
        };
        let l = &self.logged;
        let terrain = match &l.true_class {
            Some(name) => index("true_class", name)?,
            None => GroundTruth::NO_TERRAIN,
        };
        let evaluation_truth = match l.true_contact {
            Some(contact) => GroundTruth::stance(terrain, contact),
            None => GroundTruth::swing(terrain),
        };
        // The admission bounded both; the model has its own class count.
        let (p_count, w_count) = (l.probabilities.len(), self.modality_weights.len());
        if p_count != classes.len() || p_count > MAX_CLASSES || w_count > MAX_MODALITIES {
            return Err(Refusal::new(
                Reason::OutOfRange,
                format!(
                    "{p_count} probabilities and {w_count} modality_weights: one per class of the model ({}) and at most {MAX_MODALITIES} expected",
                    classes.len()
                ),
            ));
        }
        let mut probabilities = [0.0; MAX_CLASSES];
        let mut modality_weights = [0.0; MAX_MODALITIES];
        probabilities[..l.probabilities.len()].copy_from_slice(&l.probabilities);
        modality_weights[..self.modality_weights.len()].copy_from_slice(&self.modality_weights);
        Ok(Prediction {
            window_sequence: l.window,
            first_sample_sequence: l.first_sample,
            last_sample_sequence: l.last_sample,
            last_sample_publish_ns: self.last_sample_publish_ns,
            last_sample_receive_ns: self.last_sample_receive_ns,
            inference_start_ns: self.inference_start_ns,
            inference_end_ns: self.inference_end_ns,
            publish_time_ns: self.classifier_publish_ns,
            publisher_run: RunId(l.publisher_run),
            classifier_run: RunId(l.classifier_run),
            model,
            stream_id: l.stream,
            class: index("class", &l.class)?,
            // At most MAX_CLASSES, checked above.
            class_count: l.probabilities.len() as u16,
            evaluation_truth,
            probabilities,
            modality_weights,
            engine: self.engine.map_or(0, Engine::code),
            reserved: 0,
        })
    }
}

/// What the predictions of one model mean: the names of the classes (a prediction's
/// `probabilities` in this order) and of the modalities (its `modality_weights`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelDescription {
    /// As in every prediction: the model's name and its file's digest in hex.
    pub model: String,
    pub model_digest: String,
    /// Architecture and size, for example `haptr2` and `light`.
    pub architecture: String,
    pub variant: String,
    pub classes: Vec<String>,
    pub modalities: Vec<String>,
    /// The input's channels in the model's order, and the window it classifies.
    pub channels: Vec<String>,
    pub window_length: usize,
    pub sample_rate_hz: f64,
    /// The data set it was trained on.
    pub dataset: String,
}

impl ModelDescription {
    pub fn new(metadata: &ModelMetadata, model: ModelId) -> Self {
        Self {
            model: model.name().to_owned(),
            model_digest: model.digest_hex(),
            architecture: metadata.model.clone(),
            variant: metadata.variant.clone(),
            classes: metadata.class_names.clone(),
            modalities: metadata.modalities.iter().map(|m| m.name.clone()).collect(),
            channels: metadata.channel_names.clone(),
            window_length: metadata.window_length,
            sample_rate_hz: metadata.sample_rate_hz,
            dataset: metadata.dataset.clone(),
        }
    }
}

/// A sensor reading, for plotting (Foxglove's Plot panel reads `values[0]` and so on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgedSample {
    pub publisher_run: u64,
    pub stream: u32,
    pub sequence: u64,
    /// The stream's own clock, and the publisher's send (the robot's monotonic clock), ns.
    pub sensor_time_ns: u64,
    pub publish_time_ns: u64,
    /// In the stream's channel order (for F/T: Fx, Fy, Fz in N, Tx, Ty, Tz in N·m).
    pub values: Vec<f32>,
}

impl From<&SensorSample> for BridgedSample {
    fn from(s: &SensorSample) -> Self {
        Self {
            publisher_run: s.publisher_run.0,
            stream: s.stream_id,
            sequence: s.sequence,
            sensor_time_ns: s.sensor_time_ns,
            publish_time_ns: s.publish_time_ns,
            values: s.channels().to_vec(),
        }
    }
}

/// A stream's end as the classifier sent it ([`PredictionsEnd`]), flat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BridgedEnd {
    pub publisher_run: u64,
    pub stream: u32,
    pub stream_count: u32,
    pub samples_sent: u64,
    pub samples_unheard: u64,
    pub contacts_announced: u64,
    pub publisher_end_ns: u64,
    pub classifier_run: u64,
    pub samples_received: u64,
    pub samples_missing: u64,
    pub windows_published: u64,
    pub windows_discarded: u64,
    pub ticks_replayed: u64,
    pub source_ticks: u64,
    /// The publisher's [`common::messages::EndReason`] code: why the stream ended.
    pub end_reason: u32,
}

impl From<&PredictionsEnd> for BridgedEnd {
    fn from(e: &PredictionsEnd) -> Self {
        Self {
            publisher_run: e.stream.publisher_run.0,
            stream: e.stream.stream_id,
            stream_count: e.stream.stream_count,
            samples_sent: e.stream.samples_sent,
            samples_unheard: e.stream.samples_unheard,
            contacts_announced: e.stream.contacts_announced,
            publisher_end_ns: e.stream.publish_time_ns,
            classifier_run: e.classifier_run.0,
            samples_received: e.samples_received,
            samples_missing: e.samples_missing,
            windows_published: e.windows_published,
            windows_discarded: e.windows_discarded,
            ticks_replayed: e.stream.ticks_replayed,
            source_ticks: e.stream.source_ticks,
            end_reason: e.stream.end_reason,
        }
    }
}

impl From<&BridgedEnd> for PredictionsEnd {
    fn from(e: &BridgedEnd) -> Self {
        Self {
            stream: EndOfStream {
                samples_sent: e.samples_sent,
                samples_unheard: e.samples_unheard,
                contacts_announced: e.contacts_announced,
                publish_time_ns: e.publisher_end_ns,
                publisher_run: RunId(e.publisher_run),
                stream_id: e.stream,
                stream_count: e.stream_count,
                ticks_replayed: e.ticks_replayed,
                source_ticks: e.source_ticks,
                end_reason: e.end_reason,
                reserved: 0,
            },
            classifier_run: RunId(e.classifier_run),
            samples_received: e.samples_received,
            samples_missing: e.samples_missing,
            windows_published: e.windows_published,
            windows_discarded: e.windows_discarded,
        }
    }
}

/// The bridge's counts since it started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Health {
    /// Seconds since the bridge started.
    pub uptime_s: u64,
    /// Predictions taken from shared memory.
    pub received: u64,
    /// Predictions put on Zenoh.
    pub forwarded: u64,
    /// Predictions dropped because Zenoh could not keep up (the queue was full).
    pub dropped: u64,
    /// Predictions the classifier published that never reached the bridge: overwritten in the
    /// lossy `terrain/predictions/live` while the bridge fell behind (known at each stream's
    /// end).
    pub overwritten: u64,
    /// Ends of stream put on Zenoh, and dropped like predictions.
    pub ends_forwarded: u64,
    pub ends_dropped: u64,
    /// Monitor readings taken from shared memory, put on Zenoh, and dropped (the readings
    /// have half the queue only, so that they never crowd out a prediction).
    pub samples_received: u64,
    pub samples_forwarded: u64,
    pub samples_dropped: u64,
    /// Monitor readings the publisher sent that never reached the bridge: overwritten in the
    /// lossy service while the bridge fell behind (known at each stream's end).
    pub samples_overwritten: u64,
    /// Whether a classifier is connected to the predictions service.
    pub classifier_connected: bool,
    /// The last message of a bridge that stops: nothing follows it.
    pub last: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::messages::EndReason;

    #[test]
    fn key_expressions_name_the_robot_and_bad_names_are_refused() {
        assert_eq!(predictions_key("anymal-1"), "terrain/anymal-1/predictions");
        assert_eq!(health_key("anymal-1"), "terrain/anymal-1/health");
        assert_eq!(samples_key("anymal-1", 3), "terrain/anymal-1/samples/3");
        assert_eq!(ends_key("anymal-1"), "terrain/anymal-1/predictions/end");
        assert_eq!(model_key("anymal-1"), "terrain/anymal-1/model");
        assert_eq!(latest_key("anymal-1"), "terrain/anymal-1/predictions/latest");
        assert!(check_robot("anymal_1").is_ok());
        for bad in ["", "a/b", "a*", "$x", "a b", "a?"] {
            assert!(
                check_robot(bad).unwrap_err().contains("one key-expression chunk"),
                "{bad:?}"
            );
        }
    }

    fn classes() -> Vec<String> {
        ["asphalt", "sand", "grass"].map(String::from).to_vec()
    }

    /// A prediction with every field set, probabilities that need all of an f32's digits.
    fn prediction() -> Prediction {
        let mut probabilities = [0.0; MAX_CLASSES];
        probabilities[..3].copy_from_slice(&[0.1, 0.700_000_1, 1.0 / 3.0]);
        let mut modality_weights = [0.0; MAX_MODALITIES];
        modality_weights[..2].copy_from_slice(&[0.6, 0.4]);
        Prediction {
            window_sequence: 4,
            first_sample_sequence: 5,
            last_sample_sequence: 164,
            last_sample_publish_ns: 1_000,
            last_sample_receive_ns: 1_100,
            inference_start_ns: 1_200,
            inference_end_ns: 1_500,
            publish_time_ns: 1_600,
            publisher_run: RunId(u64::MAX - 1),
            classifier_run: RunId(2),
            model: ModelId::new("haptr2-light", 0xfedc_ba98_7654_3210),
            stream_id: 3,
            class: 1,
            class_count: 3,
            evaluation_truth: GroundTruth::stance(2, 7),
            probabilities,
            modality_weights,
            engine: Engine::Native.code(),
            reserved: 0,
        }
    }

    #[test]
    fn a_prediction_reads_back_as_the_recorders_log_line_and_as_the_classifier_sent_it() {
        let p = prediction();
        let bridged = BridgedPrediction::new(&p, &classes(), 2, 1_700);
        let json = serde_json::to_string(&bridged).unwrap();
        // Flat: a subscriber reads the recorder's fields at the top level.
        let value: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(
            (value["class"].as_str(), value["window"].as_u64()),
            (Some("sand"), Some(4))
        );
        assert_eq!(
            (value["model_digest"].as_str(), value["engine"].as_str()),
            (Some("fedcba9876543210"), Some("native"))
        );
        assert_eq!(value["end_to_end_us"].as_f64(), Some(0.7));
        let back: BridgedPrediction = serde_json::from_str(&json).unwrap();
        assert_eq!(back, bridged);
        // Every field, each probability to the bit.
        assert_eq!(back.to_prediction(p.model, &classes()), Ok(p));

        let mut swing = p;
        swing.evaluation_truth = GroundTruth::UNKNOWN;
        swing.engine = 0;
        let json = serde_json::to_string(&BridgedPrediction::new(&swing, &classes(), 2, 0)).unwrap();
        let back: BridgedPrediction = serde_json::from_str(&json).unwrap();
        assert_eq!(back.to_prediction(p.model, &classes()), Ok(swing));
    }

    #[test]
    fn another_model_or_an_unknown_class_is_refused_by_reason() {
        let p = prediction();
        let bridged = BridgedPrediction::new(&p, &classes(), 2, 0);
        let other = ModelId::new("haptr2-light", 1);
        let e = bridged.to_prediction(other, &classes()).unwrap_err();
        assert_eq!(e.reason, Reason::OtherModel);
        assert!(
            e.detail.contains("haptr2-light (fedcba9876543210)") && e.detail.contains("(0000000000000001)"),
            "{e:?}"
        );
        let e = bridged.to_prediction(p.model, &classes()[..2]).unwrap_err();
        assert_eq!(e.reason, Reason::UnknownClass);
        assert!(e.detail.contains("true_class \"grass\" is not one of"), "{e:?}");
        let mut too_many = bridged.clone();
        too_many.modality_weights = vec![0.1; MAX_MODALITIES + 1];
        let e = too_many.to_prediction(p.model, &classes()).unwrap_err();
        assert_eq!(e.reason, Reason::OutOfRange);
        assert!(e.detail.contains("9 modality_weights"), "{e:?}");
        let mut short = bridged;
        short.logged.probabilities.pop();
        let e = short.to_prediction(p.model, &classes()).unwrap_err();
        assert!(e.detail.contains("2 probabilities"), "{e:?}");
    }

    #[test]
    fn an_end_reads_back_as_the_classifier_sent_it() {
        let end = PredictionsEnd {
            stream: EndOfStream {
                samples_sent: 10,
                samples_unheard: 1,
                contacts_announced: 2,
                publish_time_ns: 3,
                publisher_run: RunId(4),
                stream_id: 5,
                stream_count: 6,
                ticks_replayed: 13,
                source_ticks: 14,
                end_reason: EndReason::CutShort as u32,
                reserved: 0,
            },
            classifier_run: RunId(7),
            samples_received: 8,
            samples_missing: 9,
            windows_published: 11,
            windows_discarded: 12,
        };
        let json = serde_json::to_string(&BridgedEnd::from(&end)).unwrap();
        let back: BridgedEnd = serde_json::from_str(&json).unwrap();
        assert_eq!(PredictionsEnd::from(&back), end);
    }
}
