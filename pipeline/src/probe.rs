//! The yardstick for the pipeline's overhead: a bare iceoryx2 publish + notify of one reading
//! between two processes, received through a WaitSet, with nothing else in the way. It uses
//! the same topic, message and handshake as the publisher and the classifier.

use std::time::{Duration, Instant};

use common::clock::monotonic_ns;
use common::messages::{EndOfStream, EndReason, GroundTruth, MAX_CHANNELS, RunId, SensorSample};
use common::metrics::{LatencySummary, latency_histogram};
use common::transport::{self, SENSOR_TOPIC, SensorServices};
use iceoryx2::prelude::*;

fn failure(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Sends `count` readings at `rate_hz` (each stamped just before it is sent), then an end.
pub fn send(prefix: &str, rate_hz: f64, count: u64) -> Result<(), String> {
    let config = transport::config(prefix).map_err(failure)?;
    let (node, _) = transport::create_node("probe-sender", &config).map_err(failure)?;
    let services = SensorServices::open(&node, SENSOR_TOPIC).map_err(failure)?;
    let writer = services.writer(Duration::from_secs(2)).map_err(failure)?;
    writer
        .wait_for_readers(1, Some(Duration::from_secs(30)))
        .map_err(failure)?;
    println!("ready");
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let started = Instant::now();
    let run = RunId::now();
    let mut unheard = 0;
    for sequence in 0..count {
        if let Some(wait) = (period * sequence as u32).checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
        let reached = writer
            .send(SensorSample {
                sequence,
                sensor_time_ns: 0,
                publish_time_ns: monotonic_ns(),
                publisher_run: run,
                stream_id: 0,
                channel_count: 6,
                values: [0.0; MAX_CHANNELS],
                evaluation_truth: GroundTruth::UNKNOWN,
            })
            .map_err(failure)?;
        unheard += u64::from(reached == 0);
        writer.notify().map_err(failure)?;
    }
    writer
        .send_end(EndOfStream {
            samples_sent: count,
            samples_unheard: unheard,
            contacts_announced: 0,
            publish_time_ns: monotonic_ns(),
            publisher_run: run,
            stream_id: 0,
            stream_count: 1,
            ticks_replayed: count,
            source_ticks: count,
            end_reason: EndReason::SourceEnd as u32,
            reserved: 0,
        })
        .map_err(failure)
}

/// Receives until the end of the stream; returns the publish -> receive latency.
pub fn receive(prefix: &str) -> Result<LatencySummary, String> {
    let config = transport::config(prefix).map_err(failure)?;
    let (node, _) = transport::create_node("probe-receiver", &config).map_err(failure)?;
    let services = SensorServices::open(&node, SENSOR_TOPIC).map_err(failure)?;
    let reader = services.reader().map_err(failure)?;
    println!("ready");
    let waitset = WaitSetBuilder::new()
        .create::<transport::Ipc>()
        .map_err(|e| format!("{e:?}"))?;
    let guard = waitset
        .attach_notification(reader.listener())
        .map_err(|e| format!("{e:?}"))?;
    let mut histogram = latency_histogram();
    let mut error = None;
    let outcome = transport::stop::wait_and_process(&waitset, |id| {
        if !id.has_event_from(&guard) {
            return CallbackProgression::Continue;
        }
        let mut step = || -> Result<bool, String> {
            reader.handle_wakeups().map_err(failure)?;
            while let Some(sample) = reader.receive().map_err(failure)? {
                let now = monotonic_ns();
                histogram.saturating_record(now.saturating_sub(sample.publish_time_ns).max(1));
            }
            Ok(reader.receive_end().map_err(failure)?.is_some())
        };
        match step() {
            Ok(false) => CallbackProgression::Continue,
            Ok(true) => CallbackProgression::Stop,
            Err(e) => {
                error = Some(e);
                CallbackProgression::Stop
            }
        }
    });
    if let Some(e) = error {
        return Err(e);
    }
    outcome.map_err(|e| format!("{e:?}"))?;
    Ok(LatencySummary::from_nanos(&histogram))
}
