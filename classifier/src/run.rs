//! The classifier process: the engine between the sensor topic and the prediction topic,
//! woken by an iceoryx2 WaitSet (or spinning, for the lowest latency), with a status line.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use common::clock::monotonic_ns;
use common::metrics::LatencySummary;
use common::placement::{Placement, PlacementError};
use common::transport::{
    self, LIVE_PREDICTION_TOPIC, PREDICTION_TOPIC, PredictionTopics, SENSOR_TOPIC, SensorServices,
    TransportError, WaitForReadersError,
};
use iceoryx2::prelude::*;
use terrain_inference::{EngineChoice, ModelError, TerrainModel};

use crate::engine::{ClassifierEngine, EngineError, EngineTotals};
use crate::windower::{ContactThresholds, WindowerConfig};

/// The time in each second the classifier may spend polling for windows' last readings: 5 %
/// of a core. Four feet at 400 Hz take about 1.4 %, sixteen about 4 %; where windows close so
/// often that the polling would take more, it stops for the rest of the second (at 64 streams
/// x 2 kHz, polling without a bound doubled the classifier's CPU and slowed its predictions: a
/// core taken from the publisher and the recorder; 2 % slowed sixteen feet's inference,
/// docs/latency.md).
const POLL_BUDGET: Duration = Duration::from_millis(50);

/// The polling time spent in the current second, against [`POLL_BUDGET`].
struct PollBudget {
    second: Instant,
    spent: Duration,
}

impl PollBudget {
    fn new(now: Instant) -> Self {
        Self {
            second: now,
            spent: Duration::ZERO,
        }
    }

    /// Whether polling may start at `now` (a new second starts with the whole budget).
    fn allows(&mut self, now: Instant) -> bool {
        if now.duration_since(self.second) >= Duration::from_secs(1) {
            *self = Self::new(now);
        }
        self.spent < POLL_BUDGET
    }

    fn spend(&mut self, polled: Duration) {
        self.spent += polled;
    }
}

/// How long a new publisher's run waits for a recorder before predicting without one.
const RECORDER_GRACE: Duration = Duration::from_secs(1);

/// How often a reader that connected to the live predictions since the last window is handed
/// their history, when no window closes meanwhile (every prediction sent hands it too).
const LATE_READERS_EVERY: Duration = Duration::from_millis(250);

#[derive(Debug, Clone)]
pub struct ClassifierSettings {
    pub prefix: String,
    pub model: PathBuf,
    /// The engine asked for (`auto`: native where it runs the file, else tract).
    pub engine: EngineChoice,
    pub thresholds: ContactThresholds,
    /// Poll instead of sleeping in the WaitSet: lowest latency, one core busy.
    pub spin: bool,
    /// How long to poll for a window's last reading instead of sleeping until it comes
    /// (zero: always sleep).
    pub poll_before_close: Duration,
    /// Readers of the lossless prediction topic (the recorder and any declared reader) to wait
    /// for before taking readings.
    pub readers: usize,
    /// Give up on a lossless reader that has taken nothing for this long.
    pub stalled_reader_timeout: Duration,
    /// Period of the status line; `None`: no status line.
    pub status_every: Option<Duration>,
    /// The CPUs, scheduling policy and memory locking the process asks for.
    pub placement: Placement,
}

