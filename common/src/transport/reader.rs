//! The reading end of a topic: woken by the writer's events, answering its hello on a topic
//! with a handshake.

use core::fmt::Debug;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use super::services::TopicServices;
use super::topic::HELLO_EVENT;
use super::{Ipc, TransportError};

impl<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> TopicServices<M, E> {
    pub fn reader(&self) -> Result<TopicReader<M, E>, TransportError> {
        let context = |what: &str| format!("could not create the {what} of {:?}", self.topic.name);
        // The listener first: a writer's hello that comes while the subscribers are being
        // created is then waiting in it.
        let listener = self
            .events
            .listener_builder()
            .create()
            .map_err(|e| TransportError::new(context("listener"), e))?;
        let ready = match &self.ready {
            Some(ready) => Some(
                ready
                    .notifier_builder()
                    .create()
                    .map_err(|e| TransportError::new(context("readiness notifier"), e))?,
            ),
            None => None,
        };
        Ok(TopicReader {
            listener,
            messages: self
                .messages
                .subscriber_builder()
                .create()
                .map_err(|e| TransportError::new(context("subscriber"), e))?,
            ends: self
                .ends
                .subscriber_builder()
                .create()
                .map_err(|e| TransportError::new(context("end-of-stream subscriber"), e))?,
            ready,
        })
    }
}

/// The reading end of a topic.
pub struct TopicReader<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> {
    listener: Listener<Ipc>,
    messages: Subscriber<Ipc, M, ()>,
    ends: Subscriber<Ipc, E, ()>,
    /// The answer to a writer's hello; topics with a handshake only.
    ready: Option<Notifier<Ipc>>,
}

impl<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + Copy + 'static> TopicReader<M, E> {
    /// The listener to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    /// Consumes the pending wake-ups (a wake-up left unconsumed would wake the WaitSet again at
    /// once) and answers a writer's hello; the messages are then read with
    /// [`TopicReader::receive`]. Returns whether a writer said hello (a new or restarted one).
    pub fn handle_wakeups(&self) -> Result<bool, TransportError> {
        let mut hello = false;
        self.listener
            .try_wait(|event| hello |= event.id == HELLO_EVENT)
            .map_err(|e| TransportError::new("could not read the listener's events", e))?;
        if hello {
            self.messages
                .update_connections()
                .and_then(|()| self.ends.update_connections())
                .map_err(|e| TransportError::new("could not attach to a new writer", e))?;
            if let Some(ready) = &self.ready {
                ready
                    .notify()
                    .map_err(|e| TransportError::new("could not answer a writer's hello", e))?;
            }
        }
        Ok(hello)
    }

    /// The next message, if any, borrowed from shared memory.
    pub fn receive(&self) -> Result<Option<Sample<Ipc, M, ()>>, TransportError> {
        self.messages
            .receive()
            .map_err(|e| TransportError::new("could not receive a message", e))
    }

    /// The next end-of-stream message, if any. Read after [`TopicReader::receive`] returned
    /// `None`: an end is sent after the stream's last message.
    pub fn receive_end(&self) -> Result<Option<E>, TransportError> {
        self.ends
            .receive()
            .map(|sample| sample.map(|s| *s))
            .map_err(|e| TransportError::new("could not receive an end-of-stream message", e))
    }
}
