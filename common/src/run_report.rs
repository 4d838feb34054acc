//! The run report's schema (`report.json`, and `report.md` made from it): accuracy against the
//! ground truth that travelled with the data, an account of every window (expected, published,
//! received, lost), and latency percentiles. The recorder writes it; the launcher, the benchmark
//! and the offline tool read it, without linking the recorder.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::dataset::Windowing;
use crate::metrics::{ClassificationReport, LatencySummary, markdown_table};
use crate::output_file::{OutputError, write_atomically};

/// Latency percentiles of the run, in microseconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatencyReport {
    /// Window's last reading published -> its prediction received by the recorder.
    pub end_to_end: LatencySummary,
    /// Window's last reading published -> received by the classifier.
    pub transport: LatencySummary,
    /// Last reading received -> inference started (the classifier was busy or draining).
    pub wait: LatencySummary,
    pub inference: LatencySummary,
    /// Inference ended -> prediction sent.
    pub publish: LatencySummary,
    /// Prediction sent -> received by the recorder.
    pub prediction_transport: LatencySummary,
    /// Window's last reading published -> inference ended: how far behind the readings the
    /// classifier ran (it grows without bound when the model cannot keep up and the replay is
    /// lossy; back-pressure keeps it bounded by slowing the publisher instead).
    #[serde(default)]
    pub lag: LatencySummary,
}

/// How the windows of the run are accounted for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ContactAccount {
    /// Distinct true contacts that got at least one window.
    pub found: u64,
    /// Announced contacts without a window.
    pub missed: u64,
    /// Windows confirmed outside any true contact.
    pub false_windows: u64,
    /// Extra windows of a contact that already had one.
    pub duplicate_windows: u64,
}

/// One stream of one publisher run: where each reading sent and each window published went.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamAccount {
    /// The publisher run ([`crate::messages::RunId`]: its start, ns of the monotonic clock).
    pub publisher_run: u64,
    pub stream: u32,
    /// The publisher's end of the stream arrived; without it the counts below but the
    /// predictions are unknown (0).
    pub ended: bool,
    /// Why the stream ended ([`crate::messages::EndReason`]'s name, or `unknown (N)` for a
    /// code this build does not know); `null` without an end.
    #[serde(default)]
    pub end_reason: Option<String>,
    pub samples_sent: u64,
    /// Sent while no classifier was connected.
    pub samples_unheard: u64,
    /// Received by the classifier that ended the stream.
    pub samples_received: u64,
    /// Sequence gaps that classifier saw.
    pub samples_missing: u64,
    /// The rest: taken by a classifier that stopped before the end (a restart), or left in its
    /// buffer when it stopped.
    pub samples_to_stopped_classifier: u64,
    /// True contacts in the stream.
    pub windows_expected: u64,
    /// Windows the classifier that ended the stream published.
    pub windows_published: u64,
    pub windows_discarded: u64,
    /// From every classifier of the run.
    pub predictions_received: u64,
    /// From classifiers that stopped before the end: their windows published are not known.
    pub predictions_from_stopped_classifiers: u64,
    /// Published before this recorder started (it started after the run).
    pub windows_before_recorder: u64,
    /// Published by the classifier that ended the stream, and neither received nor published
    /// before this recorder started.
    pub lost: u64,
}

