//! The classifier's work per reading, apart from any transport: window the stream, run the
//! model on each complete window, build the prediction. Tested without shared memory.

use common::clock::monotonic_ns;
use common::messages::{
    EndOfStream, GroundTruth, MAX_CLASSES, MAX_MODALITIES, MAX_STREAMS, ModelId, Prediction, PredictionsEnd,
    RunId, SensorSample,
};
use hdrhistogram::Histogram;
use terrain_inference::{InferenceBuffers, ModelError, TerrainModel};

use crate::windower::{Windower, WindowerConfig};

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error(
        "stream {stream} sends {given} channels per reading but the model {model} takes {expected} ({names}): wrong model for this stream?"
    )]
    ChannelMismatch {
        stream: u32,
        given: u32,
        expected: usize,
        model: String,
        names: String,
    },
    #[error("stream id {0} is beyond the {MAX_STREAMS} streams a classifier serves")]
    TooManyStreams(u32),
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// Nanosecond histograms of the classifier's stages.
pub struct StageLatencies {
    /// Reading published -> received by the classifier.
    pub transport: Histogram<u64>,
    /// Window's last reading received -> inference started.
    pub wait: Histogram<u64>,
    pub inference: Histogram<u64>,
    /// Inference ended -> prediction sent.
    pub publish: Histogram<u64>,
}

impl StageLatencies {
    fn new() -> Self {
        Self {
            transport: common::metrics::latency_histogram(),
            wait: common::metrics::latency_histogram(),
            inference: common::metrics::latency_histogram(),
            publish: common::metrics::latency_histogram(),
        }
    }
}

/// Per-stream state, reset when the stream's publisher restarts or the stream ends.
struct StreamState {
    windower: Windower,
    /// The publisher these readings come from (its iceoryx2 port id).
    origin: Option<u128>,
    /// The publisher run these readings belong to.
    publisher_run: Option<RunId>,
    /// Sequence number of the first reading the windower saw.
    first_sequence: u64,
    next_sequence: Option<u64>,
    truth_at_onset: GroundTruth,
    windows: u64,
    samples_received: u64,
    samples_missing: u64,
}

impl StreamState {
    #[expect(
        clippy::expect_used,
        reason = "the configuration was validated when the model was loaded"
    )]
    fn new(config: &WindowerConfig) -> Self {
        Self {
            windower: config.build().expect("the configuration was validated"),
            origin: None,
            publisher_run: None,
            first_sequence: 0,
            next_sequence: None,
            truth_at_onset: GroundTruth::UNKNOWN,
            windows: 0,
            samples_received: 0,
            samples_missing: 0,
        }
    }
}

/// Counters over the whole run, for the status line and the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EngineTotals {
    pub samples: u64,
    pub windows: u64,
    pub samples_missing: u64,
    pub windows_discarded: u64,
    pub non_finite_samples: u64,
    /// Times a stream's publisher changed (a restart) and the stream started over.
    pub publisher_restarts: u64,
    pub streams_ended: u64,
}

/// Each modality's attention weight averaged over a window's time steps, from the model's
/// `length x modalities` weights (one window); the metadata bounds `modalities` by
/// [`MAX_MODALITIES`].
fn mean_modality_weights(weights: &[f32], modalities: usize) -> [f32; MAX_MODALITIES] {
    let mut mean = [0.0f32; MAX_MODALITIES];
    if modalities == 0 || weights.len() < modalities {
        return mean;
    }
    let steps = weights.len() / modalities;
    for step in weights.chunks_exact(modalities) {
        for (sum, w) in mean.iter_mut().zip(step) {
            *sum += w;
        }
    }
    for m in &mut mean[..modalities] {
        *m /= steps as f32;
    }
    mean
}

pub struct ClassifierEngine {
    /// This classifier's run, stamped on every prediction and end it sends.
    run: RunId,
    model: TerrainModel,
    model_id: ModelId,
    windower: WindowerConfig,
    streams: Vec<Option<StreamState>>,
    window: Vec<f32>,
    /// The inference's results and intermediate values, kept from call to call: the native
    /// engine then allocates nothing per window.
    buffers: InferenceBuffers,
    latency: StageLatencies,
    totals: EngineTotals,
}

