//! What the far side admits of what comes over Zenoh: any peer on the network can put on a
//! robot's key expressions, so every message is checked before it is recorded or republished,
//! and one that fails is counted by reason and skipped. None ends the far side.
//!
//! The checks: a size bound before parsing; the message's schema; finite values in their
//! ranges (a probability in [0, 1], a stream below [`MAX_STREAMS`], at most [`MAX_CLASSES`]
//! probabilities, integers a JSON reader takes exactly); and order: a stream's windows and
//! readings only move forward in each run, each stream of a run ends once and not before the
//! windows it says it published, and the bridge's counts never go back. What these checks
//! cannot tell is a forgery of what would come next; only the robot's identity can
//! (authenticated transport, docs/bridge.md).

use std::collections::{BTreeMap, BTreeSet};

use common::messages::{EndReason, MAX_CHANNELS, MAX_CLASSES, MAX_MODALITIES, MAX_STREAMS};
use serde::Serialize;

use crate::message::{BridgedEnd, BridgedPrediction, BridgedSample, Health};

/// The longest payload parsed. A prediction is about 1 KB; anything much larger is not one.
pub const MAX_MESSAGE_BYTES: usize = 64 << 10;
/// Window and sequence numbers, and counts, above this are refused: 2^53 - 1 is the largest
/// integer every JSON reader takes exactly (a million readings a second for 285 years).
pub const MAX_COUNT: u64 = (1 << 53) - 1;
/// The longest name (a class, a model) a message may carry.
const MAX_NAME: usize = 64;
/// Runs and streams whose order is followed: the oldest runs are forgotten beyond this, so a
/// peer that invents run ids cannot grow the far side's memory.
const MAX_FOLLOWED: usize = 16 * MAX_STREAMS;

/// Why a message was refused: each a count in `receive.json` and the far side's last line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// Longer than [`MAX_MESSAGE_BYTES`], refused before parsing.
    Oversized,
    /// Not JSON of the message's schema.
    Malformed,
    /// A value outside its range, or a count above [`MAX_COUNT`].
    OutOfRange,
    /// A NaN or an infinity.
    NotFinite,
    /// A window, reading or end already taken, or counts that went back: a message sent
    /// again, or one out of order.
    Replayed,
    /// `bridge republish`: a prediction of another model than its `--model`.
    OtherModel,
    /// `bridge republish`: a class its model does not have.
    UnknownClass,
    /// Put by a peer other than the robot, refused by Zenoh's access control before it
    /// reached the bridge (with mutual TLS; [`crate::access`]).
    AccessControl,
}

/// Refused messages by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Refused {
    pub oversized: u64,
    pub malformed: u64,
    pub out_of_range: u64,
    pub not_finite: u64,
    pub replayed: u64,
    pub other_model: u64,
    pub unknown_class: u64,
    pub access_control: u64,
}

impl Reason {
    pub const ALL: [Reason; 8] = [
        Reason::Oversized,
        Reason::Malformed,
        Reason::OutOfRange,
        Reason::NotFinite,
        Reason::Replayed,
        Reason::OtherModel,
        Reason::UnknownClass,
        Reason::AccessControl,
    ];

    /// Its count's name in [`Refused`].
    pub fn name(self) -> &'static str {
        match self {
            Reason::Oversized => "oversized",
            Reason::Malformed => "malformed",
            Reason::OutOfRange => "out_of_range",
            Reason::NotFinite => "not_finite",
            Reason::Replayed => "replayed",
            Reason::OtherModel => "other_model",
            Reason::UnknownClass => "unknown_class",
            Reason::AccessControl => "access_control",
        }
    }
}

impl Refused {
    fn slot(&mut self, reason: Reason) -> &mut u64 {
        match reason {
            Reason::Oversized => &mut self.oversized,
            Reason::Malformed => &mut self.malformed,
            Reason::OutOfRange => &mut self.out_of_range,
            Reason::NotFinite => &mut self.not_finite,
            Reason::Replayed => &mut self.replayed,
            Reason::OtherModel => &mut self.other_model,
            Reason::UnknownClass => &mut self.unknown_class,
            Reason::AccessControl => &mut self.access_control,
        }
    }