impl StreamAccount {
    /// Why this stream's counts do not close; empty when every reading sent reached the
    /// classifier that ended the stream and every window it published reached this recorder.
    pub fn shortfalls(&self) -> Vec<String> {
        if !self.ended {
            return vec![format!(
                "no end of stream (the publisher stopped before its end, or the recorder before the stream ended); {} predictions received",
                self.predictions_received
            )];
        }
        let mut why = Vec::new();
        match self.end_reason.as_deref() {
            Some("source_end" | "duration" | "stopped") => {}
            Some("cut_short") => why.push(
                "its source was cut short or damaged (a file that ends early or stops being readable): replayed up to the damage only".to_owned(),
            ),
            Some("source_failed") => why.push("its source failed (a sensor that reported an error)".to_owned()),
            Some(other) => why.push(format!("it ended for a reason this build does not know: {other}")),
            None => why.push("its end says no reason".to_owned()),
        }
        if self.samples_unheard > 0 {
            why.push(format!(
                "{} readings were sent while no classifier was connected",
                self.samples_unheard
            ));
        }
        if self.samples_to_stopped_classifier > 0 || self.predictions_from_stopped_classifiers > 0 {
            why.push(format!(
                "{} readings went to a classifier that stopped before the end (a restart): its {} predictions are counted, its windows published are not known",
                self.samples_to_stopped_classifier, self.predictions_from_stopped_classifiers
            ));
        }
        if self.samples_missing > 0 {
            why.push(format!(
                "{} readings missing (sequence gaps)",
                self.samples_missing
            ));
        }
        if self.windows_before_recorder > 0 {
            why.push(format!(
                "{} windows were published before this recorder started",
                self.windows_before_recorder
            ));
        }
        if self.lost > 0 {
            why.push(format!("{} windows lost", self.lost));
        }
        why
    }
}

/// One publisher run: its streams' accounts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PublisherRunAccount {
    /// The run's id: its start, ns of the monotonic clock.
    pub run: u64,
    /// Streams the run has, from its ends; `null` when none arrived.
    pub stream_count: Option<u32>,
    /// When the recorder started after the run began, by how much (its earlier windows are
    /// not in this report).
    pub recorder_started_after_s: Option<f64>,
    /// Ticks of the source the run sent, from its ends; `null` when none arrived.
    #[serde(default)]
    pub ticks_replayed: Option<u64>,
    /// Ticks its source holds; `null` when not known beforehand (a live sensor, an outside
    /// writer) or when no end arrived.
    #[serde(default)]
    pub source_ticks: Option<u64>,
    pub streams: Vec<StreamAccount>,
}

/// `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    pub model: String,
    pub model_digest: String,
    /// The engine that computed the predictions (`native`, `tract`, `classical`); several,
    /// comma-separated, if a restarted classifier used another; `none` without predictions.
    #[serde(default)]
    pub engine: String,
    /// Every count closes: every stream of every publisher run ended, every reading sent went
    /// to the classifier that ended its stream, and every window it published was received.
    /// `false` otherwise, with the reasons in `incomplete`.
    pub complete: bool,
    /// Why the report is not complete, one line per shortfall; empty when it is.
    #[serde(default)]
    pub incomplete: Vec<String>,
    /// Why the streams ended: each reason once, comma-separated (`source_end`, `duration`,
    /// `stopped`, `cut_short`, `source_failed`); `none` when no stream ended.
    #[serde(default)]
    pub end_reason: String,
    pub streams: u32,
    /// The model's windowing: with sliding windows a stream is one recording on one terrain
    /// and the contact accounting does not apply.
    pub windowing: Windowing,
    /// Acc, Acc_min and its class, per-class recall and support, confusion (rows: true class),
    /// flattened into the report's top level.
    #[serde(flatten)]
    pub classification: ClassificationReport,
    /// Contacts in the replayed streams according to their ground truth.
    pub windows_expected: u64,
    /// Windows the classifier formed and published.
    pub windows_published: u64,
    pub predictions_received: u64,
    /// Published but not received.
    pub lost: u64,
    /// Predictions without ground truth (not scored).
    pub unscored: u64,
    pub contacts: ContactAccount,
    pub samples_sent: u64,
    pub samples_received_by_classifier: u64,
    pub samples_missing: u64,
    /// Sent while no classifier was connected.
    #[serde(default)]
    pub samples_unheard: u64,
    /// Taken by a classifier that stopped before its stream's end.
    #[serde(default)]
    pub samples_to_stopped_classifier: u64,
    /// Predictions of classifiers that stopped before their stream's end.
    #[serde(default)]
    pub predictions_from_stopped_classifiers: u64,
    /// Windows published before this recorder started.
    #[serde(default)]
    pub windows_before_recorder: u64,
    pub windows_discarded: u64,
    /// Every publisher run, stream by stream.
    #[serde(default)]
    pub publisher_runs: Vec<PublisherRunAccount>,
    pub latency_us: LatencyReport,
    /// Models with a Modality Attention Layer: each modality's attention weight averaged over
    /// every prediction received (empty for other models).
    #[serde(default)]
    pub modality_weights: Vec<ModalityWeight>,
}

