//! The robot's end: predictions (and monitored readings) from shared memory to Zenoh, without
//! holding up the classifier or the publisher.
//!
//! Two threads. The reader takes every prediction from the lossy `terrain/predictions/live`
//! service as soon as it is woken (the classifier never waits for it: a bridge that stalls
//! loses the oldest predictions there, counted from each stream's end), then the ends of
//! stream that followed them, and hands each to a bounded queue; when the queue is full it
//! drops the message and counts it. It also takes
//! the readings of the lossy `terrain/samples/monitor` service, into half the queue at most. The
//! sender takes from the queue and puts on Zenoh with blocking congestion control, so that what
//! Zenoh cannot take backs up into the queue, where it is counted, rather than vanishing
//! uncounted inside Zenoh.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::clock::monotonic_ns;
use common::messages::MAX_STREAMS;
use common::model_file::read_metadata_and_id;
use common::prediction_gaps::PredictionGaps;
use common::transport::{
    self, LIVE_PREDICTION_TOPIC, PredictionServices, SAMPLE_MONITOR_TOPIC, SensorServices,
};
use crossbeam::channel::{Receiver, TrySendError, bounded};
use iceoryx2::prelude::*;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

use crate::access::Side;
use crate::latest::LatestPredictions;
use crate::message::{
    BridgedEnd, BridgedPrediction, BridgedSample, Health, ModelDescription, all_samples_key, ends_key,
    health_key, latest_key, model_key, predictions_key, samples_key,
};
use crate::session::ZenohOptions;

#[derive(Debug, Clone)]
pub struct ForwardSettings {
    pub prefix: String,
    /// The classifier's model file: names the classes.
    pub model: PathBuf,
    pub zenoh: ZenohOptions,
    /// Predictions held for Zenoh before the next one is dropped.
    pub queue: usize,
    /// Predictions of each stream kept for `terrain/<robot>/predictions/latest`.
    pub latest: usize,
    pub health_every: Duration,
    /// The niceness of the bridge's threads and Zenoh's (`--nice`).
    pub nice: i32,
}

#[derive(Debug, thiserror::Error)]
pub enum ForwardError {
    #[error(transparent)]
    Model(#[from] common::model_file::ModelFileError),
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    #[error("{0}")]
    Zenoh(String),
    #[error("the WaitSet failed: {0}")]
    WaitSet(String),
    #[error("--nice {nice}: cannot set the bridge's priority: {detail}")]
    Nice { nice: i32, detail: String },
}

/// What goes from the reader to the sender.
enum Outgoing {
    Prediction { stream: u32, bytes: Vec<u8> },
    End(Vec<u8>),
    Sample { stream: u32, bytes: Vec<u8> },
    Health(Vec<u8>),
}

/// What the sender put on Zenoh.
#[derive(Default)]
struct Sent {
    predictions: AtomicU64,
    ends: AtomicU64,
    samples: AtomicU64,
}

/// Forwards until SIGINT or SIGTERM; returns the last health, which it also put on Zenoh.
pub fn forward(settings: &ForwardSettings) -> Result<Health, ForwardError> {
    let (metadata, model_id) = read_metadata_and_id(&settings.model)?;
    let zenoh_error = |what: &str| {
        let what = what.to_owned();
        move |e: zenoh::Error| ForwardError::Zenoh(format!("{what}: {e}"))
    };
    // Before any thread starts, Zenoh's runtime among them: each inherits the niceness.
    yield_to_the_pipeline(settings.nice)?;
    let session = settings.zenoh.open(Side::Robot).map_err(ForwardError::Zenoh)?;
    let robot = &settings.zenoh.robot;
    let predictions_publisher = session
        .declare_publisher(predictions_key(robot))
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(zenoh_error("cannot declare the predictions publisher"))?;
    let ends_publisher = session
        .declare_publisher(ends_key(robot))
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(zenoh_error("cannot declare the ends-of-stream publisher"))?;
    // A health message late or lost is replaced by the next one.
    let health_publisher = session
        .declare_publisher(health_key(robot))
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Drop)
        .wait()
        .map_err(zenoh_error("cannot declare the health publisher"))?;
    // What a subscriber asks for: what the probabilities mean, and what it joined too late for.
    let description = json(&ModelDescription::new(&metadata, model_id));
    let model_queryable = answer(&session, model_key(robot), move || description.clone())
        .map_err(zenoh_error("cannot declare the model queryable"))?;
    let latest = Arc::new(Mutex::new(LatestPredictions::new(settings.latest)));
    let kept = Arc::clone(&latest);
    let latest_queryable = answer(&session, latest_key(robot), move || lock(&kept).to_json_array())
        .map_err(zenoh_error("cannot declare the latest predictions queryable"))?;

