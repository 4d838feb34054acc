//! What the far machine hears of one robot: its predictions, their ends of stream, the sensor
//! readings its bridge forwards, and its bridge's health, taken in the order the bridge sent them, until the bridge's last message
//! (the feed ended) or the robot's silence (it, or the network, went away).
//!
//! Every message passes the [`Admission`] checks first: one that fails is counted by reason,
//! the first of each reason named, and skipped.
//!
//! Zenoh delivers the messages of one session in the order they were put, but each key has its
//! own subscriber, so a stream's end can be seen before the prediction put just ahead of it
//! has been taken from its own subscriber. So the ends are taken first, then the predictions:
//! every prediction put before an end is in its subscriber by then, and is handed on first.

use std::time::{Duration, Instant};

use common::clock::monotonic_ns;
use serde::Serialize;
use zenoh::Session;
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use crate::access_log;
use crate::admission::{self, Admission, Refusal, Refused};
use crate::message::{
    BridgedEnd, BridgedPrediction, BridgedSample, Health, all_samples_key, ends_key, health_key,
    predictions_key,
};

/// How long after the bridge's last message stragglers of other key expressions may come.
const AFTER_LAST: Duration = Duration::from_secs(1);
/// How long one [`RobotFeed::poll`] waits for a prediction.
const POLL: Duration = Duration::from_millis(20);

/// The robot said nothing for too long.
#[derive(Debug, thiserror::Error)]
#[error("nothing from {robot:?} for {silent:?} (its bridge or the network went away); {summary}")]
pub struct RobotSilent {
    pub robot: String,
    pub silent: Duration,
    /// What came before, and where it went.
    pub summary: String,
}

/// One message of the robot, as the far side takes it.
#[derive(Debug)]
pub enum Heard {
    /// With the instant it was taken here (this machine's monotonic clock, ns).
    Prediction {
        prediction: BridgedPrediction,
        receive_ns: u64,
    },
    End(BridgedEnd),
    Sample(BridgedSample),
}

/// Why a feed is over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeedOver {
    /// The bridge sent its last message, and what it forwarded came (or stopped coming).
    Ended,
    /// Nothing came for this long.
    Silent(Duration),
    /// SIGINT or SIGTERM here.
    Stopped,
}

/// What came of the robot's messages.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FeedCounts {
    pub received: u64,
    pub ends_received: u64,
    /// Messages refused, by reason (counted, not handed on).
    pub refused: Refused,
    /// The robot bridge's last health message, if one came.
    pub last_health: Option<Health>,
    /// Whether the bridge's last message came (it stopped cleanly).
    pub ended: bool,
    /// Predictions forwarded by the robot's bridge and not received here (known once it ended).
    pub lost: Option<u64>,
    /// The same for the ends of stream.
    pub ends_lost: Option<u64>,
    /// Monitor readings received, and lost between the robot's bridge and here.
    pub samples_received: u64,
    pub samples_lost: Option<u64>,
}

impl FeedCounts {
    /// `N predictions received of M forwarded (D dropped on the robot)`, and the readings'
    /// counts when there were some.
    pub fn line(&self) -> String {
        let forwarded = |what: u64, dropped: u64| {
            self.last_health
                .map(|_| format!(" of {what} forwarded ({dropped} dropped on the robot)"))
                .unwrap_or_default()
        };
        let h = self.last_health.unwrap_or_default();
        let mut line = format!(
            "{} predictions received{}",
            self.received,
            forwarded(h.forwarded, h.dropped + h.overwritten)
        );
        if self.samples_received > 0 || h.samples_forwarded > 0 {
            line += &format!(
                "; {} sensor readings received{}",
                self.samples_received,
                forwarded(h.samples_forwarded, h.samples_dropped + h.samples_overwritten)
            );
        }
        if let Some(refused) = self.refused.line() {
            line += &format!("; {refused}");
        }
        line
    }
}

pub struct RobotFeed {
    robot: String,
    predictions: Subscriber<FifoChannelHandler<Sample>>,
    ends: Subscriber<FifoChannelHandler<Sample>>,
    health: Subscriber<FifoChannelHandler<Sample>>,
    samples: Subscriber<FifoChannelHandler<Sample>>,
    silence_timeout: Duration,
    heard: Instant,
    ended_at: Option<Instant>,
    counts: FeedCounts,
    admission: Admission,
}

impl RobotFeed {
    /// Subscribes to `robot`'s key expressions.
    pub fn subscribe(session: &Session, robot: &str, silence_timeout: Duration) -> Result<Self, String> {
        let subscribe = |key: String| {
            session
                .declare_subscriber(&key)
                .wait()
                .map_err(|e| format!("cannot subscribe to {key}: {e}"))
        };
        Ok(Self {
            robot: robot.to_owned(),
            predictions: subscribe(predictions_key(robot))?,
            ends: subscribe(ends_key(robot))?,
            health: subscribe(health_key(robot))?,
            samples: subscribe(all_samples_key(robot))?,
            silence_timeout,
            heard: Instant::now(),
            ended_at: None,
            counts: FeedCounts::default(),
            admission: Admission::default(),
        })
    }

