//! The pipeline's iceoryx2 plumbing, declared once so that every process opens the same
//! services with the same settings (a service opened with other limits is refused by iceoryx2).
//!
//! A [`Topic`] is one direction of the pipeline: a publish-subscribe service for its messages,
//! a second one for the end-of-stream message, and an event service of the same name that
//! wakes the reader. iceoryx2 subscribers cannot wake a WaitSet themselves, so a writer sends,
//! then notifies; the reader attaches its listener to a WaitSet and drains listener and
//! subscribers when it wakes.
//!
//! The handshake: a subscriber only takes messages once its own side of a connection is
//! attached, which happens when it receives or updates its connections; until then a full
//! buffer silently drops messages even on a lossless service. So a writer connects to the
//! readers present, notifies them, and each reader attaches and answers on the topic's
//! `.../ready` event service; only then does the writer send.
//!
//! The pipeline's topics are lossless: safe overflow is off and a full reader buffer makes the
//! writer retry, but only for a bounded time, so a reader that died with a full buffer cannot
//! hang the writer (iceoryx2 would otherwise retry forever). A monitor's topic is lossy
//! instead ([`Topic::lossy`]): a reader that falls behind, stalls or dies loses its oldest
//! messages, and the writer never waits for it.

use core::fmt::Debug;
use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::messages::{EndOfStream, Prediction, PredictionsEnd, SensorSample};

/// The iceoryx2 service variant of the pipeline: shared memory between processes.
pub type Ipc = ipc::Service;

/// The environment variable the processes read their iceoryx2 prefix from when no `--prefix` is
/// given; the launcher sets it for the processes it starts.
pub const PREFIX_ENV: &str = "TERRAIN_IOX2_PREFIX";

/// One direction of the pipeline.
#[derive(Debug, Clone, Copy)]
pub struct Topic {
    /// Service of the messages, also the name of the event service.
    pub name: &'static str,
    /// Service of the end-of-stream messages.
    pub end_name: &'static str,
    /// Messages a reader can hold before the writer has to wait (or, lossy, overwrite).
    pub reader_buffer: usize,
    /// iceoryx2's safe overflow: a full reader buffer loses its oldest message rather than
    /// hold up the writer. For readers the pipeline must never wait for, such as the bridge.
    pub lossy: bool,
}

/// Publisher -> classifier: one [`SensorSample`] per reading, [`EndOfStream`] per stream.
/// The buffer holds about 0.6 s of four feet at 400 Hz, far more than one inference.
pub const SENSOR_TOPIC: Topic = Topic {
    name: "terrain/samples",
    end_name: "terrain/samples/end",
    reader_buffer: 1024,
    lossy: false,
};

/// Publisher -> monitors (the bridge): every Nth [`SensorSample`] of each stream, when the
/// publisher is asked for them (`--monitor-every N`), and per stream an [`EndOfStream`] whose
/// `samples_sent` counts them, so that a monitor knows how many it lost. Lossy: a monitor never
/// holds up the replay.
pub const SAMPLE_MONITOR_TOPIC: Topic = Topic {
    name: "terrain/samples/monitor",
    end_name: "terrain/samples/monitor/end",
    reader_buffer: 256,
    lossy: true,
};

/// Classifier -> recorder: one [`Prediction`] per window, [`PredictionsEnd`] per stream.
pub const PREDICTION_TOPIC: Topic = Topic {
    name: "terrain/predictions",
    end_name: "terrain/predictions/end",
    reader_buffer: 256,
    lossy: false,
};

/// Event id a writer notifies after sending messages.
const DATA_EVENT: EventId = EventId::new(0);
/// Event id a writer notifies after sending an end-of-stream message.
const END_EVENT: EventId = EventId::new(1);
/// Event id a writer notifies when it has connected to the readers present (the handshake).
const HELLO_EVENT: EventId = EventId::new(2);

/// Ports of one topic per kind, with room for a restarted process whose dead predecessor has
/// not been cleaned up yet.
const MAX_WRITERS: usize = 1;
const MAX_READERS: usize = 4;
const MAX_NODES: usize = 8;

/// A transport failure, naming what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{context}{}", detail.as_ref().map(|d| format!(": {d}")).unwrap_or_default())]
pub struct TransportError {
    context: String,
    detail: Option<String>,
}