    let node = transport::process_node("bridge", &settings.prefix)?;
    let services = PredictionServices::open(&node, LIVE_PREDICTION_TOPIC)?;
    let reader = services.reader()?;
    // The readings a publisher hands to its monitors (`--monitor-every`), if it does.
    let monitor_services = SensorServices::open(&node, SAMPLE_MONITOR_TOPIC)?;
    let monitor = monitor_services.reader()?;
    common::status!(
        "bridge: {} predictions of {:?} -> {}, {} and {} (answering {} and {}); the readings of {:?} -> {} ({})",
        model_id.name(),
        LIVE_PREDICTION_TOPIC.name,
        predictions_key(robot),
        ends_key(robot),
        health_key(robot),
        model_key(robot),
        latest_key(robot),
        SAMPLE_MONITOR_TOPIC.name,
        all_samples_key(robot),
        settings.zenoh.describe()
    );
    common::output!("ready");

    let started = Instant::now();
    let sent = Sent::default();
    let publishers = Publishers {
        session: &session,
        robot,
        predictions: predictions_publisher,
        ends: ends_publisher,
        health: health_publisher,
        latest: &latest,
    };
    let mut health = Health::default();
    let (queue, taken) = bounded::<Outgoing>(settings.queue.max(1));
    let outcome = std::thread::scope(|scope| {
        let sender = scope.spawn(|| send(&taken, &publishers, &sent));
        let waitset = WaitSetBuilder::new()
            .create::<transport::Ipc>()
            .map_err(|e| ForwardError::WaitSet(format!("{e:?}")))?;
        let waitset_error = |e| ForwardError::WaitSet(format!("{e:?}"));
        let wakeup = waitset
            .attach_notification(reader.listener())
            .map_err(waitset_error)?;
        let monitor_wakeup = waitset
            .attach_notification(monitor.listener())
            .map_err(waitset_error)?;
        let tick = waitset
            .attach_interval(settings.health_every)
            .map_err(waitset_error)?;
        // Monitor readings taken, per publisher run and stream, until the stream's end says
        // how many were sent.
        let mut monitored: HashMap<(u64, u32), u64> = HashMap::new();
        let take_samples =
            |health: &mut Health, monitored: &mut HashMap<(u64, u32), u64>| -> Result<(), ForwardError> {
                monitor.handle_wakeups()?;
                while let Some(sample) = monitor.receive()? {
                    health.samples_received += 1;
                    *monitored
                        .entry((sample.publisher_run.0, sample.stream_id))
                        .or_default() += 1;
                    // Half the queue at most: the predictions always have room.
                    if queue.len() >= queue.capacity().unwrap_or(1) / 2 {
                        health.samples_dropped += 1;
                        continue;
                    }
                    let bytes = json(&BridgedSample::from(&*sample));
                    let stream = sample.stream_id;
                    if let Err(TrySendError::Full(_)) = queue.try_send(Outgoing::Sample { stream, bytes }) {
                        health.samples_dropped += 1;
                    }
                }
                while let Some(end) = monitor.receive_end()? {
                    let taken = monitored
                        .remove(&(end.publisher_run.0, end.stream_id))
                        .unwrap_or(0);
                    health.samples_overwritten += end.samples_sent.saturating_sub(taken);
                }
                Ok(())
            };
        // What the lossy live service overwrote before the bridge took it.
        let mut gaps = PredictionGaps::default();
        let mut failure = None;
        let take = |health: &mut Health, gaps: &mut PredictionGaps| -> Result<(), ForwardError> {
            reader.handle_wakeups()?;
            while let Some(prediction) = reader.receive()? {
                let receive_ns = monotonic_ns();
                health.received += 1;
                health.overwritten += gaps.on_prediction(&prediction);
                let message = BridgedPrediction::new(
                    &prediction,
                    &metadata.class_names,
                    metadata.modalities.len(),
                    receive_ns,
                );
                let (stream, bytes) = (prediction.stream_id, json(&message));
                if let Err(TrySendError::Full(_)) = queue.try_send(Outgoing::Prediction { stream, bytes }) {
                    health.dropped += 1;
                }
            }
            // After the predictions, as the classifier sent them: a far recorder accounts for
            // every window with them.
            while let Some(end) = reader.receive_end()? {
                health.overwritten += gaps.on_end(&end);
                let bytes = json(&BridgedEnd::from(&end));
                if let Err(TrySendError::Full(_)) = queue.try_send(Outgoing::End(bytes)) {
                    health.ends_dropped += 1;
                }
            }
            Ok(())
        };
        let outcome = transport::stop::wait_and_process(&waitset, |id| {
            let step = if id.has_event_from(&wakeup) {
                take(&mut health, &mut gaps)
            } else if id.has_event_from(&monitor_wakeup) {
                take_samples(&mut health, &mut monitored)
            } else if id.has_event_from(&tick) {
                let now = snapshot(&health, started, &sent, services.writer_count() > 0);
                // A full queue drops a health message too, which the next one replaces.
                let _ = queue.try_send(Outgoing::Health(json(&now)));
                Ok(())
            } else {
                return CallbackProgression::Continue;
            };
            match step {
                Ok(()) => CallbackProgression::Continue,
                Err(e) => {
                    failure = Some(e);
                    CallbackProgression::Stop
                }
            }
        });
        // What arrived before the stop request is still forwarded.
        let last_take = take_samples(&mut health, &mut monitored).and_then(|()| take(&mut health, &mut gaps));
        drop(queue);
        let _ = sender.join();
        if let Some(e) = failure {
            return Err(e);
        }
        last_take?;
        outcome.map_err(|e| ForwardError::WaitSet(format!("{e:?}")))?;
        Ok(())
    });
    // Nothing to answer for once the last health message says the bridge stopped.
    drop((model_queryable, latest_queryable));
    let mut last = snapshot(&health, started, &sent, services.writer_count() > 0);
    last.last = true;
    let bytes = json(&last);
    session
        .put(health_key(robot), bytes)
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(zenoh_error("cannot put the last health message"))?;
    // Zenoh writes from its own tasks: the last messages get a moment on the wire before the
    // session closes and takes its queues with it.
    std::thread::sleep(Duration::from_millis(200));
    let closed = session.close().wait();
    outcome?;
    closed.map_err(zenoh_error("cannot close the Zenoh session"))?;
    Ok(last)
}