    pub fn count(&mut self, reason: Reason) {
        *self.slot(reason) += 1;
    }

    pub fn of(&self, reason: Reason) -> u64 {
        let mut counts = *self;
        *counts.slot(reason)
    }

    pub fn total(&self) -> u64 {
        Reason::ALL.iter().map(|&r| self.of(r)).sum()
    }

    /// `3 refused (1 not_finite, 2 replayed)`, or nothing when none was.
    pub fn line(&self) -> Option<String> {
        let reasons: Vec<String> = Reason::ALL
            .iter()
            .filter(|&&r| self.of(r) > 0)
            .map(|&r| format!("{} {}", self.of(r), r.name()))
            .collect();
        (!reasons.is_empty()).then(|| format!("{} refused ({})", self.total(), reasons.join(", ")))
    }
}

/// A message refused: why, and what it said.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    pub reason: Reason,
    pub detail: String,
}

impl Refusal {
    pub fn new(reason: Reason, detail: impl Into<String>) -> Self {
        Self {
            reason,
            detail: detail.into(),
        }
    }
}

/// A publisher run, a classifier run and a stream.
type StreamOfRun = (u64, u64, u32);

/// The far side's memory of what it admitted: each stream's last window and reading, the ends
/// taken, the last health.
#[derive(Debug, Default)]
pub struct Admission {
    windows: BTreeMap<StreamOfRun, u64>,
    ended: BTreeSet<StreamOfRun>,
    readings: BTreeMap<(u64, u32), u64>,
    health: Option<Health>,
}

/// Parses `payload` as a `T`, after the size bound.
pub fn parse<T: serde::de::DeserializeOwned>(payload: &[u8]) -> Result<T, Refusal> {
    if payload.len() > MAX_MESSAGE_BYTES {
        return Err(Refusal::new(
            Reason::Oversized,
            format!("{} bytes, at most {MAX_MESSAGE_BYTES} expected", payload.len()),
        ));
    }
    serde_json::from_slice(payload).map_err(|e| Refusal::new(Reason::Malformed, e.to_string()))
}

fn count(field: &str, value: u64) -> Result<(), Refusal> {
    if value > MAX_COUNT {
        return Err(Refusal::new(
            Reason::OutOfRange,
            format!("{field} {value}: at most 2^53 - 1 expected"),
        ));
    }
    Ok(())
}

fn stream(value: u32) -> Result<(), Refusal> {
    if value as usize >= MAX_STREAMS {
        return Err(Refusal::new(
            Reason::OutOfRange,
            format!("stream {value}: below {MAX_STREAMS} expected"),
        ));
    }
    Ok(())
}

fn name(field: &str, value: &str) -> Result<(), Refusal> {
    if value.is_empty() || value.len() > MAX_NAME || value.chars().any(char::is_control) {
        return Err(Refusal::new(
            Reason::OutOfRange,
            format!("{field}: 1 to {MAX_NAME} bytes of printable text expected"),
        ));
    }
    Ok(())
}

/// Values finite and in `range`, `at_most` of them.
fn values(
    field: &str,
    values: &[f32],
    at_most: usize,
    range: std::ops::RangeInclusive<f32>,
) -> Result<(), Refusal> {
    if values.len() > at_most {
        return Err(Refusal::new(
            Reason::OutOfRange,
            format!("{field}: {} values, at most {at_most} expected", values.len()),
        ));
    }
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Refusal::new(Reason::NotFinite, format!("{field}[{i}] is {v}")));
    }
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !range.contains(*v)) {
        return Err(Refusal::new(
            Reason::OutOfRange,
            format!(
                "{field}[{i}] {v}: in [{}, {}] expected",
                range.start(),
                range.end()
            ),
        ));
    }
    Ok(())
}

