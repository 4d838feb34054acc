//! The settings every service of a topic is opened with, and the refusal of a service that
//! exists with others: a client of another version or language that created it with other
//! limits, another payload, or no contract version. iceoryx2 only says which setting failed;
//! the refusal prints what this build expects beside what it found, so that the author of the
//! other client can fix it.

use core::fmt;

use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
use iceoryx2::service::static_config::StaticConfig;

use super::Ipc;
use super::topic::{CONTRACT_KEY, CONTRACT_VERSION};

/// What a publish-subscribe service of the contract is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct MessageSettings {
    pub payload: PayloadType,
    pub max_writers: usize,
    pub max_readers: usize,
    pub reader_buffer: usize,
    pub history: usize,
    pub borrowed: usize,
    pub lossy: bool,
    pub max_nodes: usize,
}

/// A payload as iceoryx2 compares it: its type name, size and alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct PayloadType {
    pub name: &'static str,
    pub size: usize,
    pub alignment: usize,
}

impl PayloadType {
    pub fn of<T: ZeroCopySend>() -> Self {
        Self {
            // SAFETY: `type_name` is only unsafe to implement; reading it is always fine.
            name: unsafe { <T as ZeroCopySend>::type_name() },
            size: core::mem::size_of::<T>(),
            alignment: core::mem::align_of::<T>(),
        }
    }
}

/// What an event service of the contract is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct EventSettings {
    pub max_notifiers: usize,
    pub max_listeners: usize,
    pub max_nodes: usize,
}

impl fmt::Display for MessageSettings {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "payload {} ({} bytes, alignment {}), at least {} publisher(s), {} subscribers, subscriber buffer {}, history {}, {} borrowed samples, {} nodes, safe overflow {}",
            self.payload.name,
            self.payload.size,
            self.payload.alignment,
            self.max_writers,
            self.max_readers,
            self.reader_buffer,
            self.history,
            self.borrowed,
            self.max_nodes,
            on_off(self.lossy),
        )
    }
}

impl fmt::Display for EventSettings {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "at least {} notifiers, {} listeners, {} nodes",
            self.max_notifiers, self.max_listeners, self.max_nodes
        )
    }
}

fn on_off(on: bool) -> &'static str {
    if on { "on" } else { "off" }
}

/// The contract version a service was created with, as its attribute says.
fn contract_of(config: &StaticConfig) -> String {
    let Ok(key) = AttributeKey::new(CONTRACT_KEY.as_bytes()) else {
        return "unknown".to_owned();
    };
    match config.attributes().key_value(&key, 0) {
        Some(version) => format!("contract {version}"),
        None => format!("no {CONTRACT_KEY} attribute"),
    }
}

/// The requirement a service is opened with, and the attribute it is created with.
#[expect(
    clippy::expect_used,
    reason = "a constant key and value, well within iceoryx2's lengths and attribute count"
)]
pub(crate) fn contract_verifier() -> AttributeVerifier {
    let key = AttributeKey::new(CONTRACT_KEY.as_bytes()).expect("a valid attribute key");
    let value = AttributeValue::new(CONTRACT_VERSION.as_bytes()).expect("a valid attribute value");
    AttributeVerifier::new()
        .require(&key, &value)
        .expect("one attribute fits")
}

/// Why an existing service could not be opened: what was expected beside what was found, or
/// `None` when no such service exists (the failure is then of another kind).
pub(crate) fn mismatch(config: &Config, name: &ServiceName, expected: &MessageSettings) -> Option<String> {
    let details = Ipc::details(name, config, MessagingPattern::PublishSubscribe).ok()??;
    let found = &details.static_details;
    let settings = found.publish_subscribe();
    let payload = &settings.message_type_details().payload;
    Some(format!(
        "this build (contract {CONTRACT_VERSION}) expects {expected}; the service has payload {} ({} bytes, alignment {}), {} publisher(s), {} subscribers, subscriber buffer {}, history {}, {} borrowed samples, {} nodes, safe overflow {}, {}",
        payload.type_name(),
        payload.size(),
        payload.alignment(),
        settings.max_publishers(),
        settings.max_subscribers(),
        settings.subscriber_max_buffer_size(),
        settings.history_size(),
        settings.subscriber_max_borrowed_samples(),
        settings.max_nodes(),
        on_off(settings.has_safe_overflow()),
        contract_of(found),
    ))
}

/// [`mismatch`] for an event service.
pub(crate) fn event_mismatch(
    config: &Config,
    name: &ServiceName,
    expected: &EventSettings,
) -> Option<String> {
    let details = Ipc::details(name, config, MessagingPattern::Event).ok()??;
    let found = &details.static_details;
    let settings = found.event();
    Some(format!(
        "this build (contract {CONTRACT_VERSION}) expects {expected}; the service has {} notifiers, {} listeners, {} nodes, {}",
        settings.max_notifiers(),
        settings.max_listeners(),
        settings.max_nodes(),
        contract_of(found),
    ))
}
