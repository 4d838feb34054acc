//! The writing end of a topic: the one writer, the handshake with its readers, and sends that
//! never hang on a reader that stopped, naming it instead.

use core::fmt::Debug;
use core::time::Duration;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;

use super::peer::{self, Peer};
use super::services::TopicServices;
use super::topic::{DATA_EVENT, END_EVENT, HELLO_EVENT};
use super::{Ipc, TransportError};

/// How long a new writer waits for the writer it replaces to be gone (a restarted process
/// whose predecessor is still stopping) before it refuses to start beside it.
const TAKE_OVER_WITHIN: Duration = Duration::from_millis(500);

/// Why a writer stopped waiting for its readers.
#[derive(Debug, thiserror::Error)]
pub enum WaitForReadersError {
    #[error("no reader of {topic:?} connected within {waited:?}")]
    TimedOut { topic: &'static str, waited: Duration },
    #[error("stopped by a termination request while waiting for a reader of {0:?}")]
    Terminated(&'static str),
}

/// The subscriber ports a send gave up on, set by the backpressure handler and taken by the
/// send that failed. iceoryx2 goes on delivering to the other readers after giving up on one,
/// so these are the only readers that missed the message.
type StalledReaders = Arc<Mutex<Vec<u128>>>;

impl<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> TopicServices<M, E> {
    /// The writer of this topic. Only one may exist, in any process and language (the service
    /// has room for one publisher): while another lives, this one is refused within
    /// half a second, naming the process that writes. `give_up_after` bounds how long
    /// a send waits for a full reader of a lossless topic.
    pub fn writer(&self, give_up_after: Duration) -> Result<TopicWriter<'_, M, E>, TransportError> {
        let stalled = StalledReaders::default();
        let handler = |stalled: StalledReaders| {
            move |info: &BackpressureInfo| {
                if info.elapsed_time >= give_up_after {
                    // At most one entry per reader: the service's subscriber limit bounds it.
                    stalled
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .push(info.receiver_port_id);
                    BackpressureAction::DiscardDataAndFail
                } else {
                    // Leave the core to the reader once a quick retry did not help: the machine
                    // may have as few cores as the pipeline has processes.
                    if info.retries > 64 {
                        std::thread::sleep(Duration::from_micros(20));
                    }
                    BackpressureAction::Retry
                }
            }
        };
        let context = |what: &str| format!("could not create the {what} of {:?}", self.topic.name);
        let started = Instant::now();
        let messages = loop {
            let created = self
                .messages
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                .set_backpressure_handler(handler(stalled.clone()))
                .create();
            match created {
                Ok(publisher) => break publisher,
                Err(PublisherCreateError::ExceedsMaxSupportedPublishers)
                    if started.elapsed() < TAKE_OVER_WITHIN =>
                {
                    // A writer that died is removed; a live one is waited for, briefly.
                    super::remove_dead_nodes(&self.config);
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                    let writers = peer::writers_of(&self.config, &self.messages);
                    return Err(TransportError::refused(format!(
                        "{:?} already has its one writer: {}; a topic takes one writer only: stop it first, or give this run its own --prefix",
                        self.topic.name,
                        if writers.is_empty() {
                            "a process that is stopping".to_owned()
                        } else {
                            peer::describe(&writers)
                        }
                    )));
                }
                Err(e) => return Err(TransportError::new(context("publisher"), e)),
            }
        };
        let ends = self
            .ends
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(handler(stalled.clone()))
            .create()
            .map_err(|e| TransportError::new(context("end-of-stream publisher"), e))?;
        let notifier = self
            .events
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::new(context("notifier"), e))?;
        let ready = match &self.ready {
            Some(ready) => Some(
                ready
                    .listener_builder()
                    .create()
                    .map_err(|e| TransportError::new(context("readiness listener"), e))?,
            ),
            None => None,
        };
        Ok(TopicWriter {
            services: self,
            messages,
            ends,
            notifier,
            ready,
            stalled,
        })
    }
}

/// The writing end of a topic.
pub struct TopicWriter<'a, M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> {
    services: &'a TopicServices<M, E>,
    messages: Publisher<Ipc, M, ()>,
    ends: Publisher<Ipc, E, ()>,
    notifier: Notifier<Ipc>,
    /// The readers' answers to the hello; topics with a handshake only.
    ready: Option<Listener<Ipc>>,
    stalled: StalledReaders,
}

