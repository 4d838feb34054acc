//! The way back: on another machine, the robot's predictions and their ends of stream from
//! Zenoh into that machine's own `terrain/predictions` service, as its classifier sent them, so
//! that the stock `recorder` there (or any reader of the service) takes them as if the robot's
//! pipeline ran beside it, and writes the same report.
//!
//! The republisher stands where the classifier would: it waits for its readers before it
//! listens to the robot, and it sends past a reader that died as the classifier does.

use std::path::PathBuf;
use std::time::Duration;

use common::messages::PredictionsEnd;
use common::model_file::read_metadata_and_id;
use common::transport::{self, PREDICTION_TOPIC, PredictionTopics, WaitForReadersError};
use zenoh::Wait;

use crate::access::Side;
use crate::admission::Refusal;
use crate::feed::{FeedCounts, FeedOver, Heard, RobotFeed, RobotSilent};
use crate::message::predictions_key;
use crate::session::ZenohOptions;

/// How long a send waits for a live reader that stopped taking predictions before it fails:
/// the robot's predictions then stop here, with a message, rather than pile up in Zenoh.
const STALLED_READER: Duration = Duration::from_secs(2);

#[derive(Debug, Clone)]
pub struct RepublishSettings {
    pub prefix: String,
    /// The robot's model file: names the classes, and the predictions must come from it.
    pub model: PathBuf,
    pub zenoh: ZenohOptions,
    /// Readers (recorders) of this machine to wait for before listening to the robot.
    pub readers: usize,
    pub silence_timeout: Duration,
}

#[derive(Debug, thiserror::Error)]
pub enum RepublishError {
    #[error(transparent)]
    Model(#[from] common::model_file::ModelFileError),
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    #[error(transparent)]
    Readers(#[from] WaitForReadersError),
    #[error("{0}")]
    Zenoh(String),
    #[error(transparent)]
    Silent(#[from] RobotSilent),
}

/// What the republisher handed on.
#[derive(Debug, Clone, PartialEq)]
pub struct RepublishSummary {
    pub feed: FeedCounts,
    /// Predictions and ends sent into this machine's `terrain/predictions`.
    pub republished: u64,
    pub ends_republished: u64,
}

impl RepublishSummary {
    pub fn line(&self) -> String {
        format!(
            "{}; {} predictions and {} ends of stream republished into {:?}",
            self.feed.line(),
            self.republished,
            self.ends_republished,
            PREDICTION_TOPIC.name
        )
    }
}

/// Republishes until the robot's bridge sends its last message (then `Ok`), goes silent (then
/// `Err`, naming what came), or SIGINT / SIGTERM.
pub fn republish(settings: &RepublishSettings) -> Result<RepublishSummary, RepublishError> {
    let (metadata, model_id) = read_metadata_and_id(&settings.model)?;
    let session = settings.zenoh.open(Side::Far).map_err(RepublishError::Zenoh)?;
    let node = transport::process_node("bridge", &settings.prefix)?;
    let topics = PredictionTopics::open(&node)?;
    let writer = topics.writer(STALLED_READER)?;
    if settings.readers > 0 {
        common::status!(
            "bridge: waiting for {} reader(s) on {:?}",
            settings.readers,
            PREDICTION_TOPIC.name
        );
    }
    writer.wait_for_readers(settings.readers, None)?;
    let robot = &settings.zenoh.robot;
    let mut feed =
        RobotFeed::subscribe(&session, robot, settings.silence_timeout).map_err(RepublishError::Zenoh)?;
    common::status!(
        "bridge: {} predictions of {} -> {:?} of this machine ({})",
        model_id.name(),
        predictions_key(robot),
        PREDICTION_TOPIC.name,
        settings.zenoh.describe()
    );
    common::output!("ready");

    let (mut republished, mut ends_republished) = (0, 0);
    let over = loop {
        let polled = feed.poll(|heard| -> Result<Option<Refusal>, RepublishError> {
            match heard {
                Heard::Prediction { prediction, .. } => {
                    // Of another model, or naming a class it has not: counted by the feed.
                    let prediction = match prediction.to_prediction(model_id, &metadata.class_names) {
                        Ok(prediction) => prediction,
                        Err(refusal) => return Ok(Some(refusal)),
                    };
                    // A reader that died with a full buffer is removed, as by the classifier.
                    let cleaned = writer.send(&node, prediction)?;
                    if cleaned > 0 {
                        common::status!("bridge: a reader died; removed {cleaned} dead node(s) and went on");
                    }
                    republished += 1;
                }
                Heard::End(end) => {
                    writer.send_end(PredictionsEnd::from(&end))?;
                    ends_republished += 1;
                }
                // Counted by the feed; the way back carries predictions.
                Heard::Sample(_) => {}
            }
            Ok(None)
        });
        match polled {
            Ok(None) => {}
            Ok(Some(over)) => break Ok(over),
            Err(e) => break Err(e),
        }
    };
    let summary = RepublishSummary {
        feed: feed.counts(),
        republished,
        ends_republished,
    };
    let _ = session.close().wait();
    match over {
        Err(e) => Err(e),
        Ok(FeedOver::Silent(silent)) => Err(RepublishError::Silent(RobotSilent {
            robot: robot.clone(),
            silent,
            summary: summary.line(),
        })),
        Ok(FeedOver::Ended | FeedOver::Stopped) => Ok(summary),
    }
}