impl ClassifierEngine {
    pub fn new(model: TerrainModel, windower: WindowerConfig) -> Self {
        let classes = model.metadata().class_count();
        assert!(
            classes <= MAX_CLASSES,
            "model metadata validation bounds the class count"
        );
        Self {
            run: RunId::now(),
            model_id: model.id(),
            window: vec![0.0; model.input_len()],
            buffers: model.buffers(),
            model,
            windower,
            streams: Vec::new(),
            latency: StageLatencies::new(),
            totals: EngineTotals::default(),
        }
    }

    pub fn model(&self) -> &TerrainModel {
        &self.model
    }

    pub fn latency(&self) -> &StageLatencies {
        &self.latency
    }

    pub fn totals(&self) -> EngineTotals {
        self.totals
    }

    /// Whether some stream's next reading completes a window: the inference then runs within
    /// one reading period.
    pub fn window_closing(&self) -> bool {
        self.streams
            .iter()
            .flatten()
            .any(|s| s.windower.readings_to_close() == Some(1))
    }

    /// Records how long sending a prediction took (from its `inference_end_ns`).
    pub fn record_publish(&mut self, prediction: &Prediction) {
        record(
            &mut self.latency.publish,
            prediction
                .publish_time_ns
                .saturating_sub(prediction.inference_end_ns),
        );
    }

    /// Feeds one reading from publisher port `origin`, received at `receive_ns`; returns the
    /// prediction of the window it completes, with `publish_time_ns` still 0.
    pub fn on_sample(
        &mut self,
        sample: &SensorSample,
        origin: u128,
        receive_ns: u64,
    ) -> Result<Option<Prediction>, EngineError> {
        let metadata = self.model.metadata();
        if sample.channel_count as usize != metadata.channel_count() {
            return Err(EngineError::ChannelMismatch {
                stream: sample.stream_id,
                given: sample.channel_count,
                expected: metadata.channel_count(),
                model: self.model.path().display().to_string(),
                names: metadata.channel_names.join(", "),
            });
        }
        record(
            &mut self.latency.transport,
            receive_ns.saturating_sub(sample.publish_time_ns),
        );
        let stream = stream_state(&mut self.streams, &self.windower, sample.stream_id)?;
        let restarted = stream.origin.is_some_and(|o| o != origin)
            || stream
                .publisher_run
                .is_some_and(|run| run != sample.publisher_run)
            || stream.next_sequence.is_some_and(|next| sample.sequence < next);
        if restarted {
            *stream = StreamState::new(&self.windower);
            self.totals.publisher_restarts += 1;
        }
        if stream.origin.is_none() {
            stream.origin = Some(origin);
            stream.publisher_run = Some(sample.publisher_run);
            stream.first_sequence = sample.sequence;
        }
        let missing = stream.next_sequence.map_or(0, |next| sample.sequence - next);
        stream.samples_missing += missing;
        stream.next_sequence = Some(sample.sequence + 1);
        stream.samples_received += 1;
        self.totals.samples += 1;
        self.totals.samples_missing += missing;

        let was_in_contact = stream.windower.in_contact();
        let before = *stream.windower.stats();
        let first_index = match stream.windower.push(sample.channels()) {
            Some(found) => {
                self.window.copy_from_slice(found.values);
                Some(found.first_index)
            }
            None => None,
        };
        let after = *stream.windower.stats();
        self.totals.windows_discarded += after.windows_discarded - before.windows_discarded;
        self.totals.non_finite_samples += after.non_finite_samples - before.non_finite_samples;
        // The ground truth is taken when the contact is confirmed (a sliding window takes its
        // last reading's): it names the contact the window belongs to. Evaluation only.
        if matches!(stream.windower, Windower::Sliding(_))
            || (!was_in_contact && stream.windower.in_contact())
        {
            stream.truth_at_onset = sample.evaluation_truth;
        }
        let Some(first_index) = first_index else {
            return Ok(None);
        };
        let window_sequence = stream.windows;
        stream.windows += 1;
        let first_sample_sequence = stream.first_sequence + first_index;
        let truth = stream.truth_at_onset;
        self.totals.windows += 1;

        let inference_start_ns = monotonic_ns();
        record(
            &mut self.latency.wait,
            inference_start_ns.saturating_sub(receive_ns),
        );
        let inference = self.model.infer_into(&self.window, &mut self.buffers)?;
        let inference_end_ns = monotonic_ns();
        record(&mut self.latency.inference, inference_end_ns - inference_start_ns);
        let probabilities = &inference.probabilities;
        let class = inference.classes[0];
        let mut padded = [0.0f32; MAX_CLASSES];
        padded[..probabilities.len()].copy_from_slice(probabilities);
        let modality_weights = inference
            .modality_weights
            .as_deref()
            .map_or([0.0; MAX_MODALITIES], |w| {
                mean_modality_weights(w, self.model.metadata().modalities.len())
            });
        Ok(Some(Prediction {
            window_sequence,
            first_sample_sequence,
            last_sample_sequence: sample.sequence,
            last_sample_publish_ns: sample.publish_time_ns,
            last_sample_receive_ns: receive_ns,
            inference_start_ns,
            inference_end_ns,
            publish_time_ns: 0,
            publisher_run: sample.publisher_run,
            classifier_run: self.run,
            model: self.model_id,
            stream_id: sample.stream_id,
            class: class as u16,
            class_count: probabilities.len() as u16,
            evaluation_truth: truth,
            probabilities: padded,
            modality_weights,
            engine: self.model.engine().code(),
            reserved: 0,
        }))
    }

