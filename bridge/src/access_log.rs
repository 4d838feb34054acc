//! Each peer refused by Zenoh's access control, by name, and a count of what it was refused
//! ([`refused`], reported by the far side as `refused.access_control`).
//!
//! Zenoh tells its decisions only as traces, read here from Zenoh 1.10's wording (the
//! end-to-end test over TLS fails if it changes). For a key a peer uses, Zenoh works out
//! every permission of that peer on it (`caching permissions for ...`, then decisions on each
//! kind of message in a fixed order, the last `Declare Liveliness Subscriber`, each naming the
//! peer: its Zenoh id, network interface, certificate's common name and link); those name the
//! peer but refuse nothing. Each message is then decided from that cache, by Zenoh id only
//! (`Using cached result: ZID is unauthorized to Put (ingress) on KEY`), or, without one,
//! afresh with the peer's name: those are the refusals, counted, and the first of each peer,
//! kind and key logged with the name learnt for its id, at most `MAX_LOGGED` (100) lines.

use std::cell::Cell;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::filter::Targets;
use tracing_subscriber::layer::{Context, Layer};
use tracing_subscriber::registry::LookupSpan;

/// Where Zenoh's access control traces its decisions.
const TARGET: &str = "zenoh::net::routing::interceptor::access_control";
/// The last kind of message Zenoh decides on when it fills a key's cache
/// (`compute_keyexpr_cache`).
const LAST_CACHED_KIND: &str = "Declare Liveliness Subscriber";
/// Refusals named in the log; the ones after are counted only.
const MAX_LOGGED: usize = 100;
/// Peers whose names are kept: a peer is a connection, and the far side has a few.
const MAX_NAMES: usize = 256;

static REFUSED: AtomicU64 = AtomicU64::new(0);
static LOG: Mutex<AccessLog> = Mutex::new(AccessLog {
    names: BTreeMap::new(),
    logged: BTreeSet::new(),
});

thread_local! {
    /// Where Zenoh is in filling a key's cache on this thread.
    static FILLING: Cell<Fill> = const { Cell::new(Fill::Not) };
}

/// Where Zenoh is in filling a key's cache.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fill {
    Not,
    /// Deciding on each kind of message.
    Deciding,
    /// On the last kind: a peer of several subjects has one decision for each.
    Last,
}

/// Messages refused by access control in this process so far.
pub fn refused() -> u64 {
    REFUSED.load(Ordering::Relaxed)
}

/// The name access control learnt for a peer's Zenoh id, if it did.
pub fn name_of(zid: &str) -> Option<String> {
    lock().names.get(zid).cloned()
}

/// What reads Zenoh's access-control traces, and only those.
pub fn layer<S: Subscriber + for<'a> LookupSpan<'a>>() -> impl Layer<S> {
    Listener.with_filter(Targets::new().with_target(TARGET, Level::TRACE))
}

/// The log; a poisoned one still holds what it learnt.
fn lock() -> std::sync::MutexGuard<'static, AccessLog> {
    LOG.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// One of Zenoh's access-control traces.
#[derive(Debug, PartialEq, Eq)]
enum Trace<'a> {
    /// `ACL (ingress): caching permissions for ...`: decisions on every kind follow.
    Caching,
    /// `ZID on NAME is [un]authorized to WHAT on KEY`.
    Decided {
        zid: &'a str,
        name: &'a str,
        refused: bool,
        what: &'a str,
    },
    /// `Using cached result: ZID is [un]authorized to WHAT on KEY`.
    FromCache {
        zid: &'a str,
        refused: bool,
        what: &'a str,
    },
    /// `ZID did not match any configured ACL subject ...`: everything it sends is refused.
    Unknown {
        zid: &'a str,
    },
    Other,
}

impl<'a> Trace<'a> {
    fn of(message: &'a str) -> Trace<'a> {
        let decision = |text: &'a str| {
            let (who, rest) = text
                .split_once(" is unauthorized to ")
                .map(|(who, rest)| (who, (true, rest)))
                .or_else(|| {
                    text.split_once(" is authorized to ")
                        .map(|(who, rest)| (who, (false, rest)))
                })?;
            Some((who, rest))
        };
        if message.contains(": caching permissions for ") {
            return Trace::Caching;
        }
        if let Some(cached) = message.strip_prefix("Using cached result: ") {
            return match decision(cached) {
                Some((zid, (refused, what))) => Trace::FromCache { zid, refused, what },
                None => Trace::Other,
            };
        }
        if let Some((zid, _)) = message.split_once(" did not match any configured ACL subject") {
            return Trace::Unknown { zid };
        }
        match decision(message) {
            Some((who, (refused, what))) => match who.split_once(" on ") {
                Some((zid, name)) => Trace::Decided {
                    zid,
                    name,
                    refused,
                    what,
                },
                None => Trace::Other,
            },
            None => Trace::Other,
        }
    }
}

/// The names learnt for Zenoh ids, and the refusals logged.
struct AccessLog {
    names: BTreeMap<String, String>,
    logged: BTreeSet<(String, String)>,
}

