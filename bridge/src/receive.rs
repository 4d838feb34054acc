//! The far end: a Zenoh subscriber that records the robot's predictions as its recorder logs
//! them (`predictions.jsonl`, each line written and flushed as it comes), and says at the end
//! what it got of what the robot's bridge forwarded (`receive.json`, `receive.md`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::clock::monotonic_ns;
use common::metrics::markdown_table;
use hdrhistogram::Histogram;
use recorder::log::PredictionLog;
use serde::Serialize;
use zenoh::Wait;

use crate::message::{BridgedPrediction, Health, health_key, predictions_key};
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
    #[error("nothing from {robot:?} for {silent:?} (its bridge or the network went away); {summary}")]
    Silent {
        robot: String,
        silent: Duration,
        summary: String,
    },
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
    pub received: u64,
    /// Messages that were not a prediction the bridge writes (counted, not logged).
    pub malformed: u64,
    /// The robot bridge's last health message, if one came.
    pub last_health: Option<Health>,
    /// Whether the bridge's last message came (it stopped cleanly).
    pub ended: bool,
    /// Forwarded by the robot's bridge and not received here (known once it ended).
    pub lost: Option<u64>,
    /// Classifier sent -> received here.
    pub hop: HopLatency,
}

impl ReceiveSummary {
    fn line(&self) -> String {
        let of = self
            .last_health
            .map(|h| {
                format!(
                    " of {} forwarded ({} dropped on the robot)",
                    h.forwarded, h.dropped
                )
            })
            .unwrap_or_default();
        format!("{} predictions received{of}", self.received)
    }

    pub fn to_markdown(&self) -> String {
        let health = self.last_health.unwrap_or_default();
        let rows = vec![
            vec!["received".to_owned(), self.received.to_string()],
            vec!["forwarded by the robot".to_owned(), health.forwarded.to_string()],
            vec!["dropped on the robot".to_owned(), health.dropped.to_string()],
            vec![
                "lost in between".to_owned(),
                self.lost.map_or_else(
                    || "unknown (the bridge did not end)".to_owned(),
                    |l| l.to_string(),
                ),
            ],
            vec!["malformed".to_owned(), self.malformed.to_string()],
        ];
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

/// How long after the bridge's last message stragglers of other key expressions may come.
const AFTER_LAST: Duration = Duration::from_secs(1);

/// Records until the robot's bridge sends its last message (then `Ok`), goes silent (then
/// `Err`, after writing what it got), or SIGINT / SIGTERM.
pub fn receive(settings: &ReceiveSettings) -> Result<ReceiveSummary, ReceiveError> {
    let out = &settings.out;
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| ReceiveError::Io { path, source }
    };
    // The session first: options that do not parse leave nothing behind.
    let session = settings.zenoh.open().map_err(ReceiveError::Zenoh)?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let log_path = out.join("predictions.jsonl");
    let mut log = PredictionLog::create(&log_path).map_err(io(&log_path))?;
    let robot = &settings.zenoh.robot;
    let zenoh_error = |e: zenoh::Error| ReceiveError::Zenoh(format!("cannot subscribe: {e}"));
    let predictions = session
        .declare_subscriber(predictions_key(robot))
        .wait()
        .map_err(zenoh_error)?;
    let health = session
        .declare_subscriber(health_key(robot))
        .wait()
        .map_err(zenoh_error)?;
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
    let mut summary = ReceiveSummary {
        robot: robot.clone(),
        received: 0,
        malformed: 0,
        last_health: None,
        ended: false,
        lost: None,
        hop: HopLatency::default(),
    };
    let mut heard = Instant::now();
    let mut ended_at: Option<Instant> = None;
    let silent = loop {
        if iceoryx2_bb_posix::signal::SignalHandler::termination_requested() {
            break None;
        }
        // A short wait on the predictions, then whatever health came meanwhile.
        let first = predictions.recv_timeout(Duration::from_millis(20)).ok().flatten();
        for sample in first
            .into_iter()
            .chain(std::iter::from_fn(|| predictions.try_recv().ok().flatten()))
        {
            let now = monotonic_ns();
            heard = Instant::now();
            match serde_json::from_slice::<BridgedPrediction>(&sample.payload().to_bytes()) {
                Ok(p) => {
                    log.append(&p.logged).map_err(io(&log_path))?;
                    let _ = hop.record(now.saturating_sub(p.classifier_publish_ns).max(1));
                    summary.received += 1;
                }
                Err(e) => {
                    if summary.malformed == 0 {
                        common::status!(
                            "bridge: warning: a message on {} is not a prediction: {e}",
                            predictions_key(robot)
                        );
                    }
                    summary.malformed += 1;
                }
            }
        }
        while let Ok(Some(sample)) = health.try_recv() {
            heard = Instant::now();
            if let Ok(h) = serde_json::from_slice::<Health>(&sample.payload().to_bytes()) {
                summary.last_health = Some(h);
                if h.last {
                    ended_at.get_or_insert_with(Instant::now);
                }
            }
        }
        if let (Some(at), Some(h)) = (ended_at, summary.last_health) {
            if summary.received >= h.forwarded || at.elapsed() > AFTER_LAST {
                summary.ended = true;
                summary.lost = Some(h.forwarded.saturating_sub(summary.received));
                break None;
            }
        } else if heard.elapsed() > settings.silence_timeout {
            break Some(heard.elapsed());
        }
    };
    let quantile = |q: f64| hop.value_at_quantile(q) as f64 / 1e3;
    summary.hop = HopLatency {
        p50_us: quantile(0.5),
        p90_us: quantile(0.9),
        p99_us: quantile(0.99),
        max_us: hop.max() as f64 / 1e3,
        count: hop.len(),
    };
    summary.write(out)?;
    let _ = session.close().wait();
    if let Some(silent) = silent {
        return Err(ReceiveError::Silent {
            robot: robot.clone(),
            silent,
            summary: format!("{}, all in {}", summary.line(), log_path.display()),
        });
    }
    common::status!(
        "bridge: {}; report in {}",
        summary.line(),
        out.join("receive.md").display()
    );
    Ok(summary)
}
