//! The run report's schema (`report.json`, and `report.md` made from it): accuracy against the
//! ground truth that travelled with the data, an account of every window (expected, published,
//! received, lost), and latency percentiles. The recorder writes it; the launcher, the benchmark
//! and the offline tool read it, without linking the recorder.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dataset::Windowing;
use crate::metrics::{ClassificationReport, LatencySummary, markdown_table};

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

/// `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    pub model: String,
    pub model_digest: String,
    /// The engine that computed the predictions (`native`, `tract`, `classical`); several,
    /// comma-separated, if a restarted classifier used another; `none` without predictions.
    #[serde(default)]
    pub engine: String,
    /// All streams ended; `false` when the recorder was stopped first.
    pub complete: bool,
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
    pub windows_discarded: u64,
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
        ]
    }
}

impl RunReport {
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "# Run report: {} ({}), {} engine\n\n{}\n\n## Accounting\n\n",
            self.model,
            self.model_digest,
            self.engine,
            if self.complete {
                format!("All {} streams ended.", self.streams)
            } else {
                "Incomplete: the recorder stopped before every stream ended.".to_owned()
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
                "windows the classifier formed",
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

    /// Writes `report.json` and `report.md` into `dir`, each through a temporary file and a
    /// rename, so neither is ever seen half-written.
    /// A failure names the file (a full disk, or a directory removed under the run).
    pub fn write(&self, dir: &Path) -> Result<(), (PathBuf, std::io::Error)> {
        let path = dir.join("report.json");
        let json =
            serde_json::to_string_pretty(self).map_err(|e| (path.clone(), std::io::Error::other(e)))?;
        write_atomically(&path, json.as_bytes())?;
        write_atomically(&dir.join("report.md"), self.to_markdown().as_bytes())
    }
}

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), (PathBuf, std::io::Error)> {
    let temporary = path.with_extension("tmp");
    std::fs::write(&temporary, bytes)
        .and_then(|()| std::fs::rename(&temporary, path))
        .map_err(|e| (path.to_owned(), e))
}
