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
//! messages, and the writer never waits for it; a lossy topic has no handshake, and a reader
//! that connects late gets the topic's history first.
//!
//! The files: [`topic`] the topics and their settings, [`services`] opening them,
//! [`writer`] and [`reader`] the two ends, [`peer`] naming the processes attached,
//! [`prediction_outlet`] a prediction's way to both prediction topics, [`mod@run_files`] who owns
//! and removes the run's files, [`stop`] what stops a process and what only pauses it.

use core::fmt::Debug;

use iceoryx2::prelude::*;
use iceoryx2_bb_posix::config::UNIX_DOMAIN_SOCKET_PATH_LENGTH;

pub mod peer;
pub mod prediction_outlet;
pub mod reader;
pub mod run_files;
mod service_settings;
pub mod services;
pub mod stop;
pub mod topic;
pub mod writer;

pub use peer::{Peer, describe as describe_peers};
pub use prediction_outlet::{PredictionOutlet, PredictionTopics};
pub use reader::TopicReader;
pub use run_files::{
    PrefixState, clean_prefix, leave_prefix, prepare_prefix, remove_run_files, remove_run_files_if_last,
    run_files,
};
pub use services::{PredictionServices, SensorServices, TopicServices};
pub use stop::{handle_termination_requests, termination_requested};
pub use topic::{
    CONTRACT_KEY, CONTRACT_VERSION, LIVE_PREDICTION_TOPIC, PREDICTION_TOPIC, SAMPLE_MONITOR_TOPIC,
    SENSOR_TOPIC, TOPICS, Topic,
};
pub use writer::{TopicWriter, WaitForReadersError};

/// The iceoryx2 service variant of the pipeline: shared memory between processes.
pub type Ipc = ipc::Service;

/// The environment variable the processes read their iceoryx2 prefix from when no `--prefix` is
/// given; the launcher sets it for the processes it starts.
pub const PREFIX_ENV: &str = "TERRAIN_IOX2_PREFIX";

/// A transport failure, naming what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{context}{}", detail.as_ref().map(|d| format!(": {d}")).unwrap_or_default())]
pub struct TransportError {
    context: String,
    detail: Option<String>,
}

impl TransportError {
    pub(crate) fn new(context: impl Into<String>, detail: impl Debug) -> Self {
        Self {
            context: context.into(),
            detail: Some(format!("{detail:?}")),
        }
    }

    /// A refusal that says everything in its context.
    pub(crate) fn refused(context: String) -> Self {
        Self {
            context,
            detail: None,
        }
    }
}

/// Digits of the longest event id iceoryx2 names a socket by: a u128 in decimal.
const EVENT_ID_DIGITS: usize = 39;

/// The longest prefix every file of a run fits with. The tightest bound is the Unix datagram
/// socket of each event, `<root path><prefix><event id>.event`, whose path holds
/// [`UNIX_DOMAIN_SOCKET_PATH_LENGTH`] bytes with its NUL: 48 bytes with the default root
/// path `/tmp/iceoryx2/`. A longer prefix fails to create a listener
/// (`ResourceCreationFailed`), and beyond 255 bytes with a file's suffix iceoryx2 aborts.
pub fn max_prefix_len(config: &Config) -> usize {
    let root = config.global.root_path().as_bytes().len();
    let suffix = config.global.service.event_connection_suffix.as_bytes().len();
    UNIX_DOMAIN_SOCKET_PATH_LENGTH.saturating_sub(1 + root + EVENT_ID_DIGITS + suffix)
}

/// Connections of writers gone with messages still unread that a reader keeps, to read them
/// out. iceoryx2's default is 128, and a reader scans every slot, used or not, on each
/// `receive`: a fifth of the classifier's time on an unpaced replay. A topic has one writer at a
/// time, so this many writers would have to die, each leaving messages, while the reader read
/// none of them, before one's messages were dropped (iceoryx2 then logs it).
pub const EXPIRED_CONNECTIONS: usize = 16;