impl AccessLog {
    fn take(&mut self, trace: Trace<'_>) {
        match trace {
            Trace::Caching => FILLING.set(Fill::Deciding),
            Trace::Decided {
                zid,
                name,
                refused,
                what,
            } => {
                if self.names.len() < MAX_NAMES || self.names.contains_key(zid) {
                    self.names.insert(zid.to_owned(), name.to_owned());
                }
                let last = what.starts_with(LAST_CACHED_KIND);
                match FILLING.get() {
                    Fill::Deciding if last => FILLING.set(Fill::Last),
                    Fill::Deciding => {}
                    Fill::Last if last => {}
                    Fill::Not | Fill::Last => {
                        FILLING.set(Fill::Not);
                        if refused {
                            self.refuse(zid, what);
                        }
                    }
                }
            }
            Trace::FromCache { zid, refused, what } => {
                // A fill that traced nothing (a peer of no subject) is over too.
                FILLING.set(Fill::Not);
                if refused {
                    self.refuse(zid, what);
                }
            }
            Trace::Unknown { zid } => {
                self.log(
                    zid,
                    "matches no subject: holds no certificate of the fleet",
                    format!("peer {zid} matches no subject of the access control (no certificate of the fleet): everything it sends is refused"),
                );
            }
            Trace::Other => {}
        }
    }

    fn refuse(&mut self, zid: &str, what: &str) {
        REFUSED.fetch_add(1, Ordering::Relaxed);
        let name = self.names.get(zid).map_or(zid, String::as_str).to_owned();
        self.log(
            zid,
            what,
            format!("{name} may not {what}; the next ones of this peer, kind and key are counted only"),
        );
    }

    /// Logs `line` the first time `zid` is refused `what`, up to [`MAX_LOGGED`] lines.
    fn log(&mut self, zid: &str, what: &str, line: String) {
        if self.logged.len() > MAX_LOGGED {
            return;
        }
        if self.logged.insert((zid.to_owned(), what.to_owned())) {
            match self.logged.len() > MAX_LOGGED {
                false => common::status!("bridge: access control refused {line}"),
                true => common::status!(
                    "bridge: access control refused {MAX_LOGGED} peers, kinds and keys by name; the next are counted only"
                ),
            }
        }
    }
}

struct Listener;

impl<S: Subscriber> Layer<S> for Listener {
    fn on_event(&self, event: &Event<'_>, _: Context<'_, S>) {
        let message = crate::traces::message_of(event);
        let trace = Trace::of(&message);
        if trace != Trace::Other {
            lock().take(trace);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NAME: &str = "Interface(lo)+CertCommonName(rogue-1)+Transport(Tls)+2db6";

    #[test]
    fn zenohs_traces_are_read() {
        assert_eq!(
            Trace::of("ACL (ingress): caching permissions for `terrain/r1/predictions` ..."),
            Trace::Caching
        );
        assert_eq!(
            Trace::of(&format!(
                "2db6 on {NAME} is unauthorized to Put (ingress) on terrain/r1/predictions"
            )),
            Trace::Decided {
                zid: "2db6",
                name: NAME,
                refused: true,
                what: "Put (ingress) on terrain/r1/predictions"
            }
        );
        assert_eq!(
            Trace::of("Using cached result: 2db6 is unauthorized to Put (ingress) on terrain/r1/predictions"),
            Trace::FromCache {
                zid: "2db6",
                refused: true,
                what: "Put (ingress) on terrain/r1/predictions"
            }
        );
        assert_eq!(
            Trace::of(
                "2db6 did not match any configured ACL subject. Default permission `Deny` will be applied on all messages"
            ),
            Trace::Unknown { zid: "2db6" }
        );
    }

    #[test]
    fn only_messages_decided_outside_a_cache_fill_are_refusals() {
        let mut log = AccessLog {
            names: BTreeMap::new(),
            logged: BTreeSet::new(),
        };
        let before = refused();
        let decided = |refused, what| Trace::Decided {
            zid: "2db6",
            name: NAME,
            refused,
            what,
        };
        // A fill: some kinds decided twice (the peer matches two subjects), the last once.
        log.take(Trace::Caching);
        for what in ["Query (ingress) on k", "Put (ingress) on k", "Put (ingress) on k"] {
            log.take(decided(true, what));
        }
        for _ in 0..2 {
            log.take(decided(true, "Declare Liveliness Subscriber (ingress) on k"));
        }
        assert_eq!(refused() - before, 0);
        assert_eq!(log.names["2db6"], NAME);
        // Then a message decided without a cache, one allowed, and two from the cache.
        log.take(decided(true, "Put (ingress) on terrain/r1/predictions"));
        log.take(decided(false, "Put (ingress) on terrain/r1/predictions"));
        for _ in 0..2 {
            log.take(Trace::FromCache {
                zid: "2db6",
                refused: true,
                what: "Put (ingress) on terrain/r1/predictions",
            });
        }
        // A fill that traced nothing ends at the next message decided from the cache.
        log.take(Trace::Caching);
        log.take(Trace::FromCache {
            zid: "2db6",
            refused: false,
            what: "Put (ingress) on k",
        });
        log.take(decided(true, "Put (ingress) on k"));
        assert_eq!(refused() - before, 4);
        assert_eq!(log.logged.len(), 2);
    }
}