impl TransportError {
    fn new(context: impl Into<String>, detail: impl Debug) -> Self {
        Self {
            context: context.into(),
            detail: Some(format!("{detail:?}")),
        }
    }

    /// A refusal that says everything in its context.
    fn refused(context: String) -> Self {
        Self {
            context,
            detail: None,
        }
    }
}

/// The iceoryx2 configuration of a run: the defaults with the given prefix, which isolates the
/// run's shared-memory files from every other run's.
pub fn config(prefix: &str) -> Result<Config, TransportError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| {
        TransportError::new(
            format!("the iceoryx2 prefix {prefix:?} is not a valid file name prefix"),
            e,
        )
    })?;
    Ok(config)
}

/// The prefix from `--prefix`, else from [`PREFIX_ENV`], else iceoryx2's default.
pub fn resolve_prefix(explicit: Option<&str>) -> String {
    explicit
        .map(str::to_owned)
        .or_else(|| std::env::var(PREFIX_ENV).ok())
        .unwrap_or_else(|| "iox2_".to_owned())
}

/// Quiets iceoryx2's own log (it warns on every start that no config file exists, and the
/// defaults are what the pipeline wants) unless `IOX2_LOG_LEVEL` asks for more.
pub fn quiet_iceoryx2_log() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// Installs iceoryx2's handler of SIGINT and SIGTERM now; call it first thing in a process.
/// iceoryx2 installs it lazily, at a node's first wait, so a termination request that came
/// while the process was starting (the launcher killed, its parent-death SIGTERM arriving
/// during a node's creation) took the default action and left the node's files behind. Caught
/// from the start, the request is seen by that first wait and the process stops cleanly,
/// removing what it created.
pub fn handle_termination_requests() {
    // Asking instantiates the handler, which registers it. Nothing can have been caught
    // before it existed, so the answer is always no.
    let _ = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
}

/// A node of the run. Nodes of crashed processes of the same run are removed first (their
/// ports would otherwise keep counting against the limits); returns how many were removed.
pub fn create_node(name: &str, config: &Config) -> Result<(Node<Ipc>, u64), TransportError> {
    let node_name = NodeName::new(name).map_err(|e| TransportError::new(format!("node name {name:?}"), e))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .create::<Ipc>()
        .map_err(|e| TransportError::new(format!("could not create the iceoryx2 node {name:?}"), e))?;
    let cleaned = node.try_cleanup_dead_nodes().cleanups;
    keep_to_owner(config)?;
    Ok((node, cleaned))
}

/// The node of the process `name` on the run's `prefix`, saying on stderr when it removed
/// nodes a crashed process of the run left behind.
pub fn process_node(name: &str, prefix: &str) -> Result<Node<Ipc>, TransportError> {
    let (node, cleaned) = create_node(name, &config(prefix)?)?;
    if cleaned > 0 {
        crate::status!("{name}: removed {cleaned} dead node(s) left by a crashed run");
    }
    Ok(node)
}

/// The run's shared memory belongs to the user who started it: every file of the prefix must
/// be this user's (another user's file there is another user's run, or a squatter), and
/// iceoryx2's management segment, which it makes readable and writable by every user (it
/// holds the domain's node counter), is narrowed to the owner.
fn keep_to_owner(config: &Config) -> Result<(), TransportError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let prefix = config.global.prefix.to_string();
    let uid = rustix::process::getuid().as_raw();
    let failure = |file: &std::path::Path, e: std::io::Error| {
        TransportError::new(format!("could not check {}", file.display()), e)
    };
    let files = run_files(config)
        .map_err(|e| TransportError::new(format!("could not list the files of prefix {prefix:?}"), e))?;
    for file in files {
        let metadata = match std::fs::symlink_metadata(&file) {
            Ok(metadata) => metadata,
            // Removed since it was listed: a process of the run stopped.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(failure(&file, e)),
        };
        if metadata.uid() != uid {
            return Err(TransportError::refused(format!(
                "{} belongs to user {}, not to this user ({uid}): another user's files use the iceoryx2 prefix {prefix:?}; give this run its own --prefix",
                file.display(),
                metadata.uid()
            )));
        }
        let open_to_others = metadata.permissions().mode() & 0o077 != 0;
        if open_to_others && file.to_string_lossy().ends_with(".global_mgmt") {
            std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600))
                .map_err(|e| failure(&file, e))?;
        }
    }
    Ok(())
}

