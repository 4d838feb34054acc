//! The account of every publisher run and every stream in it: what the publisher sent, what
//! the classifier that ended the stream received and published, what reached this recorder, and
//! why the rest did not (no classifier connected, a classifier that stopped before the end,
//! sequence gaps, windows published before this recorder started, windows lost).
//!
//! Predictions and ends name their publisher run and their classifier run
//! ([`common::messages::RunId`]), so that a restarted publisher's runs are reported apart and a
//! restarted classifier's predictions are told from its successor's. A stream's counts close
//! only when every reading sent went to the classifier that ended the stream and every window it
//! published was received; the report is complete only when every stream of every run closes.

use std::collections::BTreeMap;

use common::messages::{Prediction, PredictionsEnd, RunId};
use common::run_report::{PublisherRunAccount, StreamAccount};

/// Predictions of one classifier run received for one stream.
#[derive(Debug, Clone, Copy)]
struct Received {
    count: u64,
    /// The lowest window sequence received: the windows before it were published before this
    /// recorder started, when it started after the run.
    first_window: u64,
}

#[derive(Debug, Default)]
struct StreamTally {
    classifiers: BTreeMap<RunId, Received>,
    end: Option<PredictionsEnd>,
}

#[derive(Debug, Default)]
struct RunTally {
    /// Streams the run has, from the first end that arrived.
    stream_count: Option<u32>,
    streams: BTreeMap<u32, StreamTally>,
}

/// Every publisher run the recorder has heard of, by run.
#[derive(Debug)]
pub struct PublisherRuns {
    recorder_start: RunId,
    runs: BTreeMap<RunId, RunTally>,
}

impl PublisherRuns {
    /// `recorder_start`: when this recorder started; windows of a run that began earlier may
    /// have been published before it listened.
    pub fn new(recorder_start: RunId) -> Self {
        Self {
            recorder_start,
            runs: BTreeMap::new(),
        }
    }

    fn stream(&mut self, run: RunId, stream: u32) -> &mut StreamTally {
        self.runs
            .entry(run)
            .or_default()
            .streams
            .entry(stream)
            .or_default()
    }

    pub fn add(&mut self, p: &Prediction) {
        self.stream(p.publisher_run, p.stream_id)
            .classifiers
            .entry(p.classifier_run)
            .and_modify(|r| {
                r.count += 1;
                r.first_window = r.first_window.min(p.window_sequence);
            })
            .or_insert(Received {
                count: 1,
                first_window: p.window_sequence,
            });
    }

    pub fn end(&mut self, end: PredictionsEnd) {
        let run = end.stream.publisher_run;
        self.runs.entry(run).or_default().stream_count = Some(end.stream.stream_count);
        self.stream(run, end.stream.stream_id).end = Some(end);
    }

    /// Every stream of the latest publisher run has ended: the recorder's work is done.
    pub fn latest_run_ended(&self) -> bool {
        self.runs.values().next_back().is_some_and(|run| {
            run.stream_count
                .is_some_and(|n| run.streams.values().filter(|s| s.end.is_some()).count() >= n as usize)
        })
    }

    /// The latest run's stream count (0 before any end).
    pub fn stream_count(&self) -> u32 {
        self.runs
            .values()
            .next_back()
            .and_then(|r| r.stream_count)
            .unwrap_or(0)
    }

    /// The account of every run, and why the report is incomplete (empty when every count
    /// closes).
    pub fn accounts(&self) -> (Vec<PublisherRunAccount>, Vec<String>) {
        let mut incomplete = Vec::new();
        if self.runs.is_empty() {
            incomplete
                .push("no publisher run was seen: no prediction and no end of stream arrived".to_owned());
        }
        let accounts = self
            .runs
            .iter()
            .map(|(&run, tally)| {
                let late = self.recorder_start > run;
                let streams: Vec<StreamAccount> = tally
                    .streams
                    .iter()
                    .map(|(&stream, s)| {
                        let account = stream_account(run, stream, s, late);
                        incomplete.extend(
                            account
                                .shortfalls()
                                .into_iter()
                                .map(|why| format!("publisher run {} stream {stream}: {why}", run.0)),
                        );
                        account
                    })
                    .collect();
                let ended = streams.iter().filter(|s| s.ended).count();
                match tally.stream_count {
                    Some(n) if (n as usize) > ended => incomplete.push(format!(
                        "publisher run {}: {} of its {n} streams did not end",
                        run.0,
                        n as usize - ended
                    )),
                    _ => {}
                }
                let ends = || tally.streams.values().filter_map(|s| s.end);
                PublisherRunAccount {
                    run: run.0,
                    stream_count: tally.stream_count,
                    ticks_replayed: ends().map(|e| e.stream.ticks_replayed).max(),
                    source_ticks: ends().map(|e| e.stream.source_ticks).max().filter(|&t| t > 0),
                    recorder_started_after_s: late.then(|| (self.recorder_start.0 - run.0) as f64 / 1e9),
                    streams,
                }
            })
            .collect();
        (accounts, incomplete)
    }
}