    /// The publisher ended stream `end.stream_id`: what the recorder needs to account for its
    /// windows. The stream starts afresh afterwards (a window being filled is dropped: the
    /// stream stopped before it was complete). Counts kept for another publisher run are not
    /// this run's: the end then says that this classifier received none of its readings.
    pub fn on_end(&mut self, end: EndOfStream) -> PredictionsEnd {
        let state = self
            .streams
            .get_mut(end.stream_id as usize)
            .and_then(Option::take)
            .filter(|s| s.publisher_run == Some(end.publisher_run));
        self.totals.streams_ended += 1;
        let (received, missing, windows, discarded) = state.map_or((0, 0, 0, 0), |s| {
            let stats = s.windower.stats();
            (
                s.samples_received,
                s.samples_missing,
                s.windows,
                stats.windows_discarded,
            )
        });
        PredictionsEnd {
            stream: end,
            classifier_run: self.run,
            samples_received: received,
            samples_missing: missing,
            windows_published: windows,
            windows_discarded: discarded,
        }
    }
}

fn stream_state<'a>(
    streams: &'a mut Vec<Option<StreamState>>,
    windower: &WindowerConfig,
    id: u32,
) -> Result<&'a mut StreamState, EngineError> {
    let index = id as usize;
    if index >= MAX_STREAMS {
        return Err(EngineError::TooManyStreams(id));
    }
    if streams.len() <= index {
        streams.resize_with(index + 1, || None);
    }
    Ok(streams[index].get_or_insert_with(|| StreamState::new(windower)))
}