/// Where iceoryx2 keeps a run's shared memory; its other files live under the config's root path.
const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// What [`clean_prefix`] found.
enum PrefixState {
    /// Live nodes use the prefix; nothing was touched.
    Alive(usize),
    /// No live node: the files removed.
    Cleaned(Vec<std::path::PathBuf>),
}

/// With no live node of exactly this prefix, removes the resources of its dead nodes through
/// iceoryx2 and then the files they leave ([`remove_run_files`]).
fn clean_prefix(config: &Config) -> Result<PrefixState, TransportError> {
    let prefix = config.global.prefix.to_string();
    let mut alive = 0;
    let mut dead = Vec::new();
    Node::<Ipc>::list(config, |state| {
        match state {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(view) => dead.push(view),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::new(format!("could not list the nodes of prefix {prefix:?}"), e))?;
    if alive > 0 {
        return Ok(PrefixState::Alive(alive));
    }
    for view in dead {
        view.try_remove_stale_resources().map_err(|e| {
            TransportError::new(format!("could not remove a dead node of prefix {prefix:?}"), e)
        })?;
    }
    remove_run_files(config)
        .map(PrefixState::Cleaned)
        .map_err(|e| TransportError::new(format!("could not remove the files of prefix {prefix:?}"), e))
}

/// Makes `config`'s prefix ready for a new run: refused while a node of exactly this prefix is
/// alive (another run uses it), otherwise the resources of its dead nodes are removed through
/// iceoryx2 and then the files they leave ([`remove_run_files`]). Another run whose prefix only starts with this one (`relpx_` and
/// `relpx_a_`) is not touched. Returns the files removed.
pub fn prepare_prefix(config: &Config) -> Result<Vec<std::path::PathBuf>, TransportError> {
    match clean_prefix(config)? {
        PrefixState::Cleaned(removed) => Ok(removed),
        PrefixState::Alive(alive) => Err(TransportError::refused(format!(
            "the iceoryx2 prefix {:?} is in use by a live run ({alive} live node(s)); stop it, or give this run its own --prefix",
            config.global.prefix.to_string()
        ))),
    }
}

/// Called by each process of a run once its node is gone: the last one to stop removes the
/// prefix's files (iceoryx2 leaves a management file even after a clean shutdown), so that a
/// run whose launcher was killed leaves nothing in `/dev/shm` either. While another node of the
/// prefix lives, nothing is touched. Returns the files removed.
pub fn remove_run_files_if_last(config: &Config) -> Result<Vec<std::path::PathBuf>, TransportError> {
    match clean_prefix(config)? {
        PrefixState::Cleaned(removed) => Ok(removed),
        PrefixState::Alive(_) => Ok(Vec::new()),
    }
}

/// What a process of a run calls as it exits, once its node is gone
/// ([`remove_run_files_if_last`]). A failure to clean up is reported on stderr and leaves the
/// process's exit status alone: the launcher, or the next run of the prefix, removes the rest.
pub fn leave_prefix(process: &str, prefix: &str) {
    if let Err(e) = config(prefix).and_then(|c| remove_run_files_if_last(&c)) {
        crate::status!("{process}: warning: {e}");
    }
}

/// Whether `file_name` is a file iceoryx2 made for exactly `prefix`: the prefix, then a
/// 40-digit hex service hash or a decimal node or port id, then `_` or `.`. Files of a prefix
/// that merely starts with this one (`relpx_a_` for `relpx_`) have a letter or a short token
/// there.
fn is_file_of_prefix(file_name: &str, prefix: &str) -> bool {
    let Some(rest) = file_name.strip_prefix(prefix) else {
        return false;
    };
    let token_end = rest.find(['_', '.']).unwrap_or(rest.len());
    let token = &rest[..token_end];
    let hash = token.len() == 40 && token.bytes().all(|b| b.is_ascii_hexdigit());
    let id = token.len() >= 16 && token.bytes().all(|b| b.is_ascii_digit());
    (hash || id) && token_end < rest.len()
}

/// Every file of the run with this prefix: the shared memory in `/dev/shm` and the
/// management files under iceoryx2's root, including what crashed processes left behind.
pub fn run_files(config: &Config) -> std::io::Result<Vec<std::path::PathBuf>> {
    let prefix = config.global.prefix.to_string();
    let root = std::path::PathBuf::from(config.global.root_path().to_string());
    let mut files = Vec::new();
    let mut pending = vec![std::path::PathBuf::from(SHARED_MEMORY_DIR), root];
    while let Some(dir) = pending.pop() {
        let entries = match std::fs::read_dir(&dir) {
            Ok(entries) => entries,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let path = entry.path();
            if entry.file_type()?.is_dir() {
                if dir != std::path::Path::new(SHARED_MEMORY_DIR) {
                    pending.push(path);
                }
            } else if is_file_of_prefix(&entry.file_name().to_string_lossy(), &prefix) {
                files.push(path);
            }
        }
    }
    Ok(files)
}

/// Removes every file of the run with this prefix ([`run_files`]): iceoryx2 leaves its
/// management files even after a clean shutdown. Call it only once no process of the run is
/// alive. Returns the files removed.
pub fn remove_run_files(config: &Config) -> std::io::Result<Vec<std::path::PathBuf>> {
    let mut removed = Vec::new();
    for path in run_files(config)? {
        match std::fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    Ok(removed)
}

/// The services of one topic.
pub struct TopicServices<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> {
    topic: Topic,
    messages: publish_subscribe::PortFactory<Ipc, M, ()>,
    ends: publish_subscribe::PortFactory<Ipc, E, ()>,
    events: event::PortFactory<Ipc>,
    /// Readers -> writer: "attached", the answer to the writer's hello.
    ready: event::PortFactory<Ipc>,
}

/// The services of [`SENSOR_TOPIC`].
pub type SensorServices = TopicServices<SensorSample, EndOfStream>;
/// The services of [`PREDICTION_TOPIC`].
pub type PredictionServices = TopicServices<Prediction, PredictionsEnd>;

fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|e| TransportError::new(format!("service name {name:?}"), e))
}

fn open_messages<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
    reader_buffer: usize,
    lossy: bool,
) -> Result<publish_subscribe::PortFactory<Ipc, T, ()>, TransportError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(lossy)
        .history_size(0)
        .subscriber_max_buffer_size(reader_buffer)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(MAX_WRITERS + 1)
        .max_subscribers(MAX_READERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| {
            TransportError::new(
                format!("could not open or create the iceoryx2 service {name:?} (a leftover of another version? remove the run's files or use another prefix)"),
                e,
            )
        })
}