fn micros(field: &str, value: f64) -> Result<(), Refusal> {
    if !value.is_finite() {
        return Err(Refusal::new(Reason::NotFinite, format!("{field} is {value}")));
    }
    if value < 0.0 {
        return Err(Refusal::new(
            Reason::OutOfRange,
            format!("{field} {value}: not negative expected"),
        ));
    }
    Ok(())
}

/// Keeps at most [`MAX_FOLLOWED`] entries, forgetting those of the oldest runs (run ids are
/// their start times).
fn bound<K: Ord + Clone, V>(followed: &mut BTreeMap<K, V>) {
    while followed.len() > MAX_FOLLOWED {
        followed.pop_first();
    }
}

impl Admission {
    /// Whether a prediction may be taken: after its stream's last one, with values in range.
    /// Nothing is remembered of it until [`Self::took_prediction`].
    pub fn check_prediction(&self, p: &BridgedPrediction) -> Result<(), Refusal> {
        let l = &p.logged;
        stream(l.stream)?;
        for (field, value) in [
            ("window", l.window),
            ("first_sample", l.first_sample),
            ("last_sample", l.last_sample),
        ] {
            count(field, value)?;
        }
        if l.first_sample > l.last_sample {
            return Err(Refusal::new(
                Reason::OutOfRange,
                format!(
                    "first_sample {} after last_sample {}",
                    l.first_sample, l.last_sample
                ),
            ));
        }
        if l.probabilities.is_empty() {
            return Err(Refusal::new(Reason::OutOfRange, "probabilities: none"));
        }
        values("probabilities", &l.probabilities, MAX_CLASSES, 0.0..=1.0)?;
        values("modality_weights", &p.modality_weights, MAX_MODALITIES, 0.0..=1.0)?;
        micros("end_to_end_us", l.end_to_end_us)?;
        micros("inference_us", l.inference_us)?;
        name("class", &l.class)?;
        if let Some(truth) = &l.true_class {
            name("true_class", truth)?;
        }
        name("model", &p.model)?;
        let hex = p.model_digest.len() == 16 && p.model_digest.bytes().all(|b| b.is_ascii_hexdigit());
        if !hex {
            return Err(Refusal::new(
                Reason::OutOfRange,
                "model_digest: 16 hex digits expected",
            ));
        }
        let key = (l.publisher_run, l.classifier_run, l.stream);
        if self.ended.contains(&key) {
            return Err(Refusal::new(
                Reason::Replayed,
                format!("stream {} window {}: after the stream's end", l.stream, l.window),
            ));
        }
        if let Some(&last) = self.windows.get(&key)
            && l.window <= last
        {
            return Err(Refusal::new(
                Reason::Replayed,
                format!(
                    "stream {} window {}: window {last} came already",
                    l.stream, l.window
                ),
            ));
        }
        Ok(())
    }

    /// Remembers a prediction taken: its stream's next window must come after it.
    pub fn took_prediction(&mut self, p: &BridgedPrediction) {
        let l = &p.logged;
        self.windows
            .insert((l.publisher_run, l.classifier_run, l.stream), l.window);
        bound(&mut self.windows);
    }

    /// Whether an end may be taken: a stream's first, counting at least the windows that came.
    pub fn check_end(&self, e: &BridgedEnd) -> Result<(), Refusal> {
        stream(e.stream)?;
        if e.stream_count == 0 || e.stream_count as usize > MAX_STREAMS || e.stream >= e.stream_count {
            return Err(Refusal::new(
                Reason::OutOfRange,
                format!(
                    "stream {} of stream_count {}: 1 to {MAX_STREAMS} streams, the stream among them, expected",
                    e.stream, e.stream_count
                ),
            ));
        }
        for (field, value) in [
            ("samples_sent", e.samples_sent),
            ("samples_unheard", e.samples_unheard),
            ("contacts_announced", e.contacts_announced),
            ("samples_received", e.samples_received),
            ("samples_missing", e.samples_missing),
            ("windows_published", e.windows_published),
            ("windows_discarded", e.windows_discarded),
            ("ticks_replayed", e.ticks_replayed),
            ("source_ticks", e.source_ticks),
        ] {
            count(field, value)?;
        }
        if EndReason::from_code(e.end_reason).is_none() {
            return Err(Refusal::new(
                Reason::OutOfRange,
                format!(
                    "stream {}: end_reason {}: 0 to {} expected",
                    e.stream,
                    e.end_reason,
                    EndReason::ALL.len() - 1
                ),
            ));
        }
        let key = (e.publisher_run, e.classifier_run, e.stream);
        if self.ended.contains(&key) {
            return Err(Refusal::new(
                Reason::Replayed,
                format!("stream {}: ended already", e.stream),
            ));
        }
        if let Some(&last) = self.windows.get(&key)
            && e.windows_published <= last
        {
            return Err(Refusal::new(
                Reason::OutOfRange,
                format!(
                    "stream {}: windows_published {} but window {last} came",
                    e.stream, e.windows_published
                ),
            ));
        }
        Ok(())
    }

