//! Where a writer of predictions (the classifier, or `bridge republish` standing in for it)
//! sends each one: first the lossless [`PREDICTION_TOPIC`], whose readers it waits for (the
//! recorder and the declared readers), then the lossy [`LIVE_PREDICTION_TOPIC`] for the robot's
//! own software, which never holds it up.

use core::time::Duration;

use iceoryx2::prelude::*;

use super::topic::{LIVE_PREDICTION_TOPIC, PREDICTION_TOPIC};
use super::{Ipc, PredictionServices, TopicWriter, TransportError, WaitForReadersError};
use crate::messages::{Prediction, PredictionsEnd};

/// The services of both prediction topics.
pub struct PredictionTopics {
    lossless: PredictionServices,
    live: PredictionServices,
}

/// The writers of both prediction topics.
pub struct PredictionOutlet<'a> {
    lossless: TopicWriter<'a, Prediction, PredictionsEnd>,
    live: TopicWriter<'a, Prediction, PredictionsEnd>,
}

impl PredictionTopics {
    pub fn open(node: &Node<Ipc>) -> Result<Self, TransportError> {
        Ok(Self {
            lossless: PredictionServices::open(node, PREDICTION_TOPIC)?,
            live: PredictionServices::open(node, LIVE_PREDICTION_TOPIC)?,
        })
    }

    /// The writers; `give_up_after` bounds how long a send waits for a lossless reader.
    pub fn writer(&self, give_up_after: Duration) -> Result<PredictionOutlet<'_>, TransportError> {
        Ok(PredictionOutlet {
            lossless: self.lossless.writer(give_up_after)?,
            live: self.live.writer(give_up_after)?,
        })
    }
}

impl PredictionOutlet<'_> {
    /// Waits for `readers` readers of the lossless topic ([`TopicWriter::wait_for_readers`]).
    pub fn wait_for_readers(
        &self,
        readers: usize,
        timeout: Option<Duration>,
    ) -> Result<(), WaitForReadersError> {
        self.lossless.wait_for_readers(readers, timeout)
    }

    /// Sends one prediction to both topics and wakes their readers; a lossless reader that
    /// died with a full buffer is removed ([`TopicWriter::send_past_dead_readers`]). Returns
    /// the dead nodes removed.
    pub fn send(&self, node: &Node<Ipc>, prediction: Prediction) -> Result<u64, TransportError> {
        let (_, cleaned) = self.lossless.send_past_dead_readers(node, prediction)?;
        self.lossless.notify()?;
        self.live.send(prediction)?;
        self.live.notify()?;
        Ok(cleaned)
    }

    /// Hands the live topic's history to readers that connected since the last prediction:
    /// call it now and then when predictions are rare.
    pub fn connect_late_readers(&self) {
        self.live.connect_new_readers();
    }

    /// Sends a stream's end to both topics, after its last prediction.
    pub fn send_end(&self, end: PredictionsEnd) -> Result<(), TransportError> {
        self.lossless.send_end(end)?;
        self.live.send_end(end)
    }
}