impl<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> TopicWriter<'_, M, E> {
    /// The readiness handshake (see the module documentation): returns once `readers` readers
    /// have attached. Nothing may be sent before, or it may be lost. A topic without a
    /// handshake (a lossy one) waits for nobody: this returns at once.
    pub fn wait_for_readers(
        &self,
        readers: usize,
        timeout: Option<Duration>,
    ) -> Result<(), WaitForReadersError> {
        let Some(ready) = &self.ready else {
            return Ok(());
        };
        let started = Instant::now();
        let name = self.services.topic.name;
        let mut attached = 0;
        while attached < readers {
            if timeout.is_some_and(|t| started.elapsed() >= t) {
                return Err(WaitForReadersError::TimedOut {
                    topic: name,
                    waited: started.elapsed(),
                });
            }
            if super::stop::termination_requested() {
                return Err(WaitForReadersError::Terminated(name));
            }
            if self.services.reader_count() < readers {
                std::thread::sleep(Duration::from_millis(2));
                continue;
            }
            self.connect_new_readers();
            // The hello is repeated until enough answers came: one reader may have been busy.
            // A failed notify is retried with the next hello.
            let _ = self.notifier.notify_with_custom_event_id(HELLO_EVENT);
            // Interrupted by a signal: the termination check above decides.
            let _ = ready.timed_wait(|_| attached += 1, Duration::from_millis(50));
        }
        Ok(())
    }

    /// Connects readers that appeared since the last send (a restarted reader, or a late
    /// one, which then gets the topic's history); every send does it too.
    pub fn connect_new_readers(&self) {
        // A failure here concerns one reader's connection and is retried by the next send.
        let _ = self.messages.update_connections();
        let _ = self.ends.update_connections();
    }

    /// Sends one message, written straight into shared memory, without waking the reader:
    /// call [`TopicWriter::notify`] after a burst. Returns how many readers it reached (0: no
    /// reader is connected, and the message is gone). A reader of a lossless topic that has
    /// taken nothing for the writer's bound fails the send, and the error names it.
    pub fn send(&self, message: M) -> Result<usize, TransportError> {
        self.deliver(message)?
            .map_err(|missed| self.stalled_error(&missed))
    }

    /// Sends like [`TopicWriter::send`], but a reader that died with its buffer full, which
    /// blocks every send until the writer's bound, is removed through iceoryx2's dead-node
    /// cleanup, so that a restarted reader can take over. The other readers got the message
    /// already, so it is not sent again. Returns the readers now connected and the dead nodes
    /// removed; a live reader that stopped taking messages is still an error.
    pub fn send_past_dead_readers(
        &self,
        node: &Node<Ipc>,
        message: M,
    ) -> Result<(usize, u64), TransportError> {
        match self.deliver(message)? {
            Ok(reached) => Ok((reached, 0)),
            Err(missed) => {
                let messages = &self.services.messages;
                if !missed
                    .iter()
                    .all(|&port| peer::reader_is_dead(&self.services.config, messages, port))
                {
                    return Err(self.stalled_error(&missed));
                }
                let cleaned = node.try_cleanup_dead_nodes().cleanups;
                Ok((self.services.reader_count(), cleaned))
            }
        }
    }

    /// Delivers one message to every reader that takes it: `Ok(Err(ports))` names the
    /// readers' ports that missed it because they took nothing for the writer's bound.
    fn deliver(&self, message: M) -> Result<Result<usize, Vec<u128>>, TransportError> {
        let sample = self.messages.loan_uninit().map_err(|e| {
            TransportError::new(
                format!("could not loan a message of {:?}", self.services.topic.name),
                e,
            )
        })?;
        let sent = sample.write_payload(message).send();
        let missed = core::mem::take(&mut *self.stalled.lock().unwrap_or_else(PoisonError::into_inner));
        match sent {
            Ok(reached) => Ok(Ok(reached)),
            Err(e) if missed.is_empty() => Err(TransportError::new(
                format!("could not send a message of {:?}", self.services.topic.name),
                e,
            )),
            Err(_) => Ok(Err(missed)),
        }
    }

    /// The failure of a send that readers on these ports missed, naming each that still exists.
    fn stalled_error(&self, missed: &[u128]) -> TransportError {
        let named: Vec<Peer> = missed
            .iter()
            .filter_map(|&port| peer::reader_with_port(&self.services.config, &self.services.messages, port))
            .collect();
        let readers = if named.is_empty() {
            "a reader that is gone".to_owned()
        } else {
            peer::describe(&named)
        };
        TransportError::refused(format!(
            "a reader of {:?} stopped taking messages (it may have stalled or died): {readers}",
            self.services.topic.name
        ))
    }

    /// Wakes the readers.
    pub fn notify(&self) -> Result<(), TransportError> {
        self.notifier
            .notify_with_custom_event_id(DATA_EVENT)
            .map(|_| ())
            .map_err(|e| {
                TransportError::new(
                    format!("could not notify the readers of {:?}", self.services.topic.name),
                    e,
                )
            })
    }

    /// Sends an end-of-stream message and wakes the readers.
    pub fn send_end(&self, end: E) -> Result<(), TransportError> {
        self.ends.send_copy(end).map_err(|e| {
            TransportError::new(
                format!("could not send the end of {:?}", self.services.topic.name),
                e,
            )
        })?;
        self.notifier
            .notify_with_custom_event_id(END_EVENT)
            .map(|_| ())
            .map_err(|e| {
                TransportError::new(
                    format!("could not notify the readers of {:?}", self.services.topic.name),
                    e,
                )
            })
    }
}