fn open_events(
    node: &Node<Ipc>,
    name: &str,
    notifiers: usize,
    listeners: usize,
) -> Result<event::PortFactory<Ipc>, TransportError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(notifiers)
        .max_listeners(listeners)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| TransportError::new(format!("could not open or create the event service {name:?}"), e))
}

impl<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> TopicServices<M, E> {
    pub fn open(node: &Node<Ipc>, topic: Topic) -> Result<Self, TransportError> {
        Ok(Self {
            topic,
            messages: open_messages(node, topic.name, topic.reader_buffer, topic.lossy)?,
            ends: open_messages(node, topic.end_name, 8, topic.lossy)?,
            events: open_events(node, topic.name, MAX_WRITERS + 1, MAX_READERS)?,
            ready: open_events(
                node,
                &format!("{}/ready", topic.name),
                MAX_READERS,
                MAX_WRITERS + 1,
            )?,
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

    /// The writer of this topic. Only one may exist: a second one is refused with a message
    /// naming the topic. `give_up_after` bounds how long a send waits for a full reader.
    pub fn writer(&self, give_up_after: Duration) -> Result<TopicWriter<'_, M, E>, TransportError> {
        if self.writer_count() >= MAX_WRITERS {
            return Err(TransportError::new(
                format!("another process is already writing {:?}", self.topic.name),
                "stop it first, or give this run its own --prefix",
            ));
        }
        let handler = move |info: &BackpressureInfo| {
            if info.elapsed_time >= give_up_after {
                BackpressureAction::DiscardDataAndFail
            } else {
                // Leave the core to the reader once a quick retry did not help: the machine
                // may have as few cores as the pipeline has processes.
                if info.retries > 64 {
                    std::thread::sleep(Duration::from_micros(20));
                }
                BackpressureAction::Retry
            }
        };
        let context = |what: &str| format!("could not create the {what} of {:?}", self.topic.name);
        let messages = self
            .messages
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(handler)
            .create()
            .map_err(|e| TransportError::new(context("publisher"), e))?;
        let ends = self
            .ends
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(handler)
            .create()
            .map_err(|e| TransportError::new(context("end-of-stream publisher"), e))?;
        let notifier = self
            .events
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::new(context("notifier"), e))?;
        let ready = self
            .ready
            .listener_builder()
            .create()
            .map_err(|e| TransportError::new(context("readiness listener"), e))?;
        Ok(TopicWriter {
            services: self,
            messages,
            ends,
            notifier,
            ready,
        })
    }

    pub fn reader(&self) -> Result<TopicReader<M, E>, TransportError> {
        let context = |what: &str| format!("could not create the {what} of {:?}", self.topic.name);
        // The listener first: a writer's hello that comes while the subscribers are being
        // created is then waiting in it.
        let listener = self
            .events
            .listener_builder()
            .create()
            .map_err(|e| TransportError::new(context("listener"), e))?;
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
            ready: self
                .ready
                .notifier_builder()
                .create()
                .map_err(|e| TransportError::new(context("readiness notifier"), e))?,
        })
    }
}