/// The iceoryx2 configuration of a run: the defaults with the given prefix, which isolates the
/// run's shared-memory files from every other run's. A prefix longer than [`max_prefix_len`]
/// is refused, naming the limit.
pub fn config(prefix: &str) -> Result<Config, TransportError> {
    let mut config = Config::default();
    let max = max_prefix_len(&config);
    if prefix.len() > max {
        return Err(TransportError::refused(format!(
            "the iceoryx2 prefix {prefix:?} has {} bytes: expected at most {max} (iceoryx2 names each event's Unix socket {}<prefix><id>.event, and a socket's path holds {} bytes)",
            prefix.len(),
            config.global.root_path(),
            UNIX_DOMAIN_SOCKET_PATH_LENGTH - 1
        )));
    }
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| {
        TransportError::new(
            format!("the iceoryx2 prefix {prefix:?} is not a valid file name prefix"),
            e,
        )
    })?;
    config
        .defaults
        .publish_subscribe
        .subscriber_expired_connection_buffer = EXPIRED_CONNECTIONS;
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
    run_files::keep_to_owner(config)?;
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
/// Removes the resources of the run's dead nodes (processes that crashed or were killed), so
/// that their ports no longer count against a service's limits. A failure leaves them for
/// the next attempt.
pub(crate) fn remove_dead_nodes(config: &Config) {
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

#[cfg(test)]
mod tests {
    use core::time::Duration;
    use std::time::Instant;

    use iceoryx2::prelude::*;

    use iceoryx2::service::attribute::{AttributeKey, AttributeSpecifier, AttributeValue};

    use super::run_files::{SHARED_MEMORY_DIR, is_file_of_prefix};
    use super::services::service_name;
    use super::*;
    use crate::messages::{EndOfStream, GroundTruth, SensorSample, test_prediction};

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
        let (their_node, _) = create_node("classifier", &their_config).unwrap();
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
        let pid = std::process::id();
        assert!(
            err.contains(&format!("in use by a live run (node \"classifier\" (pid {pid}))")),
            "{err}"
        );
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
        writer.wait_for_readers(1, Some(Duration::from_secs(10))).unwrap();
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
            ticks_replayed: 0,
            source_ticks: 0,
            end_reason: crate::messages::EndReason::SourceEnd as u32,
            reserved: 0,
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

    /// A prefix as long as the bound allows makes every file of a topic, the event sockets
    /// included; one byte more is refused with the limit, before iceoryx2 sees it.
    #[test]
    fn the_longest_prefix_works_and_a_longer_one_is_refused_with_the_limit() {
        quiet_iceoryx2_log();
        let max = max_prefix_len(&Config::default());
        assert_eq!(max, 48);
        let id = format!("trn{}_", std::process::id());
        let longest = format!("{id}{}", "l".repeat(max - id.len()));
        let config = config(&longest).unwrap();
        let (node, _) = create_node("reader", &config).unwrap();
        let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
        let reader = services.reader().unwrap();
        drop((reader, services, node));
        remove_run_files(&config).unwrap();
        let err = super::config(&format!("{longest}x")).unwrap_err().to_string();
        assert!(
            err.contains("has 49 bytes: expected at most 48 (iceoryx2 names each event's Unix socket /tmp/iceoryx2/<prefix><id>.event"),
            "{err}"
        );
    }

    #[test]
    fn a_reader_that_stops_reading_makes_the_writer_fail_after_the_bound_instead_of_hanging() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_unit_full_{}_", std::process::id())).unwrap();
        let (node, _) = create_node("writer", &config).unwrap();
        let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
        let writer = services.writer(Duration::from_millis(20)).unwrap();
        let reader = reader_thread(config.clone(), 0);
        writer.wait_for_readers(1, Some(Duration::from_secs(10))).unwrap();
        for i in 0..SENSOR_TOPIC.reader_buffer as u64 {
            writer.send(sample(i)).unwrap();
        }
        let started = Instant::now();
        let err = writer.send(sample(0)).unwrap_err().to_string();
        assert!(started.elapsed() >= Duration::from_millis(20));
        // The stalled reader is named: its node and its process.
        let pid = std::process::id();
        assert!(
            err.contains(&format!(
                "stopped taking messages (it may have stalled or died): node \"reader\" (pid {pid})"
            )),
            "{err}"
        );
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
        let (attached, wait_for_attach) = std::sync::mpsc::channel();
        let reader_config = config.clone();
        let reader = std::thread::spawn(move || {
            let (node, _) = create_node("monitor", &reader_config).unwrap();
            let services = SensorServices::open(&node, SAMPLE_MONITOR_TOPIC).unwrap();
            let reader = services.reader().unwrap();
            // No handshake on a lossy topic: the first receive attaches the subscriber.
            assert!(reader.receive().unwrap().is_none());
            attached.send(()).unwrap();
            // Stalled while the writer writes three buffers' worth.
            wait_for_writes.recv().unwrap();
            let mut received = Vec::new();
            while let Some(sample) = reader.receive().unwrap() {
                received.push(sample.sequence);
            }
            received
        });
        wait_for_attach.recv().unwrap();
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
        let waited = writer.wait_for_readers(1, Some(Duration::from_millis(30)));
        assert!(matches!(waited, Err(WaitForReadersError::TimedOut { .. })));
        drop(writer);
        drop((services, node));
        remove_run_files(&config).unwrap();
    }

    #[test]
    fn outside_clients_on_a_prefix_are_no_run_and_keep_their_files() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_out{}_", std::process::id())).unwrap();
        // A dashboard that waits for the next run, reading the live predictions.
        let (dashboard, _) = create_node("dashboard", &config).unwrap();
        let live = PredictionServices::open(&dashboard, LIVE_PREDICTION_TOPIC).unwrap();
        let reader = live.reader().unwrap();
        let before = run_files(&config).unwrap().len();
        assert!(before > 3, "{before} files");
        // Not a run: the launcher may start one there, and removes nothing.
        assert!(prepare_prefix(&config).unwrap().is_empty());
        assert_eq!(run_files(&config).unwrap().len(), before);
        // The end of a run leaves the files to the dashboard, and names it.
        let pid = std::process::id();
        match clean_prefix(&config).unwrap() {
            PrefixState::Shared(peers) => {
                assert_eq!(describe_peers(&peers), format!("node \"dashboard\" (pid {pid})"));
            }
            other => panic!("expected the prefix shared with the dashboard, got {other:?}"),
        }
        assert!(remove_run_files_if_last(&config).unwrap().is_empty());
        assert_eq!(run_files(&config).unwrap().len(), before);
        drop(reader);
        drop((live, dashboard));
        assert!(!remove_run_files_if_last(&config).unwrap().is_empty());
        assert!(run_files(&config).unwrap().is_empty());
    }

    #[test]
    fn a_second_writer_is_refused_at_once_naming_the_process_that_writes() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_two{}_", std::process::id())).unwrap();
        let (node, _) = create_node("publisher", &config).unwrap();
        let services = SensorServices::open(&node, SENSOR_TOPIC).unwrap();
        let _writer = services.writer(Duration::from_secs(1)).unwrap();
        // Another process's writer, whatever opens it: the service has room for one.
        let (other, _) = create_node("outside-writer", &config).unwrap();
        let other_services = SensorServices::open(&other, SENSOR_TOPIC).unwrap();
        let started = Instant::now();
        let err = other_services
            .writer(Duration::from_secs(1))
            .err()
            .unwrap()
            .to_string();
        assert!(
            started.elapsed() < Duration::from_secs(1),
            "{:?}",
            started.elapsed()
        );
        let pid = std::process::id();
        assert!(
            err.contains(&format!(
                "\"terrain/samples\" already has its one writer: node \"publisher\" (pid {pid})"
            )),
            "{err}"
        );
        // Below the contract too: iceoryx2 itself refuses a second publisher port.
        let name = service_name(SENSOR_TOPIC.name).unwrap();
        let raw = other
            .service_builder(&name)
            .publish_subscribe::<SensorSample>()
            .open()
            .unwrap();
        assert!(raw.publisher_builder().create().is_err());
        drop((raw, other_services, other));
        drop(_writer);
        drop((services, node));
        remove_run_files(&config).unwrap();
    }

    #[test]
    fn a_service_made_with_other_settings_or_another_contract_is_refused_showing_both() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_set{}_", std::process::id())).unwrap();
        let (node, _) = create_node("outside", &config).unwrap();
        // An outside client that made the readings' service with iceoryx2's defaults.
        let name = service_name(SENSOR_TOPIC.name).unwrap();
        let defaults = node
            .service_builder(&name)
            .publish_subscribe::<SensorSample>()
            .create()
            .unwrap();
        let err = SensorServices::open(&node, SENSOR_TOPIC)
            .err()
            .unwrap()
            .to_string();
        let default_buffer = defaults.static_config().subscriber_max_buffer_size();
        for part in [
            "the iceoryx2 service \"terrain/samples\" exists with other settings",
            "this build (contract 2) expects payload terrain::SensorSample (144 bytes, alignment 8), at least 1 publisher(s), 4 subscribers, subscriber buffer 1024",
            "the service has payload terrain::SensorSample (144 bytes, alignment 8)",
            &format!("subscriber buffer {default_buffer},"),
            "no terrain.contract attribute",
        ] {
            assert!(err.contains(part), "{part:?} not in {err}");
        }
        drop(defaults);
        // A client of another contract version, with every setting right.
        let key = AttributeKey::new(CONTRACT_KEY.as_bytes()).unwrap();
        let version = AttributeValue::new(b"1").unwrap();
        let settings = SENSOR_TOPIC.message_settings::<SensorSample>();
        let other_version = node
            .service_builder(&name)
            .publish_subscribe::<SensorSample>()
            .enable_safe_overflow(settings.lossy)
            .subscriber_max_buffer_size(settings.reader_buffer)
            .subscriber_max_borrowed_samples(settings.borrowed)
            .max_publishers(settings.max_writers)
            .max_subscribers(settings.max_readers)
            .max_nodes(settings.max_nodes)
            .create_with_attributes(&AttributeSpecifier::new().define(&key, &version).unwrap())
            .unwrap();
        let err = SensorServices::open(&node, SENSOR_TOPIC)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("this build (contract 2) expects"), "{err}");
        assert!(err.contains(", contract 1"), "{err}");
        drop(other_version);
        drop(node);
        remove_run_files(&config).unwrap();
    }

    #[test]
    fn the_live_predictions_never_wait_for_a_stalled_reader_and_a_late_one_gets_the_latest() {
        quiet_iceoryx2_log();
        let config = config(&format!("trn_live{}_", std::process::id())).unwrap();
        let (node, _) = create_node("classifier", &config).unwrap();
        let topics = PredictionTopics::open(&node).unwrap();
        let outlet = topics.writer(Duration::ZERO).unwrap();
        // A reader that attached and then stopped reading.
        let (stalled_node, _) = create_node("stalled", &config).unwrap();
        let stalled_services = PredictionServices::open(&stalled_node, LIVE_PREDICTION_TOPIC).unwrap();
        let stalled = stalled_services.reader().unwrap();
        assert!(stalled.receive().unwrap().is_none());
        // Four streams, three buffers' worth: no send waits (any wait would fail them: the
        // bound is zero), and nobody reads the lossless topic.
        let streams = 4u32;
        let sent = 3 * LIVE_PREDICTION_TOPIC.reader_buffer as u64;
        for i in 0..sent {
            outlet
                .send(&node, test_prediction(1, (i % 4) as u32, i / 4))
                .unwrap();
        }
        // The stalled reader, resumed, has the newest buffer-full and sees what it missed from
        // the gaps in each stream's window numbers.
        let mut first_seen = vec![None; streams as usize];
        let mut taken = 0u64;
        while let Some(p) = stalled.receive().unwrap() {
            first_seen[p.stream_id as usize].get_or_insert(p.window_sequence);
            taken += 1;
        }
        assert_eq!(taken, LIVE_PREDICTION_TOPIC.reader_buffer as u64);
        let missed: u64 = first_seen.iter().map(|w| w.unwrap()).sum();
        assert_eq!(missed, sent - taken);
        // A reader that comes late gets the latest predictions, 16 of each stream at least, as
        // soon as the writer connects it.
        let (late_node, _) = create_node("late", &config).unwrap();
        let late_services = PredictionServices::open(&late_node, LIVE_PREDICTION_TOPIC).unwrap();
        let late = late_services.reader().unwrap();
        outlet.connect_late_readers();
        let mut per_stream = vec![Vec::new(); streams as usize];
        while let Some(p) = late.receive().unwrap() {
            per_stream[p.stream_id as usize].push(p.window_sequence);
        }
        for (stream, windows) in per_stream.iter().enumerate() {
            let last = sent / 4 - 1;
            assert!(windows.len() >= 16, "stream {stream}: {}", windows.len());
            assert_eq!(windows.last(), Some(&last), "stream {stream}");
            assert!(windows.windows(2).all(|w| w[1] == w[0] + 1), "stream {stream}");
        }
        drop((late, late_services, late_node));
        drop((stalled, stalled_services, stalled_node));
        drop(outlet);
        drop((topics, node));
        remove_run_files(&config).unwrap();
    }
}