    /// Remembers an end taken: nothing more of its stream and run is.
    pub fn took_end(&mut self, e: &BridgedEnd) {
        let key = (e.publisher_run, e.classifier_run, e.stream);
        self.windows.remove(&key);
        self.ended.insert(key);
        while self.ended.len() > MAX_FOLLOWED {
            self.ended.pop_first();
        }
    }

    /// Whether a reading may be taken: after its stream's last one, with finite values.
    pub fn check_reading(&self, r: &BridgedSample) -> Result<(), Refusal> {
        stream(r.stream)?;
        count("sequence", r.sequence)?;
        values("values", &r.values, MAX_CHANNELS, f32::MIN..=f32::MAX)?;
        let key = (r.publisher_run, r.stream);
        if let Some(&last) = self.readings.get(&key)
            && r.sequence <= last
        {
            return Err(Refusal::new(
                Reason::Replayed,
                format!(
                    "stream {} reading {}: reading {last} came already",
                    r.stream, r.sequence
                ),
            ));
        }
        Ok(())
    }

    pub fn took_reading(&mut self, r: &BridgedSample) {
        self.readings.insert((r.publisher_run, r.stream), r.sequence);
        bound(&mut self.readings);
    }

    /// Whether a health message may be taken: its counts not below the last one's.
    pub fn check_health(&self, h: &Health) -> Result<(), Refusal> {
        let counts = |h: &Health| {
            [
                h.uptime_s,
                h.received,
                h.forwarded,
                h.dropped,
                h.overwritten,
                h.ends_forwarded,
                h.ends_dropped,
                h.samples_received,
                h.samples_forwarded,
                h.samples_dropped,
                h.samples_overwritten,
            ]
        };
        if let Some(&value) = counts(h).iter().find(|&&v| v > MAX_COUNT) {
            return Err(Refusal::new(Reason::OutOfRange, format!("a count of {value}")));
        }
        if let Some(last) = &self.health {
            if last.last {
                return Err(Refusal::new(Reason::Replayed, "after the bridge's last message"));
            }
            if counts(h)
                .iter()
                .zip(counts(last))
                .any(|(now, before)| *now < before)
            {
                return Err(Refusal::new(
                    Reason::Replayed,
                    "counts below the last health message's",
                ));
            }
        }
        Ok(())
    }

    pub fn took_health(&mut self, h: &Health) {
        self.health = Some(*h);
    }