/// The JSON of a message. These messages are structs of numbers, strings and vectors, which
/// serde_json always writes (a NaN as `null`), so there is no error to report.
fn json(message: &impl serde::Serialize) -> Vec<u8> {
    serde_json::to_vec(message).unwrap_or_default()
}

fn snapshot(health: &Health, started: Instant, sent: &Sent, classifier_connected: bool) -> Health {
    Health {
        uptime_s: started.elapsed().as_secs(),
        forwarded: sent.predictions.load(Ordering::Relaxed),
        ends_forwarded: sent.ends.load(Ordering::Relaxed),
        samples_forwarded: sent.samples.load(Ordering::Relaxed),
        classifier_connected,
        ..*health
    }
}

/// A queryable on `key` that answers every query with one JSON reply, `reply()`.
fn answer(
    session: &zenoh::Session,
    key: String,
    reply: impl Fn() -> Vec<u8> + Send + Sync + 'static,
) -> zenoh::Result<zenoh::query::Queryable<()>> {
    let replies_with = key.clone();
    session
        .declare_queryable(key)
        .callback(move |query| {
            let replied = query
                .reply(&replies_with, reply())
                .encoding(Encoding::APPLICATION_JSON)
                .wait();
            if let Err(e) = replied {
                common::status!("bridge: warning: cannot answer a query of {replies_with}: {e}");
            }
        })
        .wait()
}