#[derive(Debug, thiserror::Error)]
pub enum ClassifierError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("model {model}: {reason}")]
    Windowing { model: String, reason: String },
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Readers(#[from] WaitForReadersError),
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Placement(#[from] PlacementError),
    #[error("the WaitSet failed: {0}")]
    WaitSet(String),
}

/// What the classifier did, printed when it stops.
pub struct ClassifierSummary {
    pub engine: terrain_inference::Engine,
    pub totals: EngineTotals,
    pub latency: Vec<(&'static str, LatencySummary)>,
    pub peak_resident_kib: Option<u64>,
    /// CPU time of the whole process, start-up included.
    pub cpu_seconds: f64,
}

impl ClassifierSummary {
    #[expect(clippy::expect_used, reason = "a summary of plain numbers always serialises")]
    pub fn to_json(&self) -> String {
        let t = &self.totals;
        let latency: serde_json::Map<String, serde_json::Value> = self
            .latency
            .iter()
            .map(|(name, s)| {
                (
                    (*name).to_owned(),
                    serde_json::to_value(s).expect("plain numbers"),
                )
            })
            .collect();
        serde_json::json!({
            "engine": self.engine,
            "samples": t.samples,
            "windows": t.windows,
            "samples_missing": t.samples_missing,
            "windows_discarded": t.windows_discarded,
            "non_finite_samples": t.non_finite_samples,
            "publisher_restarts": t.publisher_restarts,
            "streams_ended": t.streams_ended,
            "peak_resident_kib": self.peak_resident_kib,
            "cpu_seconds": self.cpu_seconds,
            "latency_us": latency,
        })
        .to_string()
    }

    pub fn to_markdown(&self) -> String {
        let t = &self.totals;
        let memory = self.peak_resident_kib.map_or("unknown".to_owned(), |kib| {
            format!("{:.1} MiB", kib as f64 / 1024.0)
        });
        format!(
            "classifier ({} engine): {} readings, {} windows, {} readings missing, {} windows discarded (non-finite readings: {}), {} publisher restarts, {} streams ended, peak resident memory {memory}\n\n{}",
            self.engine,
            t.samples,
            t.windows,
            t.samples_missing,
            t.windows_discarded,
            t.non_finite_samples,
            t.publisher_restarts,
            t.streams_ended,
            LatencySummary::markdown(&self.latency)
        )
    }
}

/// The process's peak resident set (VmHWM), in KiB, where the kernel tells it.
pub fn peak_resident_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Loads the model, connects to the recorder and the publisher, and classifies until SIGINT or
/// SIGTERM. A publisher may come, end its streams, and be followed by another.
pub fn run(settings: &ClassifierSettings) -> Result<ClassifierSummary, ClassifierError> {
    // Before anything is allocated, so that locked memory covers the model and the buffers.
    if !settings.placement.is_default() {
        settings.placement.apply()?;
        common::status!("classifier: {}", settings.placement.describe());
    }
    // The model first: a wrong model fails before anything waits for a peer.
    let model = TerrainModel::load_with(&settings.model, 1, settings.engine)?;
    if let Some(reason) = model.fallback() {
        common::status!("classifier: running tract, not the native engine: {reason}");
    }
    let windower = WindowerConfig::for_model(model.metadata(), &settings.thresholds).map_err(|reason| {
        ClassifierError::Windowing {
            model: settings.model.display().to_string(),
            reason,
        }
    })?;
    common::status!(
        "classifier: {} on the {} engine ({} classes, window {} x {}, {:?})",
        model.metadata().display_name(),
        model.engine(),
        model.metadata().class_count(),
        model.metadata().window_length,
        model.metadata().channel_count(),
        windower
    );
    let mut engine = ClassifierEngine::new(model, windower);

    let node = transport::process_node("classifier", &settings.prefix)?;
    let prediction_topics = PredictionTopics::open(&node)?;
    let predictions = prediction_topics.writer(settings.stalled_reader_timeout)?;
    if settings.readers > 0 {
        common::status!(
            "classifier: waiting for {} reader(s) on {:?} (the recorder and the declared readers; {:?} waits for nobody)",
            settings.readers,
            PREDICTION_TOPIC.name,
            LIVE_PREDICTION_TOPIC.name
        );
    }
    predictions.wait_for_readers(settings.readers, None)?;
    let sensor_services = SensorServices::open(&node, SENSOR_TOPIC)?;
    let readings = sensor_services.reader()?;
    if sensor_services.writer_count() == 0 {
        common::status!(
            "classifier: no publisher on {:?} yet; waiting for one",
            SENSOR_TOPIC.name
        );
    }
    // The launcher waits for this line.
    common::output!("ready");

    let mut status = Status::new(settings.status_every);
    // Takes every pending reading, then every end of stream (an end follows its stream's last
    // reading, so this order never loses one).
    let take = |engine: &mut ClassifierEngine| -> Result<(), ClassifierError> {
        while let Some(sample) = readings.receive()? {
            let receive_ns = monotonic_ns();
            let origin = sample.header().publisher_id().value();
            if let Some(mut prediction) = engine.on_sample(&sample, origin, receive_ns)? {
                drop(sample);
                prediction.publish_time_ns = monotonic_ns();
                // A recorder that died with a full buffer is removed and the run goes on: a new
                // recorder can attach.
                let cleaned = predictions.send(&node, prediction)?;
                if cleaned > 0 {
                    common::status!(
                        "classifier: a recorder died; removed {cleaned} dead node(s) and went on"
                    );
                }
                engine.record_publish(&prediction);
            }
        }
        while let Some(end) = readings.receive_end()? {
            let closing = engine.on_end(end);
            predictions.send_end(closing)?;
        }
        Ok(())
    };
    // The wake-ups first, then every pending message.
    let drain = |engine: &mut ClassifierEngine| -> Result<(), ClassifierError> {
        if readings.handle_wakeups()? {
            common::status!("classifier: a publisher connected");
            // A new run may come with a new recorder: attach it before the first prediction.
            // The publisher's readings wait in the buffer meanwhile.
            if let Err(e) = predictions.wait_for_readers(settings.readers, Some(RECORDER_GRACE)) {
                common::status!("classifier: warning: {e}; predictions go nowhere until a recorder connects");
            }
        }
        take(engine)
    };

    if settings.spin {
        let mut connected = Instant::now();
        while !transport::termination_requested() {
            drain(&mut engine)?;
            status.maybe_print(&engine);
            if connected.elapsed() >= LATE_READERS_EVERY {
                predictions.connect_late_readers();
                connected = Instant::now();
            }
        }
    } else {
        let waitset = WaitSetBuilder::new()
            .create::<transport::Ipc>()
            .map_err(|e| ClassifierError::WaitSet(format!("{e:?}")))?;
        let wakeup = waitset
            .attach_notification(readings.listener())
            .map_err(|e| ClassifierError::WaitSet(format!("{e:?}")))?;
        let tick = waitset
            .attach_interval(settings.status_every.unwrap_or(Duration::from_secs(1)))
            .map_err(|e| ClassifierError::WaitSet(format!("{e:?}")))?;
        let late_readers = waitset
            .attach_interval(LATE_READERS_EVERY)
            .map_err(|e| ClassifierError::WaitSet(format!("{e:?}")))?;
        let mut failure = None;
        // A core that slept between readings runs the next inference up to 1.2x slower than
        // one that stayed awake (cold caches, a vCPU handed back to its host): for a window
        // whose next reading completes it, poll for that reading instead of sleeping. The
        // polling ends with the window, and the core goes to whoever waits for it: the
        // recorder, woken by the prediction, is often placed on this core, and would wait
        // while the classifier polled for the next foot's window. The polling takes messages
        // without reading the wake-ups: iceoryx2 0.10's listener, read while its notifier is
        // between sending a wake-up and marking it sent, is left marked as notified with
        // nothing to wake on, and every later wake-up is skipped (seen within seconds when
        // polling read them). The polling takes at most [`POLL_BUDGET`] of each second.
        let mut budget = PollBudget::new(Instant::now());
        let mut drain_and_poll = |engine: &mut ClassifierEngine| -> Result<(), ClassifierError> {
            let windows = engine.totals().windows;
            drain(engine)?;
            if !settings.poll_before_close.is_zero()
                && engine.window_closing()
                && budget.allows(Instant::now())
            {
                let started = Instant::now();
                while engine.window_closing()
                    && engine.totals().windows == windows
                    && started.elapsed() < settings.poll_before_close
                    && !transport::termination_requested()
                {
                    std::hint::spin_loop();
                    take(engine)?;
                }
                budget.spend(started.elapsed());
            }
            if engine.totals().windows != windows {
                std::thread::yield_now();
            }
            Ok(())
        };
        let outcome = transport::stop::wait_and_process(&waitset, |id| {
            if id.has_event_from(&wakeup)
                && let Err(e) = drain_and_poll(&mut engine)
            {
                failure = Some(e);
                return CallbackProgression::Stop;
            }
            if id.has_event_from(&tick) {
                status.maybe_print(&engine);
            }
            if id.has_event_from(&late_readers) {
                predictions.connect_late_readers();
                // A wake-up lost in that race costs at most this period, never the run: the
                // listener is read again, which clears its state.
                if let Err(e) = drain(&mut engine) {
                    failure = Some(e);
                    return CallbackProgression::Stop;
                }
            }
            CallbackProgression::Continue
        });
        if let Some(e) = failure {
            return Err(e);
        }
        outcome.map_err(|e| ClassifierError::WaitSet(format!("{e:?}")))?;
    }
    Ok(summary(&engine))
}

fn summary(engine: &ClassifierEngine) -> ClassifierSummary {
    let l = engine.latency();
    ClassifierSummary {
        engine: engine.model().engine(),
        totals: engine.totals(),
        latency: vec![
            ("transport (reading)", LatencySummary::from_nanos(&l.transport)),
            ("wait for inference", LatencySummary::from_nanos(&l.wait)),
            ("inference", LatencySummary::from_nanos(&l.inference)),
            ("publish", LatencySummary::from_nanos(&l.publish)),
        ],
        peak_resident_kib: peak_resident_kib(),
        cpu_seconds: common::clock::process_cpu_ns() as f64 / 1e9,
    }
}

/// The periodic one-line status.
struct Status {
    every: Option<Duration>,
    last: Instant,
    last_totals: EngineTotals,
}

impl Status {
    fn new(every: Option<Duration>) -> Self {
        Self {
            every,
            last: Instant::now(),
            last_totals: EngineTotals::default(),
        }
    }

    fn maybe_print(&mut self, engine: &ClassifierEngine) {
        let Some(every) = self.every else { return };
        let elapsed = self.last.elapsed();
        if elapsed < every {
            return;
        }
        let totals = engine.totals();
        if totals == self.last_totals {
            self.last = Instant::now();
            return;
        }
        let seconds = elapsed.as_secs_f64();
        let inference = &engine.latency().inference;
        common::status!(
            "classifier: {:.0} readings/s, {:.1} windows/s, {} windows in all; inference ({}) p50 {:.3} ms p99 {:.3} ms; missing {}",
            (totals.samples - self.last_totals.samples) as f64 / seconds,
            (totals.windows - self.last_totals.windows) as f64 / seconds,
            totals.windows,
            engine.model().engine(),
            inference.value_at_quantile(0.5) as f64 / 1e6,
            inference.value_at_quantile(0.99) as f64 / 1e6,
            totals.samples_missing
        );
        self.last = Instant::now();
        self.last_totals = totals;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polling_stops_for_the_rest_of_a_second_once_its_budget_is_spent() {
        let start = Instant::now();
        let at = |ms: u64| start + Duration::from_millis(ms);
        let mut budget = PollBudget::new(start);
        assert!(budget.allows(at(0)));
        budget.spend(POLL_BUDGET - Duration::from_millis(1));
        assert!(budget.allows(at(100)));
        budget.spend(Duration::from_millis(2));
        // 1 ms over the budget in this second.
        assert!(!budget.allows(at(400)));
        assert!(!budget.allows(at(999)));
        assert!(budget.allows(at(1000)));
        budget.spend(POLL_BUDGET);
        assert!(!budget.allows(at(1500)));
        assert!(budget.allows(at(2100)));
    }
}
