//! Links Zenoh closed because the peer took nothing while their queue was full, for
//! `--stall-timeout`: each is logged with the peer's name when access control learnt it, and
//! counted ([`closed`]), so that a subscriber that stalls and is cut off is said, not silent.
//!
//! Zenoh tells it only as an error trace, read here from Zenoh 1.10's wording (`Unable to push
//! non droppable network message to ZID. Closing transport!`); the end-to-end test of a
//! stalled subscriber fails if it changes.

use std::sync::atomic::{AtomicU64, Ordering};

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::filter::Targets;
use tracing_subscriber::layer::{Context, Layer};
use tracing_subscriber::registry::LookupSpan;

/// Where Zenoh's unicast transport traces what it sends.
const TARGET: &str = "zenoh_transport::unicast::universal::tx";

static CLOSED: AtomicU64 = AtomicU64::new(0);

/// Links closed for a stalled peer in this process so far.
pub fn closed() -> u64 {
    CLOSED.load(Ordering::Relaxed)
}

/// What reads Zenoh's traces of a link closed for a stalled peer, and only those.
pub fn layer<S: Subscriber + for<'a> LookupSpan<'a>>() -> impl Layer<S> {
    Listener.with_filter(Targets::new().with_target(TARGET, Level::ERROR))
}

/// The stalled peer's Zenoh id, when `message` says its link is being closed for it.
fn stalled_peer(message: &str) -> Option<&str> {
    message
        .strip_prefix("Unable to push non droppable network message to ")?
        .strip_suffix(". Closing transport!")
}

struct Listener;

impl<S: Subscriber> Layer<S> for Listener {
    fn on_event(&self, event: &Event<'_>, _: Context<'_, S>) {
        let message = crate::traces::message_of(event);
        if let Some(zid) = stalled_peer(&message) {
            CLOSED.fetch_add(1, Ordering::Relaxed);
            let name = crate::access_log::name_of(zid).unwrap_or_else(|| zid.to_owned());
            common::status!(
                "bridge: warning: peer {name} took nothing for --stall-timeout while its queue was full: its link is closed, so that it holds up no other subscriber (it may join again)"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenohs_trace_of_a_closed_link_names_the_peer() {
        assert_eq!(
            stalled_peer("Unable to push non droppable network message to 2db6e685. Closing transport!"),
            Some("2db6e685")
        );
        assert_eq!(stalled_peer("Unable to push a message"), None);
    }
}
