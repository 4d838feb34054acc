//! The far end: a Zenoh subscriber that records the robot's predictions as its recorder logs
//! them (`predictions.jsonl`, each line written and flushed as it comes; the readings the bridge
//! forwards in `samples.jsonl`), and says at the end what it got of what the robot's bridge
//! forwarded (`receive.json`, `receive.md`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::metrics::markdown_table;
use hdrhistogram::Histogram;
use recorder::log::JsonLinesLog;
use serde::Serialize;
use zenoh::Wait;

use crate::access::Side;
use crate::admission::{Reason, Refusal};
use crate::feed::{FeedCounts, FeedOver, Heard, RobotFeed, RobotSilent};
use crate::message::predictions_key;
use crate::session::ZenohOptions;

#[derive(Debug, Clone)]
pub struct ReceiveSettings {
    pub zenoh: ZenohOptions,
    pub out: PathBuf,
    /// How long the robot may say nothing (no prediction, no health) before the receiver gives
    /// up on it.
    pub silence_timeout: Duration,
}

#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    #[error("{0}")]
    Zenoh(String),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Silent(#[from] RobotSilent),
}

/// The hop from the robot's classifier to this subscriber, in us: meaningful when both ends
/// run on one machine (one monotonic clock), as in the end-to-end test.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct HopLatency {
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub count: u64,
}

/// What the receiver got.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReceiveSummary {
    pub robot: String,
    #[serde(flatten)]
    pub feed: FeedCounts,
    /// Classifier sent -> received here.
    pub hop: HopLatency,
}

impl ReceiveSummary {
    pub fn to_markdown(&self) -> String {
        let feed = &self.feed;
        let health = feed.last_health.unwrap_or_default();
        let unknown = |lost: Option<u64>| {
            lost.map_or_else(
                || "unknown (the bridge did not end)".to_owned(),
                |l| l.to_string(),
            )
        };
        let mut rows = vec![
            vec!["received".to_owned(), feed.received.to_string()],
            vec!["forwarded by the robot".to_owned(), health.forwarded.to_string()],
            vec!["dropped on the robot".to_owned(), health.dropped.to_string()],
            vec![
                "overwritten on the robot before the bridge took them".to_owned(),
                health.overwritten.to_string(),
            ],
            vec!["lost in between".to_owned(), unknown(feed.lost)],
            vec![
                "ends of stream received".to_owned(),
                feed.ends_received.to_string(),
            ],
        ];
        rows.extend(Reason::ALL.iter().map(|&reason| {
            vec![
                format!("refused: {}", reason.name()),
                feed.refused.of(reason).to_string(),
            ]
        }));
        // Only when the robot's publisher handed readings to the bridge (`samples_every`).
        if feed.samples_received > 0 || health.samples_received > 0 {
            rows.extend([
                vec!["readings received".to_owned(), feed.samples_received.to_string()],
                vec![
                    "readings overwritten on the robot before the bridge took them".to_owned(),
                    health.samples_overwritten.to_string(),
                ],
                vec![
                    "readings forwarded by the robot".to_owned(),
                    health.samples_forwarded.to_string(),
                ],
                vec![
                    "readings dropped on the robot".to_owned(),
                    health.samples_dropped.to_string(),
                ],
                vec!["readings lost in between".to_owned(), unknown(feed.samples_lost)],
            ]);
        }
        let h = &self.hop;
        format!(
            "# Predictions of {} received over Zenoh\n\n{}\n\nClassifier sent -> received here (one clock only when both ends share a machine):\n\n{}",
            self.robot,
            markdown_table(&["count", "value"], &rows),
            markdown_table(
                &["p50 us", "p90 us", "p99 us", "max us", "count"],
                &[vec![
                    format!("{:.1}", h.p50_us),
                    format!("{:.1}", h.p90_us),
                    format!("{:.1}", h.p99_us),
                    format!("{:.1}", h.max_us),
                    h.count.to_string()
                ]]
            )
        )
    }

    fn write(&self, out: &Path) -> Result<(), ReceiveError> {
        let io = |path: PathBuf| move |source| ReceiveError::Io { path, source };
        let json = serde_json::to_string_pretty(self).unwrap_or_default();
        std::fs::write(out.join("receive.json"), json).map_err(io(out.join("receive.json")))?;
        std::fs::write(out.join("receive.md"), self.to_markdown()).map_err(io(out.join("receive.md")))
    }
}