/// Why a writer stopped waiting for its readers.
#[derive(Debug, thiserror::Error)]
pub enum WaitForReadersError {
    #[error("no reader of {topic:?} connected within {waited:?}")]
    TimedOut { topic: &'static str, waited: Duration },
    #[error("stopped by a termination request while waiting for a reader of {0:?}")]
    Terminated(&'static str),
}

/// The writing end of a topic.
pub struct TopicWriter<'a, M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> {
    services: &'a TopicServices<M, E>,
    messages: Publisher<Ipc, M, ()>,
    ends: Publisher<Ipc, E, ()>,
    notifier: Notifier<Ipc>,
    ready: Listener<Ipc>,
}

impl<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> TopicWriter<'_, M, E> {
    /// The readiness handshake (see the module documentation): returns once `readers` readers
    /// have attached. Nothing may be sent before, or it may be lost.
    pub fn wait_for_readers(
        &self,
        node: &Node<Ipc>,
        readers: usize,
        timeout: Option<Duration>,
    ) -> Result<(), WaitForReadersError> {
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
            if node.wait(Duration::ZERO).is_err() {
                return Err(WaitForReadersError::Terminated(name));
            }
            if self.services.reader_count() < readers {
                std::thread::sleep(Duration::from_millis(2));
                continue;
            }
            self.attach_new_readers();
            // The hello is repeated until enough answers came: one reader may have been busy.
            // A failed notify is retried with the next hello.
            let _ = self.notifier.notify_with_custom_event_id(HELLO_EVENT);
            let answers = self
                .ready
                .timed_wait(|_| attached += 1, Duration::from_millis(50));
            if let Err(e) = answers {
                // Interrupted by a signal: the termination check above decides.
                let _ = e;
            }
        }
        Ok(())
    }

    /// Connects readers that appeared since the last send (a restarted reader).
    fn attach_new_readers(&self) {
        // A failure here concerns one reader's connection and is retried by the next send.
        let _ = self.messages.update_connections();
        let _ = self.ends.update_connections();
    }

    /// Sends one message, written straight into shared memory, without waking the reader:
    /// call [`TopicWriter::notify`] after a burst. Returns how many readers it reached (0: no
    /// reader is connected, and the message is gone).
    pub fn send(&self, message: M) -> Result<usize, TransportError> {
        let sample = self.messages.loan_uninit().map_err(|e| {
            TransportError::new(
                format!("could not loan a message of {:?}", self.services.topic.name),
                e,
            )
        })?;
        sample.write_payload(message).send().map_err(|e| {
            TransportError::new(
                format!(
                    "a reader of {:?} stopped taking messages (it may have died)",
                    self.services.topic.name
                ),
                e,
            )
        })
    }

    /// Sends like [`TopicWriter::send`], but a reader that died with its buffer full, which
    /// blocks every send until the writer's bound, is removed through iceoryx2's dead-node
    /// cleanup and the message sent again, so that a restarted reader can take over. Returns
    /// the readers reached and the dead nodes removed; a live reader that stopped taking
    /// messages is still an error.
    pub fn send_past_dead_readers(&self, node: &Node<Ipc>, message: M) -> Result<(usize, u64), TransportError>
    where
        M: Copy,
    {
        match self.send(message) {
            Ok(reached) => Ok((reached, 0)),
            Err(e) => {
                let cleaned = node.try_cleanup_dead_nodes().cleanups;
                if cleaned == 0 {
                    return Err(e);
                }
                Ok((self.send(message)?, cleaned))
            }
        }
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

/// The reading end of a topic.
pub struct TopicReader<M: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static> {
    listener: Listener<Ipc>,
    messages: Subscriber<Ipc, M, ()>,
    ends: Subscriber<Ipc, E, ()>,
    ready: Notifier<Ipc>,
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
            self.ready
                .notify()
                .map_err(|e| TransportError::new("could not answer a writer's hello", e))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::GroundTruth;

    fn sample(sequence: u64) -> SensorSample {
        SensorSample {
            sequence,
            sensor_time_ns: 0,
            publish_time_ns: 0,
            publisher_run: crate::messages::RunId(1),
            stream_id: 0,
            channel_count: 6,
            values: [0.0; crate::messages::MAX_CHANNELS],
            evaluation_truth: GroundTruth::UNKNOWN,
        }
    }

    /// A reader in its own thread (as in its own process): answers the hello, then takes
    /// `take` messages, or none if `take` is 0, and returns their sequence numbers and the end.
    fn reader_thread(
        config: Config,
        take: usize,
    ) -> std::thread::JoinHandle<(Vec<u64>, Option<EndOfStream>)> {
        std::thread::spawn(move || {
            let (node, _) = create_node("reader", &config).unwrap();
            let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
            let reader = services.reader().unwrap();
            while !reader.handle_wakeups().unwrap() {
                std::thread::sleep(Duration::from_millis(1));
            }
            let mut received = Vec::new();
            let mut end = None;
            while received.len() < take || (take > 0 && end.is_none()) {
                reader.handle_wakeups().unwrap();
                match reader.receive().unwrap() {
                    Some(sample) => received.push(sample.sequence),
                    None => end = end.or(reader.receive_end().unwrap()),
                }
            }
            if take == 0 {
                // Keep the subscriber alive, never reading, while the writer fills it.
                std::thread::sleep(Duration::from_millis(500));
            }
            (received, end)
        })
    }

    /// Same name as the sensor readings, another size: a stale binary, or a stranger.
    #[repr(C)]
    #[derive(Debug, ZeroCopySend)]
    #[type_name("terrain::SensorSample")]
    struct Impostor {
        value: u64,
    }

    #[test]
    fn the_runs_files_belong_to_its_user_and_other_payloads_are_refused() {
        use std::os::unix::fs::{MetadataExt, PermissionsExt};
        quiet_iceoryx2_log();
        let config = config(&format!("trn_own{}_", std::process::id())).unwrap();
        let (node, _) = create_node("owner", &config).unwrap();
        let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
        let writer = services.writer(Duration::from_secs(1)).unwrap();
        let files = run_files(&config).unwrap();
        assert!(
            files.iter().any(|f| f.starts_with(SHARED_MEMORY_DIR)),
            "{files:?}"
        );
        let uid = rustix::process::getuid().as_raw();
        for file in &files {
            let metadata = std::fs::symlink_metadata(file).unwrap();
            assert_eq!(metadata.uid(), uid, "{}", file.display());
            // Read and write for the owner only: no other user maps the run's memory.
            let mode = metadata.permissions().mode() & 0o777;
            assert_eq!(mode & 0o077, 0, "{} has mode {mode:o}", file.display());
        }
        // Another user's file under our prefix: the run is refused rather than share it.
        let squatter = std::path::Path::new(SHARED_MEMORY_DIR).join(format!(
            "{}{}_squat.data",
            config.global.prefix,
            "0".repeat(40)
        ));
        std::fs::write(&squatter, b"").unwrap();
        // Only a privileged user can give a file away; elsewhere this part is skipped.
        if std::os::unix::fs::chown(&squatter, Some(65534), None).is_ok() {
            let refused = create_node("second", &config).unwrap_err().to_string();
            assert!(refused.contains("belongs to user 65534"), "{refused}");
        }
        std::fs::remove_file(&squatter).unwrap();
        // Our service names with another payload: refused by iceoryx2, never mapped.
        let name = service_name(SENSOR_TOPIC.name).unwrap();
        let other_size = node
            .service_builder(&name)
            .publish_subscribe::<Impostor>()
            .open_or_create();
        assert!(other_size.is_err());
        let other_type = node
            .service_builder(&name)
            .publish_subscribe::<[u8; core::mem::size_of::<SensorSample>()]>()
            .open_or_create();
        assert!(other_type.is_err());
        drop(writer);
        drop((services, node));
        remove_run_files(&config).unwrap();
    }

    #[test]
    fn a_run_touches_only_its_own_prefix_and_refuses_one_in_use() {
        quiet_iceoryx2_log();
        let ours = format!("trn_px{}_", std::process::id());
        let theirs = format!("{ours}a_");
        // A live run with a prefix that starts with ours.
        let their_config = config(&theirs).unwrap();
        let (their_node, _) = create_node("theirs", &their_config).unwrap();
        let _their_topic = SensorServices::open(&their_node, SENSOR_TOPIC).unwrap();
        let files = |prefix: &str| -> usize {
            [
                SHARED_MEMORY_DIR.to_owned(),
                their_config.global.root_path().to_string(),
            ]
            .iter()
            .flat_map(|dir| walk(std::path::Path::new(dir)))
            .filter(|name| name.starts_with(prefix) && !name.starts_with(&format!("{prefix}a_")))
            .count()
        };
        let before = files(&theirs);
        assert!(before > 5, "{before} files");
        // Preparing ours leaves theirs whole...
        prepare_prefix(&config(&ours).unwrap()).unwrap();
        assert_eq!(files(&theirs), before);
        // ...and theirs, live, is refused.
        let err = prepare_prefix(&their_config).unwrap_err().to_string();
        assert!(err.contains("in use by a live run"), "{err}");
        drop(_their_topic);
        drop(their_node);
        remove_run_files(&their_config).unwrap();
        assert_eq!(files(&theirs), 0);
    }

    /// Every file name under `dir`, recursively.
    fn walk(dir: &std::path::Path) -> Vec<String> {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Vec::new();
        };
        entries
            .flatten()
            .flat_map(|e| {
                if e.file_type().is_ok_and(|t| t.is_dir()) {
                    walk(&e.path())
                } else {
                    vec![e.file_name().to_string_lossy().into_owned()]
                }
            })
            .collect()
    }

    #[test]
    fn file_names_of_exactly_one_prefix() {
        let hash = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        assert!(is_file_of_prefix(
            &format!("px_{hash}_node.0_10_0.global_mgmt"),
            "px_"
        ));
        assert!(is_file_of_prefix(
            "px_438018489105873461316511.node_monitor",
            "px_"
        ));
        assert!(is_file_of_prefix(
            "px_1188422875732551221812578487199.port_tag",
            "px_"
        ));
        assert!(!is_file_of_prefix(
            &format!("px_a_{hash}_node.0_10_0.global_mgmt"),
            "px_"
        ));
        assert!(!is_file_of_prefix(
            "px_a_438018489105873461316511.node_monitor",
            "px_"
        ));
        assert!(!is_file_of_prefix(&format!("qx_{hash}.service"), "px_"));
        assert!(!is_file_of_prefix(&format!("px_{hash}"), "px_"));
    }

    #[test]
    fn a_second_writer_is_refused_and_messages_arrive_in_order_after_the_handshake() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_unit_{}_", std::process::id())).unwrap();
        let (node, _) = create_node("writer", &config).unwrap();
        let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
        let writer = services.writer(Duration::from_secs(5)).unwrap();
        assert!(services.writer(Duration::from_millis(50)).is_err());
        // Before any reader exists a message reaches nobody, and the writer says so.
        assert_eq!(writer.send(sample(0)).unwrap(), 0);
        let reader = reader_thread(config.clone(), 3000);
        writer
            .wait_for_readers(&node, 1, Some(Duration::from_secs(10)))
            .unwrap();
        // Three buffers' worth: the writer has to wait for the reader, and nothing is dropped.
        for i in 0..3000 {
            assert_eq!(writer.send(sample(i)).unwrap(), 1);
            writer.notify().unwrap();
        }
        let end = EndOfStream {
            samples_sent: 3000,
            samples_unheard: 0,
            contacts_announced: 0,
            publish_time_ns: 0,
            publisher_run: crate::messages::RunId(1),
            stream_id: 0,
            stream_count: 1,
        };
        writer.send_end(end).unwrap();
        let (received, received_end) = reader.join().unwrap();
        assert_eq!(received, (0..3000).collect::<Vec<_>>());
        assert_eq!(received_end, Some(end));
        drop(writer);
        drop((services, node));
        assert!(!remove_run_files(&config).unwrap().is_empty());
        assert!(remove_run_files(&config).unwrap().is_empty());
    }

    #[test]
    fn a_reader_that_stops_reading_makes_the_writer_fail_after_the_bound_instead_of_hanging() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_unit_full_{}_", std::process::id())).unwrap();
        let (node, _) = create_node("writer", &config).unwrap();
        let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
        let writer = services.writer(Duration::from_millis(20)).unwrap();
        let reader = reader_thread(config.clone(), 0);
        writer
            .wait_for_readers(&node, 1, Some(Duration::from_secs(10)))
            .unwrap();
        for i in 0..SENSOR_TOPIC.reader_buffer as u64 {
            writer.send(sample(i)).unwrap();
        }
        let started = Instant::now();
        assert!(writer.send(sample(0)).is_err());
        assert!(started.elapsed() >= Duration::from_millis(20));
        reader.join().unwrap();
        drop(writer);
        drop((services, node));
        remove_run_files(&config).unwrap();
    }

    #[test]
    fn a_lossy_topics_writer_never_waits_for_a_reader_that_stopped_reading() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_unit_lossy_{}_", std::process::id())).unwrap();
        let (node, _) = create_node("writer", &config).unwrap();
        let services = SensorServices::open(&node, SAMPLE_MONITOR_TOPIC).unwrap();
        // Any wait for the reader would fail the sends below.
        let writer = services.writer(Duration::ZERO).unwrap();
        let (written, wait_for_writes) = std::sync::mpsc::channel();
        let reader_config = config.clone();
        let reader = std::thread::spawn(move || {
            let (node, _) = create_node("monitor", &reader_config).unwrap();
            let services = SensorServices::open(&node, SAMPLE_MONITOR_TOPIC).unwrap();
            let reader = services.reader().unwrap();
            while !reader.handle_wakeups().unwrap() {
                std::thread::sleep(Duration::from_millis(1));
            }
            // Stalled while the writer writes three buffers' worth.
            wait_for_writes.recv().unwrap();
            let mut received = Vec::new();
            while let Some(sample) = reader.receive().unwrap() {
                received.push(sample.sequence);
            }
            received
        });
        writer
            .wait_for_readers(&node, 1, Some(Duration::from_secs(10)))
            .unwrap();
        let sent = 3 * SAMPLE_MONITOR_TOPIC.reader_buffer as u64;
        for i in 0..sent {
            assert_eq!(writer.send(sample(i)).unwrap(), 1, "message {i}");
        }
        written.send(()).unwrap();
        // The newest buffer-full came; the older ones were overwritten.
        let newest: Vec<u64> = (sent - SAMPLE_MONITOR_TOPIC.reader_buffer as u64..sent).collect();
        assert_eq!(reader.join().unwrap(), newest);
        drop(writer);
        drop((services, node));
        remove_run_files(&config).unwrap();
    }

    #[test]
    fn a_writer_without_readers_times_out() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_unit_none_{}_", std::process::id())).unwrap();
        let (node, _) = create_node("writer", &config).unwrap();
        let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
        let writer = services.writer(Duration::from_millis(20)).unwrap();
        let waited = writer.wait_for_readers(&node, 1, Some(Duration::from_millis(30)));
        assert!(matches!(waited, Err(WaitForReadersError::TimedOut { .. })));
        drop(writer);
        drop((services, node));
        remove_run_files(&config).unwrap();
    }
}
