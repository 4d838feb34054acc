//! What the recorder accumulates from the predictions as they arrive, and the [`RunReport`] it
//! makes of them at the end of the run.

use std::collections::BTreeMap;

use common::dataset::Windowing;
use common::engine::Engine;
use common::messages::{GroundTruth, ModelId, Prediction, PredictionsEnd, RunId};
use common::metrics::{ClassificationReport, ConfusionMatrix, LatencySummary, latency_histogram};
use common::run_report::{ContactAccount, LatencyReport, ModalityWeight, RunReport, StreamAccount};
use hdrhistogram::Histogram;

use crate::contact_tally::ContactTally;
use crate::publisher_runs::PublisherRuns;

/// Why a prediction cannot be scored against this report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(
        "a prediction comes from model {got} ({got_digest:016x}) but the recorder names the classes of {expected} ({expected_digest:016x}): give the classifier's --model"
    )]
    WrongModel {
        got: String,
        got_digest: u64,
        expected: String,
        expected_digest: u64,
    },
    #[error("a prediction has class {class} but the model has {classes} classes")]
    ClassOutOfRange { class: u16, classes: usize },
}

/// Everything the recorder accumulates.
pub struct RunAccumulator {
    model: ModelId,
    classes: Vec<String>,
    confusion: ConfusionMatrix,
    received: u64,
    unscored: u64,
    contacts: ContactTally,
    false_windows: u64,
    runs: PublisherRuns,
    windowing: Windowing,
    end_to_end: Histogram<u64>,
    transport: Histogram<u64>,
    wait: Histogram<u64>,
    inference: Histogram<u64>,
    publish: Histogram<u64>,
    prediction_transport: Histogram<u64>,
    lag: Histogram<u64>,
    /// The model's modalities when it has a Modality Attention Layer, and the sums of their
    /// weights over the predictions received.
    attention: Vec<(String, f64)>,
    /// Predictions per engine code they carry.
    engines: BTreeMap<u32, u64>,
}

fn record(h: &mut Histogram<u64>, from_ns: u64, to_ns: u64) {
    h.saturating_record(to_ns.saturating_sub(from_ns).max(1));
}

impl RunAccumulator {
    /// `started`: when the recorder started (predictions of a run that began earlier may have
    /// gone before it listened).
    pub fn new(model: ModelId, classes: Vec<String>, windowing: Windowing, started: RunId) -> Self {
        Self {
            model,
            windowing,
            confusion: ConfusionMatrix::new(classes.len()),
            classes,
            received: 0,
            unscored: 0,
            contacts: ContactTally::default(),
            false_windows: 0,
            runs: PublisherRuns::new(started),
            end_to_end: latency_histogram(),
            transport: latency_histogram(),
            wait: latency_histogram(),
            inference: latency_histogram(),
            publish: latency_histogram(),
            prediction_transport: latency_histogram(),
            lag: latency_histogram(),
            attention: Vec::new(),
            engines: BTreeMap::new(),
        }
    }

    /// Averages the attention weights the predictions carry for these modalities (a model
    /// with a Modality Attention Layer).
    pub fn with_modality_attention(mut self, modalities: Vec<String>) -> Self {
        self.attention = modalities.into_iter().map(|m| (m, 0.0)).collect();
        self
    }

    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    pub fn received(&self) -> u64 {
        self.received
    }