/// Records until the robot's bridge sends its last message (then `Ok`), goes silent (then
/// `Err`, after writing what it got), or SIGINT / SIGTERM.
pub fn receive(settings: &ReceiveSettings) -> Result<ReceiveSummary, ReceiveError> {
    let out = &settings.out;
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| ReceiveError::Io { path, source }
    };
    // The session first: options that do not parse leave nothing behind.
    let session = settings.zenoh.open(Side::Far).map_err(ReceiveError::Zenoh)?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let log_path = out.join("predictions.jsonl");
    let mut log = JsonLinesLog::create(&log_path).map_err(io(&log_path))?;
    let samples_path = out.join("samples.jsonl");
    let mut samples = JsonLinesLog::create(&samples_path).map_err(io(&samples_path))?;
    let robot = &settings.zenoh.robot;
    let mut feed =
        RobotFeed::subscribe(&session, robot, settings.silence_timeout).map_err(ReceiveError::Zenoh)?;
    common::status!(
        "bridge: recording {} into {} ({})",
        predictions_key(robot),
        log_path.display(),
        settings.zenoh.describe()
    );
    common::output!("ready");

    #[expect(
        clippy::expect_used,
        reason = "the bounds are constants within HdrHistogram's range"
    )]
    let mut hop = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds");
    let over = loop {
        let polled = feed.poll(|heard| -> Result<Option<Refusal>, ReceiveError> {
            match heard {
                Heard::Prediction {
                    prediction,
                    receive_ns,
                } => {
                    log.append(&prediction.logged).map_err(io(&log_path))?;
                    let _ = hop.record(receive_ns.saturating_sub(prediction.classifier_publish_ns).max(1));
                }
                Heard::Sample(reading) => samples.append(&reading).map_err(io(&samples_path))?,
                // The ends concern a recorder's accounting: `republish` hands them on.
                Heard::End(_) => {}
            }
            Ok(None)
        })?;
        if let Some(over) = polled {
            break over;
        }
    };
    let quantile = |q: f64| hop.value_at_quantile(q) as f64 / 1e3;
    let summary = ReceiveSummary {
        robot: robot.clone(),
        feed: feed.counts(),
        hop: HopLatency {
            p50_us: quantile(0.5),
            p90_us: quantile(0.9),
            p99_us: quantile(0.99),
            max_us: hop.max() as f64 / 1e3,
            count: hop.len(),
        },
    };
    summary.write(out)?;
    let _ = session.close().wait();
    if let FeedOver::Silent(silent) = over {
        return Err(ReceiveError::Silent(RobotSilent {
            robot: robot.clone(),
            silent,
            summary: format!("{}, all in {}", summary.feed.line(), log_path.display()),
        }));
    }
    common::status!(
        "bridge: {}; report in {}",
        summary.feed.line(),
        out.join("receive.md").display()
    );
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::Health;

    fn summary(samples_received: u64, health: Health) -> ReceiveSummary {
        ReceiveSummary {
            robot: "anymal-1".to_owned(),
            feed: FeedCounts {
                received: 7,
                last_health: Some(health),
                ended: true,
                lost: Some(0),
                samples_received,
                samples_lost: Some(health.samples_forwarded - samples_received),
                ..FeedCounts::default()
            },
            hop: HopLatency::default(),
        }
    }

    #[test]
    fn the_markdown_accounts_for_the_readings_only_when_there_were_some() {
        let health = Health {
            received: 7,
            forwarded: 7,
            samples_received: 40,
            samples_forwarded: 38,
            samples_dropped: 2,
            samples_overwritten: 5,
            ..Health::default()
        };
        let markdown = summary(36, health).to_markdown();
        for row in [
            "| received | 7 |",
            "| readings received | 36 |",
            "| readings overwritten on the robot before the bridge took them | 5 |",
            "| readings forwarded by the robot | 38 |",
            "| readings dropped on the robot | 2 |",
            "| readings lost in between | 2 |",
        ] {
            assert!(markdown.contains(row), "{row} not in\n{markdown}");
        }
        let predictions_only = summary(
            0,
            Health {
                received: 7,
                forwarded: 7,
                ..Health::default()
            },
        );
        assert!(!predictions_only.to_markdown().contains("readings"));
    }
}