/// A modality's mean attention weight over a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModalityWeight {
    pub modality: String,
    pub mean: f64,
}

/// The distinct end reasons of `streams`, in order, comma-separated; `none` when none ended.
fn end_reasons<'a>(streams: impl Iterator<Item = &'a StreamAccount>) -> String {
    let mut reasons: Vec<&str> = streams.filter_map(|s| s.end_reason.as_deref()).collect();
    reasons.sort_unstable();
    reasons.dedup();
    if reasons.is_empty() {
        "none".to_owned()
    } else {
        reasons.join(", ")
    }
}

impl LatencyReport {
    /// The stages in pipeline order, named for tables.
    pub fn rows(&self) -> Vec<(&'static str, LatencySummary)> {
        vec![
            ("end to end", self.end_to_end),
            ("transport (last reading)", self.transport),
            ("wait for inference", self.wait),
            ("inference", self.inference),
            ("publish", self.publish),
            ("transport (prediction)", self.prediction_transport),
            ("lag (reading published -> inferred)", self.lag),
        ]
    }
}

impl RunReport {
    pub fn to_markdown(&self) -> String {
        let runs = self.publisher_runs.len();
        let mut out = format!(
            "# Run report: {} ({}), {} engine\n\n{}\n\n## Accounting\n\n",
            self.model,
            self.model_digest,
            self.engine,
            if self.complete {
                format!(
                    "Complete: every count closes ({runs} publisher run{}, {} streams).",
                    if runs == 1 { "" } else { "s" },
                    self.streams
                )
            } else {
                let reasons: String = self.incomplete.iter().map(|r| format!("\n- {r}")).collect();
                format!("Incomplete:{reasons}")
            }
        );
        let row = |name: &str, value: u64, meaning: &str| {
            vec![name.to_owned(), value.to_string(), meaning.to_owned()]
        };
        let contact_rows = [
            "windows_expected",
            "contacts found",
            "contacts missed",
            "false windows",
            "duplicate windows",
        ];
        let sliding = matches!(self.windowing, Windowing::Sliding { .. });
        let rows: Vec<Vec<String>> = [
            row(
                "windows_expected",
                self.windows_expected,
                "true contacts in the replayed streams",
            ),
            row(
                "windows_published",
                self.windows_published,
                "windows formed by the classifiers that ended the streams",
            ),
            row(
                "predictions_received",
                self.predictions_received,
                "predictions the recorder got",
            ),
            row("lost", self.lost, "published but not received"),
            row(
                "contacts found",
                self.contacts.found,
                "true contacts with a window",
            ),
            row(
                "contacts missed",
                self.contacts.missed,
                "true contacts without one",
            ),
            row(
                "false windows",
                self.contacts.false_windows,
                "windows outside any true contact",
            ),
            row(
                "duplicate windows",
                self.contacts.duplicate_windows,
                "second windows of a contact",
            ),
            row("samples_sent", self.samples_sent, "readings the publisher sent"),
            row(
                "samples_missing",
                self.samples_missing,
                "sequence gaps seen by the classifier",
            ),
            row(
                "samples_unheard",
                self.samples_unheard,
                "sent while no classifier was connected",
            ),
            row(
                "samples_to_stopped_classifier",
                self.samples_to_stopped_classifier,
                "taken by a classifier that stopped before the end",
            ),
            row(
                "predictions_from_stopped_classifiers",
                self.predictions_from_stopped_classifiers,
                "their windows published are not known",
            ),
            row(
                "windows_before_recorder",
                self.windows_before_recorder,
                "published before this recorder started",
            ),
        ]
        .into_iter()
        .filter(|r| !(sliding && contact_rows.contains(&r[0].as_str())))
        .collect();
        out.push_str(&markdown_table(&["", "count", "meaning"], &rows));
        if let Windowing::Sliding { hop } = self.windowing {
            out.push_str(&format!(
                "\nSliding windows every {hop} readings: each stream is one recording on one terrain, so \
                 there are no contacts to account for.\n"
            ));
        }
        out.push_str(&self.runs_markdown());
        out.push_str("\n## Classification\n\n");
        out.push_str(&self.classification.to_markdown());
        if !self.modality_weights.is_empty() {
            out.push_str("\n## Modality attention\n\nMean weight per modality over the run's windows:\n\n");
            let rows: Vec<Vec<String>> = self
                .modality_weights
                .iter()
                .map(|w| vec![w.modality.clone(), format!("{:.3}", w.mean)])
                .collect();
            out.push_str(&markdown_table(&["modality", "mean weight"], &rows));
        }
        let l = &self.latency_us;
        out.push_str("\n## Latency\n\n");
        out.push_str(&LatencySummary::markdown(&l.rows()));
        out
    }