struct Publishers<'s> {
    session: &'s zenoh::Session,
    robot: &'s str,
    predictions: zenoh::pubsub::Publisher<'s>,
    ends: zenoh::pubsub::Publisher<'s>,
    health: zenoh::pubsub::Publisher<'s>,
    /// What was put on `predictions`, for the late.
    latest: &'s Mutex<LatestPredictions>,
}

/// Lowers the calling thread's priority to niceness `nice` (Linux's niceness is per thread, and
/// a thread starts with its creator's): on the robot's cores the classifier, at niceness 0,
/// then wins over the bridge when both are ready, as when a window closes while a prediction
/// is being forwarded. A negative niceness (above the pipeline's) needs CAP_SYS_NICE.
fn yield_to_the_pipeline(nice: i32) -> Result<(), ForwardError> {
    let refused = |detail: String| ForwardError::Nice { nice, detail };
    if !(-20..=19).contains(&nice) {
        return Err(refused("a niceness from -20 to 19 was expected".into()));
    }
    rustix::process::setpriority_process(None, nice).map_err(|e| {
        let hint = if nice < 0 {
            " (below 0 takes CAP_SYS_NICE)"
        } else {
            ""
        };
        refused(format!("{e}{hint}"))
    })
}

/// The sender thread: until the reader closes the queue.
fn send(taken: &Receiver<Outgoing>, publishers: &Publishers<'_>, sent: &Sent) {
    for message in taken {
        let (put, count) = match message {
            Outgoing::Prediction { stream, bytes } => {
                let put = publishers.predictions.put(bytes.clone()).wait();
                if put.is_ok() {
                    keep(publishers, stream, bytes);
                }
                (put, Some(&sent.predictions))
            }
            Outgoing::End(bytes) => (publishers.ends.put(bytes).wait(), Some(&sent.ends)),
            Outgoing::Health(bytes) => (publishers.health.put(bytes).wait(), None),
            // One key per stream, put without a declared publisher: how many streams there are
            // is the publisher's to choose.
            Outgoing::Sample { stream, bytes } => {
                let put = publishers
                    .session
                    .put(samples_key(publishers.robot, stream), bytes)
                    .encoding(Encoding::APPLICATION_JSON)
                    .congestion_control(CongestionControl::Block)
                    .wait();
                (put, Some(&sent.samples))
            }
        };
        match put {
            Ok(()) => {
                if let Some(count) = count {
                    count.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(e) => common::status!("bridge: warning: a Zenoh put failed: {e}"),
        }
    }
}

/// Keeps a prediction put on Zenoh for the late subscribers.
fn keep(publishers: &Publishers<'_>, stream: u32, bytes: Vec<u8>) {
    if !lock(publishers.latest).keep(stream, bytes) {
        common::status!(
            "bridge: warning: a prediction of stream {stream}, beyond the contract's {MAX_STREAMS} streams, was forwarded but is not kept for {}",
            latest_key(publishers.robot)
        );
    }
}

/// The kept predictions. The lock is held only to push or to copy, which cannot panic short
/// of an allocation failure, and the kept messages are whole either way: a poisoned lock is
/// taken as it is.
fn lock(latest: &Mutex<LatestPredictions>) -> std::sync::MutexGuard<'_, LatestPredictions> {
    latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bridge_lowers_its_threads_priority_and_names_a_niceness_out_of_range() {
        // Niceness is per thread: a thread of its own, and the one it starts, keep the test's.
        let (own, inherited) = std::thread::spawn(|| {
            yield_to_the_pipeline(7).unwrap();
            let started = std::thread::spawn(|| rustix::process::getpriority_process(None).unwrap());
            (
                rustix::process::getpriority_process(None).unwrap(),
                started.join().unwrap(),
            )
        })
        .join()
        .unwrap();
        assert_eq!((own, inherited), (7, 7));
        let e = yield_to_the_pipeline(20).unwrap_err().to_string();
        assert!(e.starts_with("--nice 20: ") && e.contains("-20 to 19"), "{e}");
    }
}