    /// Checks a message and, when it passes, remembers it as taken: what the far side does
    /// with messages it hands on without a say of its own.
    pub fn admit<T>(
        &mut self,
        message: &T,
        check: fn(&Self, &T) -> Result<(), Refusal>,
        took: fn(&mut Self, &T),
    ) -> Result<(), Refusal> {
        check(self, message)?;
        took(self, message);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::messages::{GroundTruth, ModelId, Prediction, RunId};

    fn prediction(stream: u32, window: u64) -> BridgedPrediction {
        let mut probabilities = [0.0; MAX_CLASSES];
        probabilities[..2].copy_from_slice(&[0.25, 0.75]);
        let p = Prediction {
            window_sequence: window,
            first_sample_sequence: 10 * window,
            last_sample_sequence: 10 * window + 9,
            last_sample_publish_ns: 1_000,
            last_sample_receive_ns: 1_100,
            inference_start_ns: 1_200,
            inference_end_ns: 1_500,
            publish_time_ns: 1_600,
            publisher_run: RunId(5),
            classifier_run: RunId(6),
            model: ModelId::new("haptr2-light", 0xfedc_ba98_7654_3210),
            stream_id: stream,
            class: 1,
            class_count: 2,
            evaluation_truth: GroundTruth::stance(0, 3),
            probabilities,
            modality_weights: [0.0; MAX_MODALITIES],
            engine: 1,
            reserved: 0,
        };
        BridgedPrediction::new(&p, &["sand".to_owned(), "grass".to_owned()], 2, 1_700)
    }

    fn end(stream: u32, windows_published: u64) -> BridgedEnd {
        BridgedEnd {
            publisher_run: 5,
            stream,
            stream_count: 4,
            samples_sent: 100,
            samples_unheard: 0,
            contacts_announced: 3,
            publisher_end_ns: 2_000,
            classifier_run: 6,
            samples_received: 100,
            samples_missing: 0,
            windows_published,
            windows_discarded: 0,
            ticks_replayed: 100,
            source_ticks: 100,
            end_reason: 0,
        }
    }

    /// Checked and taken at once, as the feed does when its handler takes the message.
    impl Admission {
        fn prediction(&mut self, p: &BridgedPrediction) -> Result<(), Refusal> {
            self.admit(p, Self::check_prediction, Self::took_prediction)
        }
        fn end(&mut self, e: &BridgedEnd) -> Result<(), Refusal> {
            self.admit(e, Self::check_end, Self::took_end)
        }
        fn reading(&mut self, r: &BridgedSample) -> Result<(), Refusal> {
            self.admit(r, Self::check_reading, Self::took_reading)
        }
        fn health(&mut self, h: &Health) -> Result<(), Refusal> {
            self.admit(h, Self::check_health, Self::took_health)
        }
    }

    fn why(outcome: Result<(), Refusal>) -> Reason {
        outcome.unwrap_err().reason
    }

    #[test]
    fn a_streams_windows_move_forward_and_end_once() {
        let mut a = Admission::default();
        assert_eq!(a.prediction(&prediction(0, 0)), Ok(()));
        assert_eq!(a.prediction(&prediction(1, 0)), Ok(()));
        assert_eq!(a.prediction(&prediction(0, 2)), Ok(()));
        // Sent again, or out of order.
        assert_eq!(why(a.prediction(&prediction(0, 2))), Reason::Replayed);
        assert_eq!(why(a.prediction(&prediction(0, 1))), Reason::Replayed);
        // An end that counts fewer windows than came.
        assert_eq!(why(a.end(&end(0, 2))), Reason::OutOfRange);
        assert_eq!(a.end(&end(0, 3)), Ok(()));
        assert_eq!(why(a.end(&end(0, 3))), Reason::Replayed);
        assert_eq!(why(a.prediction(&prediction(0, 3))), Reason::Replayed);
        // Checked but not taken (refused downstream): nothing is remembered of it.
        assert_eq!(a.check_prediction(&prediction(1, 9)), Ok(()));
        assert_eq!(a.prediction(&prediction(1, 1)), Ok(()));
        // Another classifier run of the same stream is its own.
        let mut restarted = prediction(0, 0);
        restarted.logged.classifier_run = 7;
        assert_eq!(a.prediction(&restarted), Ok(()));
    }

    #[test]
    fn values_out_of_range_or_not_finite_are_refused_by_reason() {
        let mut a = Admission::default();
        let edit = |change: fn(&mut BridgedPrediction)| {
            let mut p = prediction(0, 0);
            change(&mut p);
            p
        };
        type Edit = fn(&mut BridgedPrediction);
        let cases: [(Edit, Reason); 11] = [
            (|p| p.logged.window = u64::MAX, Reason::OutOfRange),
            (|p| p.logged.stream = 64, Reason::OutOfRange),
            (|p| p.logged.probabilities[0] = f32::NAN, Reason::NotFinite),
            (|p| p.logged.probabilities[0] = 1e30, Reason::OutOfRange),
            (|p| p.logged.probabilities = vec![0.0; 17], Reason::OutOfRange),
            (|p| p.logged.probabilities.clear(), Reason::OutOfRange),
            (|p| p.modality_weights = vec![f32::INFINITY], Reason::NotFinite),
            (|p| p.logged.end_to_end_us = -1.0, Reason::OutOfRange),
            (|p| p.logged.class = "x".repeat(65), Reason::OutOfRange),
            (|p| p.model_digest = "not hex".into(), Reason::OutOfRange),
            (
                |p| p.logged.first_sample = p.logged.last_sample + 1,
                Reason::OutOfRange,
            ),
        ];
        for (change, reason) in cases {
            assert_eq!(why(a.prediction(&edit(change))), reason);
        }
        // None of them was taken: the stream's first window is still to come.
        assert_eq!(a.prediction(&prediction(0, 0)), Ok(()));
        let mut e = end(4, 1);
        assert_eq!(why(a.end(&e)), Reason::OutOfRange);
        e.stream_count = 65;
        assert_eq!(why(a.end(&e)), Reason::OutOfRange);
        let mut e = end(1, 1);
        e.end_reason = 5;
        assert_eq!(why(a.end(&e)), Reason::OutOfRange);
        e.end_reason = EndReason::CutShort as u32;
        assert_eq!(a.end(&e), Ok(()));
    }

    #[test]
    fn health_never_goes_back_and_nothing_follows_the_last() {
        let mut a = Admission::default();
        let h = |received, last| Health {
            received,
            forwarded: received,
            last,
            ..Health::default()
        };
        assert_eq!(a.health(&h(10, false)), Ok(()));
        assert_eq!(why(a.health(&h(9, true))), Reason::Replayed);
        assert_eq!(a.health(&h(12, true)), Ok(()));
        assert_eq!(why(a.health(&h(13, false))), Reason::Replayed);
    }

    #[test]
    fn readings_move_forward_and_memory_is_bounded() {
        let mut a = Admission::default();
        let reading = |publisher_run, sequence| BridgedSample {
            publisher_run,
            stream: 0,
            sequence,
            sensor_time_ns: 0,
            publish_time_ns: 0,
            values: vec![1.0, -2.0],
        };
        assert_eq!(a.reading(&reading(1, 0)), Ok(()));
        assert_eq!(why(a.reading(&reading(1, 0))), Reason::Replayed);
        let mut nan = reading(1, 1);
        nan.values[1] = f32::NAN;
        assert_eq!(why(a.reading(&nan)), Reason::NotFinite);
        // Invented runs: the oldest are forgotten, the memory stays bounded.
        for run in 2..5_000 {
            assert_eq!(a.reading(&reading(run, 0)), Ok(()));
        }
        assert_eq!(a.readings.len(), MAX_FOLLOWED);
        for window in 0..5_000 {
            let mut p = prediction(0, 0);
            p.logged.publisher_run = window;
            assert_eq!(a.prediction(&p), Ok(()));
        }
        assert_eq!(a.windows.len(), MAX_FOLLOWED);
    }

    #[test]
    fn a_payload_is_bounded_before_it_is_parsed() {
        let big = vec![b' '; MAX_MESSAGE_BYTES + 1];
        assert_eq!(why(parse::<Health>(&big).map(|_| ())), Reason::Oversized);
        assert_eq!(
            why(parse::<Health>(b"{\"last\": true}").map(|_| ())),
            Reason::Malformed
        );
        let line = Refused {
            replayed: 2,
            not_finite: 1,
            ..Refused::default()
        }
        .line();
        assert_eq!(line.as_deref(), Some("3 refused (1 not_finite, 2 replayed)"));
        assert_eq!(Refused::default().line(), None);
    }
}