fn stream_account(run: RunId, stream: u32, tally: &StreamTally, recorder_late: bool) -> StreamAccount {
    let predictions_received = tally.classifiers.values().map(|r| r.count).sum();
    let Some(end) = tally.end else {
        return StreamAccount {
            publisher_run: run.0,
            stream,
            ended: false,
            predictions_received,
            predictions_from_stopped_classifiers: predictions_received,
            ..StreamAccount::default()
        };
    };
    let from_ender = tally.classifiers.get(&end.classifier_run).copied();
    let received_from_ender = from_ender.map_or(0, |r| r.count);
    // Windows before the first one received were published before this recorder listened,
    // if it started after the run; otherwise they are lost like any other.
    let windows_before_recorder = if recorder_late {
        from_ender.map_or(end.windows_published, |r| {
            r.first_window.min(end.windows_published)
        })
    } else {
        0
    };
    let sent = end.stream.samples_sent;
    let accounted = end.stream.samples_unheard + end.samples_received + end.samples_missing;
    StreamAccount {
        publisher_run: run.0,
        stream,
        ended: true,
        end_reason: Some(
            end.stream
                .end_reason()
                .map_or_else(|code| format!("unknown ({code})"), |r| r.name().to_owned()),
        ),
        samples_sent: sent,
        samples_unheard: end.stream.samples_unheard,
        samples_received: end.samples_received,
        samples_missing: end.samples_missing,
        samples_to_stopped_classifier: sent.saturating_sub(accounted),
        windows_expected: end.stream.contacts_announced,
        windows_published: end.windows_published,
        windows_discarded: end.windows_discarded,
        predictions_received,
        predictions_from_stopped_classifiers: predictions_received - received_from_ender,
        windows_before_recorder,
        lost: end
            .windows_published
            .saturating_sub(received_from_ender + windows_before_recorder),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::messages::{EndOfStream, GroundTruth, MAX_CLASSES, MAX_MODALITIES, ModelId};

    fn prediction(publisher: u64, classifier: u64, window: u64) -> Prediction {
        Prediction {
            window_sequence: window,
            first_sample_sequence: 0,
            last_sample_sequence: 0,
            last_sample_publish_ns: 0,
            last_sample_receive_ns: 0,
            inference_start_ns: 0,
            inference_end_ns: 0,
            publish_time_ns: 0,
            publisher_run: RunId(publisher),
            classifier_run: RunId(classifier),
            model: ModelId::new("m", 1),
            stream_id: 0,
            class: 0,
            class_count: 2,
            evaluation_truth: GroundTruth::UNKNOWN,
            probabilities: [0.0; MAX_CLASSES],
            modality_weights: [0.0; MAX_MODALITIES],
            engine: 0,
            reserved: 0,
        }
    }

    fn end(publisher: u64, classifier: u64, received: u64, windows: u64) -> PredictionsEnd {
        PredictionsEnd {
            stream: EndOfStream {
                samples_sent: 1000,
                samples_unheard: 0,
                contacts_announced: 10,
                publish_time_ns: 0,
                publisher_run: RunId(publisher),
                stream_id: 0,
                stream_count: 1,
                ticks_replayed: 0,
                source_ticks: 0,
                end_reason: common::messages::EndReason::SourceEnd as u32,
                reserved: 0,
            },
            classifier_run: RunId(classifier),
            samples_received: received,
            samples_missing: 0,
            windows_published: windows,
            windows_discarded: 0,
        }
    }

    #[test]
    fn a_run_whose_counts_close_is_complete() {
        let mut runs = PublisherRuns::new(RunId(0));
        for w in 0..10 {
            runs.add(&prediction(100, 50, w));
        }
        assert!(!runs.latest_run_ended());
        runs.end(end(100, 50, 1000, 10));
        assert!(runs.latest_run_ended());
        let (accounts, incomplete) = runs.accounts();
        assert!(incomplete.is_empty(), "{incomplete:?}");
        let s = &accounts[0].streams[0];
        assert_eq!(
            (s.samples_received, s.predictions_received, s.lost),
            (1000, 10, 0)
        );
        assert_eq!(accounts[0].recorder_started_after_s, None);
    }

    /// The finding: a classifier restarted mid-run used to give `complete: true` and
    /// more predictions than windows published.
    #[test]
    fn a_classifier_restart_leaves_the_report_incomplete_and_says_where_the_readings_went() {
        let mut runs = PublisherRuns::new(RunId(0));
        // The first classifier published 4 windows before it stopped; its successor took the
        // last 770 readings and published 6.
        for w in 0..4 {
            runs.add(&prediction(100, 50, w));
        }
        for w in 0..6 {
            runs.add(&prediction(100, 60, w));
        }
        runs.end(end(100, 60, 770, 6));
        let (accounts, incomplete) = runs.accounts();
        let s = &accounts[0].streams[0];
        assert_eq!(s.samples_to_stopped_classifier, 230);
        assert_eq!(
            (
                s.windows_published,
                s.predictions_received,
                s.predictions_from_stopped_classifiers,
                s.lost
            ),
            (6, 10, 4, 0)
        );
        assert_eq!(incomplete.len(), 1, "{incomplete:?}");
        assert!(
            incomplete[0].contains("230 readings went to a classifier that stopped before the end")
                && incomplete[0].contains("4 predictions"),
            "{incomplete:?}"
        );
    }

    /// A source cut short (a damaged recording replayed with --allow-truncated) closes every
    /// count of what was sent, and the report still is not complete; a stop the user asked for
    /// is. An end reason this build does not know is named.
    #[test]
    fn a_stream_whose_source_was_cut_short_is_never_complete() {
        use common::messages::EndReason;
        for (reason, expected) in [
            (EndReason::Duration as u32, None),
            (EndReason::Stopped as u32, None),
            (
                EndReason::CutShort as u32,
                Some("its source was cut short or damaged"),
            ),
            (EndReason::SourceFailed as u32, Some("its source failed")),
            (
                9,
                Some("it ended for a reason this build does not know: unknown (9)"),
            ),
        ] {
            let mut runs = PublisherRuns::new(RunId(0));
            for w in 0..10 {
                runs.add(&prediction(100, 50, w));
            }
            let mut e = end(100, 50, 1000, 10);
            (
                e.stream.ticks_replayed,
                e.stream.source_ticks,
                e.stream.end_reason,
            ) = (250, 400, reason);
            runs.end(e);
            let (accounts, incomplete) = runs.accounts();
            assert_eq!(
                (accounts[0].ticks_replayed, accounts[0].source_ticks),
                (Some(250), Some(400))
            );
            match expected {
                None => assert!(incomplete.is_empty(), "{incomplete:?}"),
                Some(why) => assert!(
                    incomplete.len() == 1 && incomplete[0].contains(why),
                    "{reason}: {incomplete:?}"
                ),
            }
        }
    }

    #[test]
    fn a_restarted_publisher_is_reported_as_two_runs() {
        let mut runs = PublisherRuns::new(RunId(0));
        // Run 100 was killed without its end; run 200 ran to the end.
        runs.add(&prediction(100, 50, 0));
        runs.add(&prediction(200, 50, 0));
        assert!(!runs.latest_run_ended());
        runs.end(end(200, 50, 1000, 1));
        assert!(runs.latest_run_ended());
        let (accounts, incomplete) = runs.accounts();
        assert_eq!(accounts.iter().map(|a| a.run).collect::<Vec<_>>(), [100, 200]);
        assert!(!accounts[0].streams[0].ended);
        assert_eq!(incomplete.len(), 1, "{incomplete:?}");
        assert!(incomplete[0].starts_with("publisher run 100 stream 0: no end of stream"));
    }

    #[test]
    fn a_late_recorder_says_from_when_and_does_not_call_earlier_windows_lost() {
        let mut runs = PublisherRuns::new(RunId(3_500_000_100));
        for w in 4..10 {
            runs.add(&prediction(100, 50, w));
        }
        runs.end(end(100, 50, 1000, 10));
        let (accounts, incomplete) = runs.accounts();
        let s = &accounts[0].streams[0];
        assert_eq!((s.windows_before_recorder, s.lost), (4, 0));
        assert_eq!(accounts[0].recorder_started_after_s, Some(3.5));
        assert!(incomplete[0].contains("4 windows were published before this recorder started"));
        // The same run heard from its start: the four are lost.
        let mut early = PublisherRuns::new(RunId(0));
        for w in 4..10 {
            early.add(&prediction(100, 50, w));
        }
        early.end(end(100, 50, 1000, 10));
        assert_eq!(early.accounts().0[0].streams[0].lost, 4);
    }

    #[test]
    fn unheard_missing_and_unended_streams_are_named() {
        let mut runs = PublisherRuns::new(RunId(0));
        let mut e = end(100, 50, 900, 0);
        e.stream.samples_unheard = 90;
        e.samples_missing = 10;
        e.stream.stream_count = 2;
        runs.end(e);
        assert!(!runs.latest_run_ended());
        let (_, incomplete) = runs.accounts();
        let all = incomplete.join("\n");
        assert!(
            all.contains("90 readings were sent while no classifier was connected"),
            "{all}"
        );
        assert!(all.contains("10 readings missing"), "{all}");
        assert!(all.contains("1 of its 2 streams did not end"), "{all}");
        assert_eq!(PublisherRuns::new(RunId(0)).accounts().1.len(), 1);
    }
}
