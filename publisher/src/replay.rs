//! The replay loop: ticks from a source, perturbed, paced, written into shared memory.

use std::time::{Duration, Instant};

use common::clock::monotonic_ns;
use common::messages::{EndOfStream, EndReason, RunId, SensorSample};
use common::transport::{
    self, SAMPLE_MONITOR_TOPIC, SENSOR_TOPIC, SensorServices, TransportError, WaitForReadersError,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::perturbation::Perturbation;
use crate::source::{Reading, SampleSource};

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// The source's sample rate times this factor (1.0 is real time).
    Speed(f64),
    /// As fast as the readers take it, losslessly.
    Max,
}

/// Everything the replay needs besides the source.
#[derive(Debug, Clone)]
pub struct ReplaySettings {
    pub prefix: String,
    pub pacing: Pacing,
    /// Readers to wait for before the first reading.
    pub readers: usize,
    /// Give up when no reader came within this time (`None`: wait until stopped).
    pub reader_timeout: Option<Duration>,
    /// Give up when a reader has taken nothing for this long (it is stuck or dead).
    pub stalled_reader_timeout: Duration,
    /// Stop after this much of the source, in seconds of sensor time (every source: the
    /// synthetic one also trims its walks to it).
    pub duration_s: Option<f64>,
    /// Every Nth tick's readings also go to [`SAMPLE_MONITOR_TOPIC`].
    pub monitor_every: Option<u64>,
    pub progress: bool,
}

/// The longest the pacing sleeps between two looks for a termination request (Ctrl-C, the
/// launcher's SIGTERM, its death): a replay at one reading an hour still stops within this.
const MAX_SLEEP: Duration = Duration::from_millis(100);

/// What a replay did.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplaySummary {
    pub samples_sent: u64,
    /// Readings sent while no reader was connected (lost to every reader).
    pub samples_unheard: u64,
    pub contacts_announced: u64,
    pub ticks: u64,
    pub elapsed: Duration,
    /// Why the streams ended: the source's end, the duration, a termination request, a source
    /// cut short (what its ends say too).
    pub end_reason: EndReason,
    /// How far behind its pace a paced replay fell at worst (readers that cannot keep up
    /// hold the sends back); zero for `--max`.
    pub max_behind: Duration,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Readers(#[from] WaitForReadersError),
    /// The source failed (its streams were ended first).
    #[error("{0}; its streams were ended")]
    Source(String),
}