fn record(histogram: &mut Histogram<u64>, value_ns: u64) {
    // The histogram saturates at its highest trackable value instead of failing.
    histogram.saturating_record(value_ns.max(1));
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use common::messages::MAX_CHANNELS;
    use common::segmentation::{ContactSegmenter, ContactSegmenterConfig};
    use terrain_data::synthetic::{FEET, SyntheticConfig, SyntheticStream};

    use super::*;
    use crate::windower::ContactThresholds;

    fn shipped_model() -> TerrainModel {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/haptr2-light.onnx");
        TerrainModel::load(&path, 1).unwrap()
    }

    fn engine() -> ClassifierEngine {
        engine_for(shipped_model())
    }

    fn engine_for(model: TerrainModel) -> ClassifierEngine {
        let windower = WindowerConfig::for_model(model.metadata(), &ContactThresholds::default()).unwrap();
        ClassifierEngine::new(model, windower)
    }

    /// A DTW-KNN model file over windows of a small synthetic campaign, with the shipped
    /// model's channels, classes and normalisation.
    fn classical_model_file() -> std::path::PathBuf {
        use terrain_classical::{Band, ClassicalModel, DtwKnn, write_model};
        let mut meta = shipped_model().metadata().clone();
        meta.model = "dtw-knn".into();
        meta.variant = "band-8".into();
        let mut config = SyntheticConfig::with_seed(5);
        config.walks_per_terrain = [3; 8];
        config.walk_duration_s = (3.0, 3.0);
        let mut train = terrain_data::synthetic::synthetic_dataset(&config)
            .unwrap()
            .dataset
            .train;
        meta.normalisation.normalise(&mut train);
        let shape = (train.window_length(), train.channel_count());
        let knn = DtwKnn::new(
            train.windows.iter().copied().collect(),
            train.labels.clone(),
            shape,
            meta.class_count(),
            3,
            Band::SakoeChiba { radius: 8 },
        )
        .unwrap();
        let path = std::env::temp_dir().join(format!("classifier-dtw-{}.safetensors", std::process::id()));
        std::fs::write(&path, write_model(&ClassicalModel::DtwKnn(knn), &meta)).unwrap();
        path
    }

    #[test]
    fn a_classical_model_file_runs_with_no_code_change() {
        let path = classical_model_file();
        let mut engine = engine_for(TerrainModel::load(&path, 1).unwrap());
        let reference = TerrainModel::load(&path, 1).unwrap();
        let mut segmenters: Vec<ContactSegmenter> = (0..FEET)
            .map(|_| ContactSegmenter::new(ContactSegmenterConfig::synthetic_ft()).unwrap())
            .collect();
        let mut expected = Vec::new();
        let mut predictions = Vec::new();
        for sample in samples(3.0) {
            if let Some(window) = segmenters[sample.stream_id as usize].push(sample.channels()) {
                expected.push(reference.infer(window.values).unwrap());
            }
            if let Some(p) = engine.on_sample(&sample, 7, 1).unwrap() {
                predictions.push(p);
            }
        }
        std::fs::remove_file(&path).unwrap();
        assert!(expected.len() >= 10, "{} contacts", expected.len());
        assert_eq!(predictions.len(), expected.len());
        for (p, e) in predictions.iter().zip(&expected) {
            assert_eq!(usize::from(p.class), e.classes[0]);
            assert_eq!(p.probabilities(), e.probabilities.as_slice());
            // Votes of three neighbours.
            assert!(
                p.probabilities()
                    .iter()
                    .all(|v| [0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0].contains(v))
            );
        }
        assert!(
            predictions
                .iter()
                .all(|p| p.modality_weights == [0.0; MAX_MODALITIES])
        );
        assert_eq!(engine.model().metadata().display_name(), "dtw-knn-band-8");
    }

    fn samples(seconds: f64) -> Vec<SensorSample> {
        let config = SyntheticConfig::with_seed(0);
        let ticks = (seconds * config.sample_rate_hz) as usize;
        let mut out = Vec::new();
        for tick in SyntheticStream::new(&config).unwrap().take(ticks) {
            for (foot, reading) in tick.feet.iter().enumerate() {
                let mut values = [0.0; MAX_CHANNELS];
                values[..6].copy_from_slice(&reading.values);
                out.push(SensorSample {
                    sequence: tick.index,
                    sensor_time_ns: tick.time_ns,
                    publish_time_ns: 0,
                    publisher_run: RunId(1),
                    stream_id: foot as u32,
                    channel_count: 6,
                    values,
                    evaluation_truth: reading.truth,
                });
            }
        }
        out
    }

    #[test]
    fn one_prediction_per_segmented_contact_with_the_models_own_answer() {
        let mut engine = engine();
        let reference_model = shipped_model();
        let mut reference: Vec<ContactSegmenter> = (0..FEET)
            .map(|_| ContactSegmenter::new(ContactSegmenterConfig::synthetic_ft()).unwrap())
            .collect();
        let mut predictions = Vec::new();
        let mut expected = Vec::new();
        for sample in samples(8.0) {
            if let Some(window) = reference[sample.stream_id as usize].push(sample.channels()) {
                let inference = reference_model.infer(window.values).unwrap();
                // The shipped model's MAL over force and torque: 160 steps x 2 weights.
                let weights = inference.modality_weights.unwrap();
                assert_eq!(weights.len(), 160 * 2);
                let mean = |m: usize| weights.iter().skip(m).step_by(2).sum::<f32>() / 160.0;
                expected.push((
                    sample.stream_id,
                    sample.sequence,
                    inference.probabilities,
                    [mean(0), mean(1)],
                ));
            }
            if let Some(p) = engine.on_sample(&sample, 7, 1).unwrap() {
                predictions.push(p);
            }
        }
        assert!(
            expected.len() >= 30,
            "8 s of four trotting feet: {} contacts",
            expected.len()
        );
        assert_eq!(predictions.len(), expected.len());
        for (p, (stream, last, probabilities, weights)) in predictions.iter().zip(&expected) {
            assert_eq!((p.stream_id, p.last_sample_sequence), (*stream, *last));
            for (got, want) in p.modality_weights[..2].iter().zip(weights) {
                assert!(
                    (got - want).abs() < 1e-6,
                    "{:?} against {weights:?}",
                    p.modality_weights
                );
            }
            assert!((p.modality_weights[0] + p.modality_weights[1] - 1.0).abs() < 1e-4);
            assert_eq!(p.modality_weights[2..], [0.0; MAX_MODALITIES - 2]);
            assert_eq!(p.last_sample_sequence - p.first_sample_sequence, 159);
            assert_eq!(p.probabilities(), probabilities.as_slice());
            assert!(p.evaluation_truth.is_stance(), "confirmed inside a true contact");
            assert!(p.inference_end_ns >= p.inference_start_ns);
        }
        let t = engine.totals();
        assert_eq!(
            (t.windows, t.samples_missing, t.publisher_restarts),
            (expected.len() as u64, 0, 0)
        );
        assert_eq!(engine.latency().inference.len(), expected.len() as u64);
    }

    #[test]
    fn a_window_is_announced_as_closing_one_reading_before_it_closes() {
        let mut engine = engine();
        let (mut announced, mut windows, mut unannounced) = (0, 0, 0);
        for sample in samples(8.0) {
            let closing = engine.window_closing();
            announced += u64::from(closing);
            if engine.on_sample(&sample, 7, 1).unwrap().is_some() {
                windows += 1;
                unannounced += u64::from(!closing);
            }
        }
        assert!(windows >= 30, "{windows} windows");
        assert_eq!(unannounced, 0);
        // From a stream's last-but-one reading to its last: at most one reading of each of
        // the four feet in between.
        assert!(
            (windows..=FEET as u64 * windows).contains(&announced),
            "{announced} readings announced a close for {windows} windows"
        );
    }

    #[test]
    fn a_restarted_publisher_starts_the_stream_over_and_gaps_are_counted() {
        let mut engine = engine();
        let stream: Vec<_> = samples(4.0).into_iter().filter(|s| s.stream_id == 0).collect();
        let first_run = stream
            .iter()
            .filter_map(|s| engine.on_sample(s, 1, 0).unwrap())
            .count();
        // The same stream again from another publisher run: numbering restarts at 0, and the
        // predictions name the run.
        let stream: Vec<_> = stream
            .into_iter()
            .map(|s| SensorSample {
                publisher_run: RunId(2),
                ..s
            })
            .collect();
        let second: Vec<_> = stream
            .iter()
            .filter_map(|s| engine.on_sample(s, 2, 0).unwrap())
            .collect();
        assert_eq!(second.len(), first_run);
        assert_eq!(second[0].window_sequence, 0);
        assert!(second.iter().all(|p| p.publisher_run == RunId(2)));
        assert_eq!(engine.totals().publisher_restarts, 1);
        // Skip ten readings: counted, not hidden.
        let mut skipped = *stream.last().unwrap();
        skipped.sequence += 11;
        engine.on_sample(&skipped, 2, 0).unwrap();
        assert_eq!(engine.totals().samples_missing, 10);
        let end_of = |run| EndOfStream {
            samples_sent: 0,
            samples_unheard: 0,
            contacts_announced: 0,
            publish_time_ns: 0,
            publisher_run: run,
            stream_id: 0,
            stream_count: 1,
            ticks_replayed: 0,
            source_ticks: 0,
            end_reason: common::messages::EndReason::SourceEnd as u32,
            reserved: 0,
        };
        let end = engine.on_end(end_of(RunId(2)));
        assert_eq!(
            (end.windows_published, end.samples_missing, end.samples_received),
            (first_run as u64, 10, stream.len() as u64 + 1)
        );
        assert_eq!(end.classifier_run, second[0].classifier_run);
        // The end of a run whose readings this classifier never saw claims none of them.
        engine.on_sample(&stream[0], 2, 0).unwrap();
        let foreign = engine.on_end(end_of(RunId(1)));
        assert_eq!((foreign.samples_received, foreign.windows_published), (0, 0));
    }

    #[test]
    fn a_stream_with_other_channels_is_refused_by_name() {
        let mut engine = engine();
        let mut sample = samples(0.01)[0];
        sample.channel_count = 3;
        let err = engine.on_sample(&sample, 1, 0).unwrap_err().to_string();
        assert!(
            err.contains("3 channels") && err.contains("takes 6") && err.contains("fx, fy, fz"),
            "{err}"
        );
        sample.channel_count = 6;
        sample.stream_id = 1000;
        assert!(matches!(
            engine.on_sample(&sample, 1, 0),
            Err(EngineError::TooManyStreams(1000))
        ));
    }
}
