//! What Zenoh tells only in its traces, read by the bridge: the refusals of its access control
//! ([`crate::access_log`]) and the links it closes for a stalled peer ([`crate::stalls`]).
//! Nothing else of Zenoh's tracing is listened to, so its other callsites stay disabled.

use std::fmt;

use tracing::Event;
use tracing::field::{Field, Visit};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// Listens to those traces, once per process.
pub fn install() {
    let subscriber = tracing_subscriber::registry()
        .with(crate::access_log::layer())
        .with(crate::stalls::layer());
    // Fails only when a subscriber is installed already: the first one stays.
    let _ = subscriber.try_init();
}

/// An event's message, as text.
pub fn message_of(event: &Event<'_>) -> String {
    let mut message = Message(String::new());
    event.record(&mut message);
    message.0
}

/// The `message` field of an event.
struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}