    /// The counts so far, with what Zenoh's access control refused.
    pub fn counts(&self) -> FeedCounts {
        let mut counts = self.counts.clone();
        counts.refused.access_control = access_log::refused();
        counts
    }

    /// Waits a moment for the robot and hands `handle` what came and was admitted, each
    /// prediction before the end of its stream; returns why the feed is over once it is.
    /// `handle` may refuse a message too (`Ok(Some(refusal))`), which is counted as the feed's
    /// own refusals are; an error of `handle` stops the poll at once.
    pub fn poll<E>(
        &mut self,
        mut handle: impl FnMut(Heard) -> Result<Option<Refusal>, E>,
    ) -> Result<Option<FeedOver>, E> {
        if common::transport::termination_requested() {
            return Ok(Some(FeedOver::Stopped));
        }
        let end_samples: Vec<Sample> = std::iter::from_fn(|| self.ends.try_recv().ok().flatten()).collect();
        let ends: Vec<(BridgedEnd, &Sample)> = end_samples
            .iter()
            // Checked below, after the predictions put before them have been taken.
            .filter_map(|sample| Some((self.parse(sample, |_, _| Ok(()))?, sample)))
            .collect();
        // Waiting on the predictions only when no end is waiting to be handed on.
        let first = if ends.is_empty() {
            self.predictions.recv_timeout(POLL).ok().flatten()
        } else {
            None
        };
        let predictions: Vec<Sample> = first
            .into_iter()
            .chain(std::iter::from_fn(|| self.predictions.try_recv().ok().flatten()))
            .collect();
        for sample in predictions {
            let receive_ns = monotonic_ns();
            if let Some(prediction) = self.parse(&sample, Admission::check_prediction) {
                let heard = Heard::Prediction {
                    prediction: prediction.clone(),
                    receive_ns,
                };
                match handle(heard)? {
                    None => {
                        self.admission.took_prediction(&prediction);
                        self.counts.received += 1;
                    }
                    Some(refusal) => self.refuse(&sample, refusal),
                }
            }
        }
        for (end, sample) in ends {
            let checked = self.admission.check_end(&end);
            match checked.map_or_else(|refusal| Ok(Some(refusal)), |()| handle(Heard::End(end)))? {
                None => {
                    self.admission.took_end(&end);
                    self.counts.ends_received += 1;
                }
                Some(refusal) => self.refuse(sample, refusal),
            }
        }
        let readings: Vec<Sample> = std::iter::from_fn(|| self.samples.try_recv().ok().flatten()).collect();
        for sample in readings {
            if let Some(reading) = self.parse(&sample, Admission::check_reading) {
                self.admission.took_reading(&reading);
                match handle(Heard::Sample(reading))? {
                    None => self.counts.samples_received += 1,
                    Some(refusal) => self.refuse(&sample, refusal),
                }
            }
        }
        while let Ok(Some(sample)) = self.health.try_recv() {
            if let Some(h) = self.parse(&sample, Admission::check_health) {
                self.admission.took_health(&h);
                self.counts.last_health = Some(h);
                if h.last {
                    self.ended_at.get_or_insert_with(Instant::now);
                }
            }
        }
        Ok(self.over())
    }

    /// Parses one message and checks it; one refused is counted, and skipped. Only a message
    /// that passes counts as word from the robot: a peer that keeps sending what is refused
    /// does not hold the far side on a robot that went silent.
    fn parse<T: serde::de::DeserializeOwned>(
        &mut self,
        sample: &Sample,
        check: fn(&Admission, &T) -> Result<(), Refusal>,
    ) -> Option<T> {
        let checked = admission::parse::<T>(&sample.payload().to_bytes())
            .and_then(|message| check(&self.admission, &message).map(|()| message));
        match checked {
            Ok(message) => {
                self.heard = Instant::now();
                Some(message)
            }
            Err(refusal) => {
                self.refuse(sample, refusal);
                None
            }
        }
    }

    /// Counts a refused message; the first of each reason is named.
    fn refuse(&mut self, sample: &Sample, refusal: Refusal) {
        let refused = &mut self.counts.refused;
        let first = refused.of(refusal.reason) == 0;
        refused.count(refusal.reason);
        if first {
            common::status!(
                "bridge: warning: refused a message on {} ({}): {}; the next ones refused for this reason are counted only",
                sample.key_expr(),
                refusal.reason.name(),
                refusal.detail
            );
        }
    }

    fn over(&mut self) -> Option<FeedOver> {
        let c = &mut self.counts;
        match (self.ended_at, c.last_health) {
            (Some(at), Some(h)) => {
                let all_came = c.received >= h.forwarded
                    && c.ends_received >= h.ends_forwarded
                    && c.samples_received >= h.samples_forwarded;
                if !all_came && at.elapsed() <= AFTER_LAST {
                    return None;
                }
                c.ended = true;
                c.lost = Some(h.forwarded.saturating_sub(c.received));
                c.ends_lost = Some(h.ends_forwarded.saturating_sub(c.ends_received));
                c.samples_lost = Some(h.samples_forwarded.saturating_sub(c.samples_received));
                Some(FeedOver::Ended)
            }
            _ => {
                let silent = self.heard.elapsed();
                (silent > self.silence_timeout).then_some(FeedOver::Silent(silent))
            }
        }
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }
}
