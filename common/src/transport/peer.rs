//! The processes attached to a run, as errors and the launcher name them: a node's name and
//! its process id, which is what a user needs to find a stalled reader or a second writer.

use core::fmt;

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe;

use super::Ipc;

/// The node names of the pipeline's own processes: a live node with one of them on a prefix
/// is a live run there. Any other node is an outside client (a controller, a dashboard).
pub const PIPELINE_NODES: [&str; 4] = ["publisher", "classifier", "recorder", "bridge"];

/// A live node of the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    /// The node's name; `None` for a node created without one.
    pub name: Option<String>,
    /// The process that created the node, where iceoryx2 can tell.
    pub pid: Option<i32>,
}

impl Peer {
    /// Whether this is one of the pipeline's own processes ([`PIPELINE_NODES`]).
    pub fn is_pipeline_process(&self) -> bool {
        self.name
            .as_deref()
            .is_some_and(|name| PIPELINE_NODES.contains(&name))
    }
}

impl fmt::Display for Peer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.name {
            Some(name) => write!(f, "node {name:?}")?,
            None => write!(f, "an unnamed node")?,
        }
        match self.pid {
            Some(pid) => write!(f, " (pid {pid})"),
            None => write!(f, " (pid unknown)"),
        }
    }
}

/// A node as errors name it.
pub(super) fn peer_of(view: &impl NodeView) -> Peer {
    Peer {
        name: view.details().as_ref().map(|d| d.name().to_string()),
        pid: view.id().pid::<Ipc>().ok().map(|pid| pid.value()),
    }
}

/// The node with this id, if it is alive.
fn peer_with_id(config: &Config, id: &UniqueNodeId) -> Peer {
    let mut found = None;
    // A failed listing leaves only the process id to name the node by.
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Alive(view) = &state
            && view.id() == id
        {
            found = Some(peer_of(view));
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    found.unwrap_or_else(|| Peer {
        name: None,
        pid: id.pid::<Ipc>().ok().map(|pid| pid.value()),
    })
}

/// The writers of a message service, named.
pub(crate) fn writers_of<T: core::fmt::Debug + ZeroCopySend>(
    config: &Config,
    service: &publish_subscribe::PortFactory<Ipc, T, ()>,
) -> Vec<Peer> {
    let mut nodes = Vec::new();
    service.dynamic_config().list_publishers(|details| {
        nodes.push(details.node_id);
        CallbackProgression::Continue
    });
    nodes.iter().map(|id| peer_with_id(config, id)).collect()
}

/// The node of the reader on this subscriber port, while the port exists.
fn node_of_reader<T: core::fmt::Debug + ZeroCopySend>(
    service: &publish_subscribe::PortFactory<Ipc, T, ()>,
    port: u128,
) -> Option<UniqueNodeId> {
    let mut node = None;
    service.dynamic_config().list_subscribers(|details| {
        if details.subscriber_id.value() == port {
            node = Some(details.node_id);
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    node
}

/// The reader of a message service whose subscriber port has this id, named.
pub(crate) fn reader_with_port<T: core::fmt::Debug + ZeroCopySend>(
    config: &Config,
    service: &publish_subscribe::PortFactory<Ipc, T, ()>,
    port: u128,
) -> Option<Peer> {
    node_of_reader(service, port).map(|id| peer_with_id(config, &id))
}

/// Whether the reader on this subscriber port is gone: its node died (its process was killed
/// or crashed), or its port no longer exists. A node iceoryx2 cannot tell about counts as alive.
pub(crate) fn reader_is_dead<T: core::fmt::Debug + ZeroCopySend>(
    config: &Config,
    service: &publish_subscribe::PortFactory<Ipc, T, ()>,
    port: u128,
) -> bool {
    let Some(id) = node_of_reader(service, port) else {
        return true;
    };
    let mut dead = false;
    // A failed listing cannot show the node dead.
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = &state
            && view.id() == &id
        {
            dead = true;
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    dead
}

/// `peers` as one phrase: `node "a" (pid 1), node "b" (pid 2)`.
pub fn describe(peers: &[Peer]) -> String {
    peers.iter().map(Peer::to_string).collect::<Vec<_>>().join(", ")
}