    /// The table of publisher runs, one row per stream.
    /// Why the streams of the report ended, each reason once (`none` without an end).
    pub fn end_reasons(&self) -> String {
        end_reasons(self.publisher_runs.iter().flat_map(|run| &run.streams))
    }

    fn runs_markdown(&self) -> String {
        let mut out = String::from("\n### Publisher runs\n\n");
        for run in &self.publisher_runs {
            if let Some(after) = run.recorder_started_after_s {
                out.push_str(&format!(
                    "The recorder started {after:.3} s after publisher run {} began: windows published before are not in this report.\n\n",
                    run.run
                ));
            }
            if let Some(replayed) = run.ticks_replayed {
                let of = run
                    .source_ticks
                    .map_or(String::new(), |all| format!(" of the {all} its source holds"));
                out.push_str(&format!(
                    "Publisher run {} sent {replayed} ticks{of}; its streams ended: {}.\n\n",
                    run.run,
                    end_reasons(run.streams.iter())
                ));
            }
        }
        let rows: Vec<Vec<String>> = self
            .publisher_runs
            .iter()
            .flat_map(|run| {
                run.streams.iter().map(|s| {
                    let n = |v: u64| if s.ended { v.to_string() } else { "?".to_owned() };
                    vec![
                        run.run.to_string(),
                        s.stream.to_string(),
                        if s.ended { "yes" } else { "no" }.to_owned(),
                        n(s.samples_sent),
                        n(s.samples_received),
                        n(s.samples_unheard),
                        n(s.samples_to_stopped_classifier),
                        n(s.samples_missing),
                        n(s.windows_published),
                        format!(
                            "{} ({})",
                            s.predictions_received, s.predictions_from_stopped_classifiers
                        ),
                        n(s.windows_before_recorder),
                        n(s.lost),
                    ]
                })
            })
            .collect();
        out.push_str(&markdown_table(
            &[
                "publisher run",
                "stream",
                "ended",
                "sent",
                "received",
                "unheard",
                "to a stopped classifier",
                "missing",
                "windows published",
                "predictions received (from stopped classifiers)",
                "before recorder",
                "lost",
            ],
            &rows,
        ));
        out
    }

    /// Writes `report.json` and `report.md` into `dir`, each whole or not at all
    /// ([`write_atomically`]). A failure names the file (a full disk, or a directory removed
    /// under the run).
    pub fn write(&self, dir: &Path) -> Result<(), OutputError> {
        #[expect(
            clippy::expect_used,
            reason = "a report of plain fields and finite numbers serialises"
        )]
        let json = serde_json::to_string_pretty(self).expect("the report serialises");
        write_atomically(&dir.join("report.json"), json.as_bytes())?;
        write_atomically(&dir.join("report.md"), self.to_markdown().as_bytes())
    }
}
