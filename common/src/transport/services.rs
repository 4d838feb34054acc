//! The services of one topic, opened with the contract's settings ([`super::topic`]) and its
//! version attribute, so that every client, in any language, meets the same ones.

use core::fmt::Debug;

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::service_settings::{self, EventSettings, MessageSettings, PayloadType};
use super::topic::{END_BUFFER, MAX_BORROWED, MAX_NOTIFIERS, MAX_WRITERS, Topic};
use super::{Ipc, TransportError};
use crate::messages::{EndOfStream, Prediction, PredictionsEnd, SensorSample};

/// The services of one topic.
pub struct TopicServices<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> {
    pub(super) topic: Topic,
    /// The run's iceoryx2 configuration, to name the processes attached.
    pub(super) config: Config,
    pub(super) messages: publish_subscribe::PortFactory<Ipc, M, ()>,
    pub(super) ends: publish_subscribe::PortFactory<Ipc, E, ()>,
    pub(super) events: event::PortFactory<Ipc>,
    /// Readers -> writer: "attached", the answer to the writer's hello; topics with a
    /// handshake only.
    pub(super) ready: Option<event::PortFactory<Ipc>>,
}

/// The services of [`SENSOR_TOPIC`](super::SENSOR_TOPIC) and
/// [`SAMPLE_MONITOR_TOPIC`](super::SAMPLE_MONITOR_TOPIC).
pub type SensorServices = TopicServices<SensorSample, EndOfStream>;
/// The services of [`PREDICTION_TOPIC`](super::PREDICTION_TOPIC) and
/// [`LIVE_PREDICTION_TOPIC`](super::LIVE_PREDICTION_TOPIC).
pub type PredictionServices = TopicServices<Prediction, PredictionsEnd>;

pub(super) fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|e| TransportError::new(format!("service name {name:?}"), e))
}

fn open_messages<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
    settings: &MessageSettings,
) -> Result<publish_subscribe::PortFactory<Ipc, T, ()>, TransportError> {
    let service = service_name(name)?;
    node.service_builder(&service)
        .publish_subscribe::<T>()
        .enable_safe_overflow(settings.lossy)
        .history_size(settings.history)
        .subscriber_max_buffer_size(settings.reader_buffer)
        .subscriber_max_borrowed_samples(settings.borrowed)
        .max_publishers(settings.max_writers)
        .max_subscribers(settings.max_readers)
        .max_nodes(settings.max_nodes)
        .open_or_create_with_attributes(&service_settings::contract_verifier())
        .map_err(|e| match service_settings::mismatch(node.config(), &service, settings) {
            Some(found) => TransportError::refused(format!(
                "the iceoryx2 service {name:?} exists with other settings ({e:?}): {found}. It was created by another client or version: stop it, or give this run its own --prefix"
            )),
            None => TransportError::new(format!("could not open or create the iceoryx2 service {name:?}"), e),
        })
}

fn open_events(
    node: &Node<Ipc>,
    name: &str,
    settings: &EventSettings,
) -> Result<event::PortFactory<Ipc>, TransportError> {
    let service = service_name(name)?;
    node.service_builder(&service)
        .event()
        .max_notifiers(settings.max_notifiers)
        .max_listeners(settings.max_listeners)
        .max_nodes(settings.max_nodes)
        .open_or_create_with_attributes(&service_settings::contract_verifier())
        .map_err(|e| match service_settings::event_mismatch(node.config(), &service, settings) {
            Some(found) => TransportError::refused(format!(
                "the iceoryx2 event service {name:?} exists with other settings ({e:?}): {found}. It was created by another client or version: stop it, or give this run its own --prefix"
            )),
            None => TransportError::new(format!("could not open or create the event service {name:?}"), e),
        })
}

impl Topic {
    /// The settings of the topic's message service for payload `T`.
    pub(crate) fn message_settings<T: ZeroCopySend>(&self) -> MessageSettings {
        MessageSettings {
            payload: PayloadType::of::<T>(),
            max_writers: MAX_WRITERS,
            max_readers: self.max_readers,
            reader_buffer: self.reader_buffer,
            history: self.history,
            borrowed: MAX_BORROWED,
            lossy: self.lossy,
            max_nodes: self.max_nodes(),
        }
    }

    /// The settings of the topic's end-of-stream service for payload `E`.
    pub(crate) fn end_settings<E: ZeroCopySend>(&self) -> MessageSettings {
        MessageSettings {
            reader_buffer: END_BUFFER,
            history: 0,
            ..self.message_settings::<E>()
        }
    }

    /// The settings of the wake-up event service (writer -> readers).
    pub(crate) fn event_settings(&self) -> EventSettings {
        EventSettings {
            max_notifiers: MAX_NOTIFIERS,
            max_listeners: self.max_readers,
            max_nodes: self.max_nodes(),
        }
    }

    /// The settings of the `.../ready` event service (readers -> writer).
    pub(crate) fn ready_settings(&self) -> EventSettings {
        EventSettings {
            max_notifiers: self.max_readers,
            max_listeners: MAX_NOTIFIERS,
            max_nodes: self.max_nodes(),
        }
    }
}

impl<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> TopicServices<M, E> {
    /// Opens the topic's services, or creates them with the contract's settings. A service
    /// that exists with other settings, another payload or another contract version is
    /// refused, with what was expected and what was found.
    pub fn open(node: &Node<Ipc>, topic: Topic) -> Result<Self, TransportError> {
        let ready = if topic.has_handshake() {
            Some(open_events(node, &topic.ready_name(), &topic.ready_settings())?)
        } else {
            None
        };
        Ok(Self {
            topic,
            config: node.config().clone(),
            messages: open_messages(node, topic.name, &topic.message_settings::<M>())?,
            ends: open_messages(node, topic.end_name, &topic.end_settings::<E>())?,
            events: open_events(node, topic.name, &topic.event_settings())?,
            ready,
        })
    }

    pub fn topic(&self) -> Topic {
        self.topic
    }

    /// Readers connected to the message service now.
    pub fn reader_count(&self) -> usize {
        self.messages.dynamic_config().number_of_subscribers()
    }

    /// Writers connected to the message service now.
    pub fn writer_count(&self) -> usize {
        self.messages.dynamic_config().number_of_publishers()
    }
}