/// Replays `source` to the end (or until SIGINT / SIGTERM), then sends an end-of-stream per
/// stream; an interrupted replay still ends its streams, so the readers can report.
#[expect(
    clippy::expect_used,
    reason = "a constant template, parsed by every replay's test"
)]
pub fn replay(
    source: &mut dyn SampleSource,
    mut perturbation: Option<Perturbation>,
    settings: &ReplaySettings,
) -> Result<ReplaySummary, ReplayError> {
    let node = transport::process_node("publisher", &settings.prefix)?;
    let services = SensorServices::open(&node, SENSOR_TOPIC)?;
    let writer = services.writer(settings.stalled_reader_timeout)?;
    common::status!(
        "publisher: {}; waiting for {} reader(s) on {:?} (prefix {:?})",
        source.describe(),
        settings.readers,
        SENSOR_TOPIC.name,
        settings.prefix
    );
    writer.wait_for_readers(settings.readers, settings.reader_timeout)?;
    // Not waited for: a monitor that comes late misses the first readings, one that stalls
    // or dies loses the oldest (the topic is lossy), and the replay never waits for either.
    let monitor_services = match settings.monitor_every {
        Some(_) => Some(SensorServices::open(&node, SAMPLE_MONITOR_TOPIC)?),
        None => None,
    };
    let monitor = monitor_services
        .as_ref()
        .map(|s| s.writer(Duration::ZERO))
        .transpose()?;
    if let (Some(_), Some(every)) = (&monitor, settings.monitor_every) {
        common::status!(
            "publisher: the readings of one tick in {every} also to {:?} ({} monitor(s) now)",
            SAMPLE_MONITOR_TOPIC.name,
            monitor_services.as_ref().map_or(0, SensorServices::reader_count)
        );
    }
    // The launcher waits for this line.
    common::output!("ready");

    let streams = source.stream_count();
    let channels = source.channel_count();
    let sample_period_ns = 1e9 / source.sample_rate_hz();
    let period_ns = match settings.pacing {
        Pacing::Speed(_) | Pacing::Max if source.is_live() => None,
        Pacing::Speed(speed) => Some(sample_period_ns / speed),
        Pacing::Max => None,
    };
    let bar = if settings.progress {
        let bar = ProgressBar::new(source.tick_count());
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} {bar:40} {pos}/{len} ticks ({per_sec}, eta {eta})",
            )
            .expect("the template is valid"),
        );
        bar
    } else {
        ProgressBar::hidden()
    };

    let mut readings = vec![Reading::default(); streams];
    let mut in_stance = vec![false; streams];
    let mut contacts = vec![0u64; streams];
    let mut sent = vec![0u64; streams];
    // Readings sent while no classifier was connected to receive them: the report names them.
    let mut unheard = vec![0u64; streams];
    let mut monitored = vec![0u64; streams];
    let run = RunId::now();
    let mut sequence = 0u64;
    let mut interrupted = false;
    let max_ticks = settings.duration_s.map(|s| (s * source.sample_rate_hz()).ceil());
    let started = Instant::now();
    let start_ns = monotonic_ns();
    let mut max_behind = Duration::ZERO;
    'ticks: while max_ticks.is_none_or(|max| (sequence as f64) < max) && source.next_tick(&mut readings) {
        // A live source's lost readings: numbered past, so that the readers count them.
        sequence += source.ticks_lost();
        if let Some(period) = period_ns {
            // A pace so slow that the due time overflows is due never.
            let due = Duration::try_from_secs_f64(sequence as f64 * period / 1e9).unwrap_or(Duration::MAX);
            while let Some(wait) = due.checked_sub(started.elapsed()) {
                if wait.is_zero() {
                    break;
                }
                if transport::stop::sleep(&node, wait.min(MAX_SLEEP)).is_err() {
                    interrupted = true;
                    break 'ticks;
                }
            }
            // Back-pressure from a classifier slower than the pace holds the sends back.
            max_behind = max_behind.max(started.elapsed().saturating_sub(due));
        }
        if transport::termination_requested() {
            interrupted = true;
            break;
        }
        // The stream's own clock: the source's rate, whatever the pace of the replay (a
        // recording of a `--max` or `--speed 4` run keeps the data's timing).
        let sensor_time_ns = start_ns + (sequence as f64 * sample_period_ns) as u64;
        let tap = monitor.as_ref().filter(|_| {
            settings
                .monitor_every
                .is_some_and(|every| sequence.is_multiple_of(every))
        });
        for (stream, reading) in readings.iter_mut().enumerate() {
            if !reading.present {
                continue;
            }
            sent[stream] += 1;
            let stance = reading.truth.is_stance();
            if let Some(p) = perturbation.as_mut() {
                p.apply(&mut reading.values[..channels], stance);
            }
            if stance && !in_stance[stream] {
                contacts[stream] += 1;
            }
            in_stance[stream] = stance;
            let sample = SensorSample {
                sequence,
                sensor_time_ns,
                publish_time_ns: monotonic_ns(),
                publisher_run: run,
                stream_id: stream as u32,
                channel_count: channels as u32,
                values: reading.values,
                evaluation_truth: reading.truth,
            };
            // A classifier killed with its buffer full is removed and the replay goes on: the
            // next classifier takes the streams over, and the report counts what went where.
            let (reached, cleaned) = writer.send_past_dead_readers(&node, sample)?;
            if cleaned > 0 {
                common::status!(
                    "publisher: a classifier died; removed {cleaned} dead node(s); the streams go on for the next one"
                );
            }
            unheard[stream] += u64::from(reached == 0);
            if let Some(monitor) = tap {
                monitor.send(sample)?;
                monitored[stream] += 1;
            }
        }
        writer.notify()?;
        if let Some(monitor) = tap {
            monitor.notify()?;
        }
        sequence += 1;
        if sequence.is_multiple_of(256) {
            bar.set_position(sequence);
        }
    }
    bar.finish_and_clear();
    // A live source stops on a termination request by itself, while it waits for a reading.
    interrupted |= source.is_live() && transport::termination_requested();
    let end_reason = if source.failure().is_some() {
        EndReason::SourceFailed
    } else if interrupted {
        EndReason::Stopped
    } else if max_ticks.is_some_and(|max| sequence as f64 >= max) {
        EndReason::Duration
    } else if source.cut_short().is_some() {
        EndReason::CutShort
    } else {
        EndReason::SourceEnd
    };
    // A live source's end is not known beforehand.
    let source_ticks = if source.is_live() { 0 } else { source.tick_count() };
    let end = |stream: usize, samples_sent: u64, samples_unheard: u64, contacts_announced: u64| EndOfStream {
        samples_sent,
        samples_unheard,
        contacts_announced,
        publish_time_ns: monotonic_ns(),
        publisher_run: run,
        stream_id: stream as u32,
        stream_count: streams as u32,
        ticks_replayed: sequence,
        source_ticks,
        end_reason: end_reason as u32,
        reserved: 0,
    };
    for (stream, &contacts) in contacts.iter().enumerate() {
        writer.send_end(end(stream, sent[stream], unheard[stream], contacts))?;
        // What a monitor needs to count the readings it lost.
        if let Some(monitor) = &monitor {
            monitor.send_end(end(stream, monitored[stream], 0, 0))?;
        }
    }
    if let Some(failure) = source.failure() {
        return Err(ReplayError::Source(failure));
    }
    Ok(ReplaySummary {
        samples_sent: sent.iter().sum(),
        samples_unheard: unheard.iter().sum(),
        contacts_announced: contacts.iter().sum(),
        ticks: sequence,
        elapsed: started.elapsed(),
        end_reason,
        max_behind,
    })
}