    #[expect(
        clippy::expect_used,
        reason = "both classes are checked against the class count above"
    )]
    pub fn add(&mut self, p: &Prediction, receive_ns: u64) -> Result<(), ReportError> {
        if p.model != self.model {
            return Err(ReportError::WrongModel {
                got: p.model.name().to_owned(),
                got_digest: p.model.digest,
                expected: self.model.name().to_owned(),
                expected_digest: self.model.digest,
            });
        }
        if usize::from(p.class) >= self.classes.len() {
            return Err(ReportError::ClassOutOfRange {
                class: p.class,
                classes: self.classes.len(),
            });
        }
        self.received += 1;
        self.runs.add(p);
        *self.engines.entry(p.engine).or_default() += 1;
        let truth = p.evaluation_truth;
        if truth.terrain == GroundTruth::NO_TERRAIN || usize::from(truth.terrain) >= self.classes.len() {
            self.unscored += 1;
        } else {
            self.confusion
                .record(usize::from(truth.terrain), usize::from(p.class))
                .expect("both classes were checked against the class count");
        }
        if truth.is_stance() {
            self.contacts.add(p.publisher_run, p.stream_id, truth.contact);
        } else {
            self.false_windows += 1;
        }
        record(&mut self.end_to_end, p.last_sample_publish_ns, receive_ns);
        record(
            &mut self.transport,
            p.last_sample_publish_ns,
            p.last_sample_receive_ns,
        );
        record(&mut self.wait, p.last_sample_receive_ns, p.inference_start_ns);
        record(&mut self.inference, p.inference_start_ns, p.inference_end_ns);
        record(&mut self.publish, p.inference_end_ns, p.publish_time_ns);
        record(&mut self.prediction_transport, p.publish_time_ns, receive_ns);
        record(&mut self.lag, p.last_sample_publish_ns, p.inference_end_ns);
        for ((_, sum), weight) in self.attention.iter_mut().zip(p.modality_weights) {
            *sum += f64::from(weight);
        }
        Ok(())
    }

    /// Records a stream's end; returns whether every stream of the latest publisher run has
    /// ended (the recorder's work is done).
    pub fn end(&mut self, end: PredictionsEnd) -> bool {
        self.runs.end(end);
        self.runs.latest_run_ended()
    }

    fn engine_names(&self) -> String {
        if self.engines.is_empty() {
            return "none".into();
        }
        let name = |code: u32| {
            Engine::from_code(code).map_or_else(|| format!("unknown ({code})"), |e| e.to_string())
        };
        self.engines
            .keys()
            .map(|&c| name(c))
            .collect::<Vec<_>>()
            .join(", ")
    }

    pub fn report(&self) -> RunReport {
        let (publisher_runs, incomplete) = self.runs.accounts();
        let streams = || publisher_runs.iter().flat_map(|r| &r.streams);
        let sum = |f: fn(&StreamAccount) -> u64| streams().map(f).sum::<u64>();
        let windows_expected = sum(|s| s.windows_expected);
        let windows_published = sum(|s| s.windows_published);
        let found = self.contacts.found();
        let s = LatencySummary::from_nanos;
        let mut report = RunReport {
            model: self.model.name().to_owned(),
            model_digest: self.model.digest_hex(),
            engine: self.engine_names(),
            complete: incomplete.is_empty(),
            incomplete,
            end_reason: String::new(),
            streams: self.runs.stream_count(),
            windowing: self.windowing,
            classification: ClassificationReport::new(&self.classes, &self.confusion),
            windows_expected,
            windows_published,
            predictions_received: self.received,
            lost: sum(|s| s.lost),
            unscored: self.unscored,
            contacts: ContactAccount {
                found,
                missed: windows_expected.saturating_sub(found),
                false_windows: self.false_windows,
                duplicate_windows: self.contacts.duplicate_windows(),
            },
            samples_sent: sum(|s| s.samples_sent),
            samples_received_by_classifier: sum(|s| s.samples_received),
            samples_missing: sum(|s| s.samples_missing),
            samples_unheard: sum(|s| s.samples_unheard),
            samples_to_stopped_classifier: sum(|s| s.samples_to_stopped_classifier),
            predictions_from_stopped_classifiers: sum(|s| s.predictions_from_stopped_classifiers),
            windows_before_recorder: sum(|s| s.windows_before_recorder),
            windows_discarded: sum(|s| s.windows_discarded),
            latency_us: LatencyReport {
                end_to_end: s(&self.end_to_end),
                transport: s(&self.transport),
                wait: s(&self.wait),
                inference: s(&self.inference),
                publish: s(&self.publish),
                prediction_transport: s(&self.prediction_transport),
                lag: s(&self.lag),
            },
            modality_weights: self
                .attention
                .iter()
                .map(|(modality, sum)| ModalityWeight {
                    modality: modality.clone(),
                    mean: sum / self.received.max(1) as f64,
                })
                .collect(),
            publisher_runs,
        };
        report.end_reason = report.end_reasons();
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::messages::{EndOfStream, MAX_CLASSES};

    fn prediction(stream: u32, class: u16, truth: GroundTruth, model: ModelId) -> Prediction {
        Prediction {
            window_sequence: 0,
            first_sample_sequence: 0,
            last_sample_sequence: 159,
            last_sample_publish_ns: 1_000,
            last_sample_receive_ns: 3_000,
            inference_start_ns: 4_000,
            inference_end_ns: 1_004_000,
            publish_time_ns: 1_005_000,
            publisher_run: RunId(1),
            classifier_run: RunId(2),
            model,
            stream_id: stream,
            class,
            class_count: 2,
            evaluation_truth: truth,
            probabilities: [0.5; MAX_CLASSES],
            modality_weights: [0.75, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            engine: common::engine::Engine::Native.code(),
            reserved: 0,
        }
    }

    fn end(stream: u32, contacts: u64, windows: u64) -> PredictionsEnd {
        PredictionsEnd {
            stream: EndOfStream {
                samples_sent: 1000,
                samples_unheard: 0,
                contacts_announced: contacts,
                publish_time_ns: 0,
                publisher_run: RunId(1),
                stream_id: stream,
                stream_count: 2,
                ticks_replayed: 0,
                source_ticks: 0,
                end_reason: common::messages::EndReason::SourceEnd as u32,
                reserved: 0,
            },
            classifier_run: RunId(2),
            samples_received: 1000,
            samples_missing: 0,
            windows_published: windows,
            windows_discarded: 0,
        }
    }

    #[test]
    fn the_report_names_the_engines_its_predictions_came_from() {
        let model = ModelId::new("m", 9);
        let mut run = RunAccumulator::new(
            model,
            vec!["sand".into(), "tiles".into()],
            Windowing::Contact,
            RunId(0),
        );
        assert_eq!(run.report().engine, "none");
        run.add(&prediction(0, 0, GroundTruth::stance(0, 1), model), 2_000_000)
            .unwrap();
        assert_eq!(run.report().engine, "native");
        assert!(
            run.report()
                .to_markdown()
                .starts_with("# Run report: m (0000000000000009), native engine")
        );
        // A classifier restarted on another engine: both are named.
        let mut on_tract = prediction(0, 1, GroundTruth::stance(0, 2), model);
        on_tract.engine = Engine::Tract.code();
        run.add(&on_tract, 2_000_000).unwrap();
        assert_eq!(run.report().engine, "native, tract");
        let json = serde_json::to_value(run.report()).unwrap();
        assert_eq!(json["engine"], "native, tract");
    }

    #[test]
    fn accounts_for_every_window_and_scores_against_the_truth() {
        let model = ModelId::new("m", 9);
        let mut run = RunAccumulator::new(
            model,
            vec!["sand".into(), "tiles".into()],
            Windowing::Contact,
            RunId(0),
        )
        .with_modality_attention(vec!["force".into(), "torque".into()]);
        // Stream 0: contacts 1 and 2, contact 2 twice; stream 1: one false window.
        run.add(&prediction(0, 0, GroundTruth::stance(0, 1), model), 2_000_000)
            .unwrap();
        run.add(&prediction(0, 1, GroundTruth::stance(0, 2), model), 2_000_000)
            .unwrap();
        run.add(&prediction(0, 0, GroundTruth::stance(0, 2), model), 2_000_000)
            .unwrap();
        run.add(&prediction(1, 1, GroundTruth::swing(1), model), 2_000_000)
            .unwrap();
        assert!(!run.end(end(0, 3, 3)));
        assert!(run.end(end(1, 1, 2)));
        let r = run.report();
        // Stream 1 published two windows and one arrived.
        assert!(!r.complete);
        assert_eq!(r.incomplete, ["publisher run 1 stream 1: 1 windows lost"]);
        assert_eq!(r.classification.accuracy, Some(0.75));
        assert_eq!(r.classification.acc_min, Some(2.0 / 3.0));
        assert_eq!(r.classification.acc_min_class.as_deref(), Some("sand"));
        assert_eq!(r.classification.confusion, vec![vec![2, 1], vec![0, 1]]);
        let weights: Vec<(&str, f64)> = r
            .modality_weights
            .iter()
            .map(|w| (w.modality.as_str(), w.mean))
            .collect();
        assert_eq!(weights, [("force", 0.75), ("torque", 0.25)]);
        assert!(r.to_markdown().contains("| force | 0.750 |"));
        assert_eq!(
            (
                r.windows_expected,
                r.windows_published,
                r.predictions_received,
                r.lost
            ),
            (4, 5, 4, 1)
        );
        assert_eq!(
            r.contacts,
            ContactAccount {
                found: 2,
                missed: 2,
                false_windows: 1,
                duplicate_windows: 1
            }
        );
        assert_eq!(r.latency_us.end_to_end.count, 4);
        // 1 us -> 2 ms, at 3 significant digits.
        assert!((r.latency_us.end_to_end.p50 - 1999.0).abs() < 2.0);
        assert!((r.latency_us.inference.p50 - 1000.0).abs() < 1.0);
        // Published at 1 us, inferred at 1004 us.
        assert!((r.latency_us.lag.p50 - 1003.0).abs() < 1.0);
        let json: serde_json::Value = serde_json::to_value(&r).unwrap();
        for key in [
            "accuracy",
            "acc_min",
            "acc_min_class",
            "classes",
            "per_class_recall",
            "confusion",
            "windows_expected",
            "predictions_received",
            "lost",
        ] {
            assert!(json.get(key).is_some(), "{key}");
        }
        for stage in ["inference", "end_to_end", "transport"] {
            for p in ["p50", "p90", "p99", "p999", "max", "count"] {
                assert!(json["latency_us"][stage].get(p).is_some(), "{stage}.{p}");
            }
        }
        assert!(r.to_markdown().contains("| lost | 1 |"));
        assert!(r.to_markdown().contains("| contacts found |"));
    }

    #[test]
    fn a_report_that_cannot_be_written_names_its_file() {
        let report = RunAccumulator::new(
            ModelId::new("m", 1),
            vec!["a".into(), "b".into()],
            Windowing::Contact,
            RunId(0),
        )
        .report();
        let dir = std::path::Path::new("/nonexistent/run");
        let error = report.write(dir).unwrap_err();
        assert_eq!(error.path, dir.join("report.json.tmp"));
        assert_eq!(
            error.to_string(),
            "/nonexistent/run/report.json.tmp: cannot create it: No such file or directory (os error 2)"
        );
    }

    #[test]
    fn sliding_window_reports_leave_out_the_contact_accounting() {
        let model = ModelId::new("m", 9);
        let mut run = RunAccumulator::new(
            model,
            vec!["sand".into(), "tiles".into()],
            Windowing::Sliding { hop: 10 },
            RunId(0),
        );
        run.add(&prediction(0, 1, GroundTruth::stance(1, 0), model), 5)
            .unwrap();
        let markdown = run.report().to_markdown();
        assert!(
            markdown.contains("Sliding windows every 10 readings"),
            "{markdown}"
        );
        assert!(
            !markdown.contains("contacts found") && !markdown.contains("windows_expected"),
            "{markdown}"
        );
        assert!(markdown.contains("| predictions_received | 1 |"), "{markdown}");
        assert_eq!(
            serde_json::to_value(run.report()).unwrap()["windowing"]["kind"],
            "sliding"
        );
    }

    #[test]
    fn predictions_of_another_model_are_refused() {
        let mut run = RunAccumulator::new(
            ModelId::new("m", 9),
            vec!["sand".into(), "tiles".into()],
            Windowing::Contact,
            RunId(0),
        );
        let other = prediction(0, 0, GroundTruth::stance(0, 1), ModelId::new("m", 10));
        assert!(matches!(run.add(&other, 0), Err(ReportError::WrongModel { .. })));
        let out_of_range = prediction(0, 5, GroundTruth::stance(0, 1), ModelId::new("m", 9));
        assert!(matches!(
            run.add(&out_of_range, 0),
            Err(ReportError::ClassOutOfRange { .. })
        ));
    }
}
