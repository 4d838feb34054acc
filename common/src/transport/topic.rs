//! The pipeline's topics and the settings of their services: the part of the contract that
//! every client, in any language, opens alike (`docs/interface.md` lists them for other
//! languages).

use iceoryx2::prelude::EventId;

/// One direction of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// Service of the messages, also the name of the event service.
    pub name: &'static str,
    /// Service of the end-of-stream messages.
    pub end_name: &'static str,
    /// Messages a reader can hold before the writer has to wait (or, lossy, overwrite).
    pub reader_buffer: usize,
    /// iceoryx2's safe overflow: a full reader buffer loses its oldest message rather than
    /// hold up the writer. For readers the pipeline must never wait for.
    pub lossy: bool,
    /// Readers the services have room for (subscribers, and listeners of the wake-up event).
    pub max_readers: usize,
    /// Messages the writer keeps for a reader that connects late (iceoryx2's history).
    pub history: usize,
}

impl Topic {
    /// Whether the writer waits for its readers' answer before it sends (see the module
    /// documentation of [`crate::transport`]). Lossless topics only: a lossy topic's writer
    /// never waits, and a late reader gets its history instead.
    pub const fn has_handshake(&self) -> bool {
        !self.lossy
    }

    /// Nodes that may have the services open at once: the readers, the writer and room for a
    /// restarted one whose dead predecessor was not cleaned up yet, and a tool such as
    /// iceoryx2's CLI.
    pub const fn max_nodes(&self) -> usize {
        self.max_readers + 2 * MAX_WRITERS + 2
    }

    /// Refuses to wait for more readers (`--readers N`) than the services have room for: such
    /// a wait would never end.
    pub fn check_readers(&self, readers: usize) -> Result<(), String> {
        if readers <= self.max_readers {
            Ok(())
        } else {
            Err(format!(
                "--readers {readers}: expected at most {} (the readers {:?} has room for)",
                self.max_readers, self.name
            ))
        }
    }

    /// The `.../ready` event service of a topic with a handshake: readers -> writer.
    pub fn ready_name(&self) -> String {
        format!("{}/ready", self.name)
    }
}

/// Publisher -> classifier: one [`SensorSample`](crate::messages::SensorSample) per reading,
/// [`EndOfStream`](crate::messages::EndOfStream) per stream. The buffer holds about 0.6 s of
/// four feet at 400 Hz, far more than one inference. Readers: the classifier, the recorder
/// with `--record-samples`, and room for restarts.
pub const SENSOR_TOPIC: Topic = Topic {
    name: "terrain/samples",
    end_name: "terrain/samples/end",
    reader_buffer: 1024,
    lossy: false,
    max_readers: 4,
    history: 0,
};

/// Publisher -> monitors (the bridge): every Nth reading of each stream, when the publisher is
/// asked for them (`--monitor-every N`), and per stream an end whose `samples_sent` counts
/// them, so that a monitor knows how many it lost. Lossy: a monitor never holds up the replay.
pub const SAMPLE_MONITOR_TOPIC: Topic = Topic {
    name: "terrain/samples/monitor",
    end_name: "terrain/samples/monitor/end",
    reader_buffer: 256,
    lossy: true,
    max_readers: 4,
    history: 0,
};

/// Classifier -> recorder: one [`Prediction`](crate::messages::Prediction) per window,
/// [`PredictionsEnd`](crate::messages::PredictionsEnd) per stream, lossless. Its readers are
/// the ones the classifier waits for: the recorder and the readers a run declares
/// (`pipeline run --prediction-readers N`); a reader that stops taking messages stops the
/// classifier, named. Other readers take [`LIVE_PREDICTION_TOPIC`].
pub const PREDICTION_TOPIC: Topic = Topic {
    name: "terrain/predictions",
    end_name: "terrain/predictions/end",
    reader_buffer: 256,
    lossy: false,
    max_readers: 8,
    history: 0,
};

/// Classifier -> the robot's own software (a controller, a dashboard, the bridge): the same
/// predictions and ends as [`PREDICTION_TOPIC`], on services that never hold up the
/// classifier. Lossy: a reader that stalls loses its oldest predictions, and sees how many
/// from the gaps in each stream's `window_sequence` (and from the stream's end, which counts
/// the windows published). A reader that connects late first gets the latest
/// `history` predictions: 16 for each of the 64 streams a classifier serves.
pub const LIVE_PREDICTION_TOPIC: Topic = Topic {
    name: "terrain/predictions/live",
    end_name: "terrain/predictions/live/end",
    reader_buffer: 1024,
    lossy: true,
    max_readers: 16,
    history: 1024,
};

/// Every topic of the contract.
pub const TOPICS: [Topic; 4] = [
    SENSOR_TOPIC,
    SAMPLE_MONITOR_TOPIC,
    PREDICTION_TOPIC,
    LIVE_PREDICTION_TOPIC,
];

/// Ends of stream a reader can hold: one per stream, for as many streams as a classifier
/// serves.
pub(crate) const END_BUFFER: usize = 64;

/// Messages a reader may hold borrowed at once.
pub(crate) const MAX_BORROWED: usize = 2;

/// One writer per topic: a second one is refused by iceoryx2 itself, whatever its language.
pub(crate) const MAX_WRITERS: usize = 1;

/// Notifiers of a topic's wake-up event: the writer, and room for a restarted one whose
/// predecessor's notifier is still being removed.
pub(crate) const MAX_NOTIFIERS: usize = MAX_WRITERS + 1;

/// Event id a writer notifies after sending messages.
pub(crate) const DATA_EVENT: EventId = EventId::new(0);
/// Event id a writer notifies after sending an end-of-stream message.
pub(crate) const END_EVENT: EventId = EventId::new(1);
/// Event id a writer notifies when it has connected to the readers present (the handshake).
pub(crate) const HELLO_EVENT: EventId = EventId::new(2);

/// The service attribute that names the contract's version: every service is created with
/// it, and a service without it, or with another version, is refused with both named.
pub const CONTRACT_KEY: &str = "terrain.contract";
/// The version of the contract this build speaks (`docs/interface.md`); it changes with any
/// change to a payload layout, a service name or setting, or the handshake.
pub const CONTRACT_VERSION: &str = "2";
