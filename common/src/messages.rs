//! The payloads that cross iceoryx2 shared memory between the pipeline's processes.
//!
//! Every type is `#[repr(C)]`, plain old data and carries a stable `type_name`: iceoryx2
//! compares type names when a port connects, and `core::any::type_name` would differ between
//! binaries that name the module path differently. Field order puts the 8-byte fields first so
//! that no implicit padding appears; the tests below pin sizes and offsets.
//!
//! Timestamps are nanoseconds of `CLOCK_MONOTONIC` (see [`crate::clock`]), which every process
//! on one machine shares, so latencies can be computed across processes.

use iceoryx2::prelude::ZeroCopySend;

/// Largest channel count one reading can carry (QCAT's 22 channels fit, with room).
pub const MAX_CHANNELS: usize = 24;
/// Largest class count a prediction can carry.
pub const MAX_CLASSES: usize = 16;
/// Largest modality count whose attention weights a prediction can carry (BorealTC has 4).
pub const MAX_MODALITIES: usize = 8;
/// Streams one run carries at most (a robot has a handful of feet or IMUs): a stream id is
/// below this, so that every reader can hold per-stream state in a fixed table.
pub const MAX_STREAMS: usize = 64;

/// Names one run of one process: the `CLOCK_MONOTONIC` nanosecond at which it started, which
/// every process of the machine reads alike. A restarted publisher or classifier gets a new one,
/// later than the last, so that the recorder accounts for each run apart and can tell whether it
/// started after a run began.
#[repr(C)]
#[derive(ZeroCopySend, Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[type_name("terrain::RunId")]
pub struct RunId(pub u64);

impl RunId {
    /// The id of a run starting now.
    pub fn now() -> Self {
        Self(crate::clock::monotonic_ns())
    }
}

/// Evaluation-only ground truth that travels with the data.
///
/// The classifier copies it into its predictions so that the recorder can score them; it never
/// reads it to make a decision. Datasets without per-sample truth send [`GroundTruth::UNKNOWN`].
#[repr(C)]
#[derive(ZeroCopySend, Debug, Clone, Copy, PartialEq, Eq)]
#[type_name("terrain::GroundTruth")]
pub struct GroundTruth {
    /// Index of the true contact (stance phase) within its stream, [`GroundTruth::NO_CONTACT`]
    /// outside stance.
    pub contact: u32,
    /// Terrain class index, [`GroundTruth::NO_TERRAIN`] when unknown.
    pub terrain: u16,
    /// 1 while the foot is truly in stance, 0 in swing.
    pub in_stance: u8,
    /// Keeps the layout explicit (no implicit padding); always 0.
    reserved: u8,
}

impl GroundTruth {
    pub const NO_CONTACT: u32 = u32::MAX;
    pub const NO_TERRAIN: u16 = u16::MAX;
    pub const UNKNOWN: GroundTruth = GroundTruth::swing(GroundTruth::NO_TERRAIN);

    /// Truth of a sample inside true contact number `contact` on `terrain`.
    pub const fn stance(terrain: u16, contact: u32) -> Self {
        Self {
            contact,
            terrain,
            in_stance: 1,
            reserved: 0,
        }
    }

    /// Truth of a sample outside any contact, while the robot is on `terrain`.
    pub const fn swing(terrain: u16) -> Self {
        Self {
            contact: Self::NO_CONTACT,
            terrain,
            in_stance: 0,
            reserved: 0,
        }
    }

    pub const fn is_stance(&self) -> bool {
        self.in_stance != 0
    }
}

/// One sensor reading of one stream (a foot's F/T sensor, or an IMU): one message per reading,
/// never batched, so that no reading waits for others before it is sent.
#[repr(C)]
#[derive(ZeroCopySend, Debug, Clone, Copy, PartialEq)]
#[type_name("terrain::SensorSample")]
pub struct SensorSample {
    /// Position of this reading in its stream, from 0, +1 per reading; a gap means loss.
    pub sequence: u64,
    /// When the sensor measured it, on the stream's own clock (dataset time for replays).
    pub sensor_time_ns: u64,
    /// When the publisher sent it (`CLOCK_MONOTONIC`); the transport latency starts here.
    pub publish_time_ns: u64,
    /// The publisher run this reading belongs to: [`RunId`] of the publisher process.
    pub publisher_run: RunId,
    /// Which stream (foot, or sensor) this reading belongs to.
    pub stream_id: u32,
    /// How many leading entries of `values` are valid.
    pub channel_count: u32,
    /// The channel values in the stream's declared order (for F/T: Fx, Fy, Fz in N, Tx, Ty, Tz
    /// in N·m); entries past `channel_count` are 0.
    pub values: [f32; MAX_CHANNELS],
    /// Evaluation only: never an input to the classifier's decision.
    pub evaluation_truth: GroundTruth,
}

impl SensorSample {
    /// The valid channel values.
    pub fn channels(&self) -> &[f32] {
        &self.values[..(self.channel_count as usize).min(MAX_CHANNELS)]
    }
}

/// Which model produced a prediction: a short name and a digest of the model file, so that
/// reports can never mix up two trainings of the same architecture.
#[repr(C)]
#[derive(ZeroCopySend, Debug, Clone, Copy, PartialEq, Eq)]
#[type_name("terrain::ModelId")]
pub struct ModelId {
    /// Digest of the model file's bytes.
    pub digest: u64,
    /// UTF-8 name, zero-padded (for example `haptr2-light`).
    pub name: [u8; 32],
}

impl ModelId {
    /// Builds an id; a name longer than 32 bytes is cut at a character boundary.
    pub fn new(name: &str, digest: u64) -> Self {
        let mut end = name.len().min(32);
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0u8; 32];
        bytes[..end].copy_from_slice(&name.as_bytes()[..end]);
        Self { digest, name: bytes }
    }

    pub fn name(&self) -> &str {
        let len = self.name.iter().position(|&b| b == 0).unwrap_or(32);
        // `new` only ever stores whole characters, so this cannot fail for ids it built.
        core::str::from_utf8(&self.name[..len]).unwrap_or("<invalid utf-8>")
    }

    /// The digest as reports and messages give it: 16 hex digits.
    pub fn digest_hex(&self) -> String {
        format!("{:016x}", self.digest)
    }
}

/// The classifier's decision for one window of one stream.
#[repr(C)]
#[derive(ZeroCopySend, Debug, Clone, Copy, PartialEq)]
#[type_name("terrain::Prediction")]
pub struct Prediction {
    /// Position of this window among the windows the classifier formed on this stream.
    pub window_sequence: u64,
    /// Sequence number of the window's first sample (the detected contact onset).
    pub first_sample_sequence: u64,
    /// Sequence number of the window's last sample.
    pub last_sample_sequence: u64,
    /// `publish_time_ns` of the window's last sample: end-to-end latency starts here.
    pub last_sample_publish_ns: u64,
    /// When the classifier took the last sample from shared memory (transport ends here).
    pub last_sample_receive_ns: u64,
    /// When inference started (the wait for the window ends here).
    pub inference_start_ns: u64,
    /// When inference finished.
    pub inference_end_ns: u64,
    /// When the classifier sent this prediction.
    pub publish_time_ns: u64,
    /// The publisher run of the window's readings.
    pub publisher_run: RunId,
    /// The classifier process that formed the window: after a restart, the recorder tells the
    /// predictions of the stopped classifier from those of its successor.
    pub classifier_run: RunId,
    pub model: ModelId,
    pub stream_id: u32,
    /// The predicted class index.
    pub class: u16,
    /// How many leading entries of `probabilities` are valid.
    pub class_count: u16,
    /// Evaluation only: the truth at the window's confirmed contact, copied from the samples.
    pub evaluation_truth: GroundTruth,
    /// Class probabilities (softmax output, or vote shares for nearest-neighbour methods).
    pub probabilities: [f32; MAX_CLASSES],
    /// Models with a Modality Attention Layer: each modality's weight averaged over the
    /// window's time steps (the weights of a step sum to 1), in the model's modality order.
    /// Zeros beyond the model's modalities, and all zeros for a model without the layer.
    pub modality_weights: [f32; MAX_MODALITIES],
    /// The engine that computed this prediction: [`crate::engine::Engine::code`].
    pub engine: u32,
    /// Keeps the layout explicit (no implicit padding); always 0.
    pub reserved: u32,
}

impl Prediction {
    pub fn probabilities(&self) -> &[f32] {
        &self.probabilities[..(self.class_count as usize).min(MAX_CLASSES)]
    }
}

/// Sent once per stream by the publisher after its last reading.
#[repr(C)]
#[derive(ZeroCopySend, Debug, Clone, Copy, PartialEq, Eq)]
#[type_name("terrain::EndOfStream")]
pub struct EndOfStream {
    /// Readings sent on this stream.
    pub samples_sent: u64,
    /// Readings of `samples_sent` that no reader was connected to receive (no classifier ran).
    pub samples_unheard: u64,
    /// True contacts in the replayed stream according to its ground truth: the windows a
    /// perfect segmenter would form.
    pub contacts_announced: u64,
    /// When the publisher sent this message.
    pub publish_time_ns: u64,
    /// The publisher run that ends.
    pub publisher_run: RunId,
    pub stream_id: u32,
    /// How many streams the run has, so that a reader knows when every one has ended.
    pub stream_count: u32,
    /// Ticks of the source the run replayed (its streams share the source's clock).
    pub ticks_replayed: u64,
    /// Ticks the source holds; 0 when it has no end known beforehand (a live sensor, an
    /// outside writer).
    pub source_ticks: u64,
    /// Why the stream ended: an [`EndReason`] code ([`EndOfStream::end_reason`]).
    pub end_reason: u32,
    /// Keeps the layout explicit (no implicit padding); always 0.
    pub reserved: u32,
}

impl EndOfStream {
    /// Why the stream ended; `Err` with the code when it is none this build knows.
    pub fn end_reason(&self) -> Result<EndReason, u32> {
        EndReason::from_code(self.end_reason).ok_or(self.end_reason)
    }
}

/// Why a stream ended, as its writer says in [`EndOfStream::end_reason`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum EndReason {
    /// The source had no more readings: all of it was sent.
    SourceEnd = 0,
    /// The run's `--duration` was reached.
    Duration = 1,
    /// A termination request (SIGINT, SIGTERM) ended it early, as asked.
    Stopped = 2,
    /// The source ends before its end: a file cut short or damaged, replayed up to the damage
    /// because the user allowed it (`--allow-truncated`).
    CutShort = 3,
    /// The source failed (a sensor that reported an error); the writer exits with it.
    SourceFailed = 4,
}

impl EndReason {
    pub const ALL: [EndReason; 5] = [
        EndReason::SourceEnd,
        EndReason::Duration,
        EndReason::Stopped,
        EndReason::CutShort,
        EndReason::SourceFailed,
    ];

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|reason| *reason as u32 == code)
    }

    /// The name reports give it (`source_end`, `cut_short`, ...).
    pub fn name(self) -> &'static str {
        match self {
            EndReason::SourceEnd => "source_end",
            EndReason::Duration => "duration",
            EndReason::Stopped => "stopped",
            EndReason::CutShort => "cut_short",
            EndReason::SourceFailed => "source_failed",
        }
    }

    /// Whether the stream holds what was asked of its source: all of it, or up to the
    /// duration or the stop the user asked for. A stream cut short or failed does not.
    pub fn is_as_asked(self) -> bool {
        matches!(
            self,
            EndReason::SourceEnd | EndReason::Duration | EndReason::Stopped
        )
    }
}

/// Sent once per stream by the classifier when the publisher's [`EndOfStream`] arrives, after
/// the stream's last prediction: what the recorder needs to account for every window.
#[repr(C)]
#[derive(ZeroCopySend, Debug, Clone, Copy, PartialEq, Eq)]
#[type_name("terrain::PredictionsEnd")]
pub struct PredictionsEnd {
    /// The publisher's end of the stream, forwarded as it came.
    pub stream: EndOfStream,
    /// The classifier that forwards the end; the counts below are its own.
    pub classifier_run: RunId,
    /// Readings of this stream the classifier received.
    pub samples_received: u64,
    /// Readings missing between consecutive sequence numbers (0 on a lossless run).
    pub samples_missing: u64,
    /// Windows formed and published as predictions.
    pub windows_published: u64,
    /// Windows dropped because a reading in them was not finite.
    pub windows_discarded: u64,
}

/// A prediction with every field but its stream and window numbers zero, for the tests of
/// what reads predictions.
#[cfg(test)]
pub(crate) fn test_prediction(publisher_run: u64, stream_id: u32, window_sequence: u64) -> Prediction {
    Prediction {
        window_sequence,
        first_sample_sequence: 0,
        last_sample_sequence: 0,
        last_sample_publish_ns: 0,
        last_sample_receive_ns: 0,
        inference_start_ns: 0,
        inference_end_ns: 0,
        publish_time_ns: 0,
        publisher_run: RunId(publisher_run),
        classifier_run: RunId(9),
        model: ModelId::new("test", 0),
        stream_id,
        class: 0,
        class_count: 0,
        evaluation_truth: GroundTruth::UNKNOWN,
        probabilities: [0.0; MAX_CLASSES],
        modality_weights: [0.0; MAX_MODALITIES],
        engine: 0,
        reserved: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn layouts_have_no_implicit_padding() {
        assert_eq!(size_of::<GroundTruth>(), 4 + 2 + 1 + 1);
        assert_eq!(align_of::<GroundTruth>(), 4);

        assert_eq!(size_of::<RunId>(), 8);
        assert_eq!(size_of::<SensorSample>(), 4 * 8 + 2 * 4 + MAX_CHANNELS * 4 + 8);
        assert_eq!(size_of::<SensorSample>(), 144);
        assert_eq!(offset_of!(SensorSample, values), 40);
        assert_eq!(offset_of!(SensorSample, evaluation_truth), 136);

        assert_eq!(size_of::<ModelId>(), 40);
        assert_eq!(
            size_of::<Prediction>(),
            10 * 8 + 40 + 4 + 2 + 2 + 8 + MAX_CLASSES * 4 + MAX_MODALITIES * 4 + 2 * 4
        );
        assert_eq!(size_of::<Prediction>(), 240);
        assert_eq!(offset_of!(Prediction, engine), 232);
        assert_eq!(offset_of!(Prediction, probabilities), 136);
        assert_eq!(offset_of!(Prediction, modality_weights), 200);

        assert_eq!(size_of::<EndOfStream>(), 5 * 8 + 2 * 4 + 2 * 8 + 2 * 4);
        assert_eq!(size_of::<EndOfStream>(), 72);
        assert_eq!(offset_of!(EndOfStream, stream_count), 44);
        assert_eq!(offset_of!(EndOfStream, end_reason), 64);
        assert_eq!(size_of::<PredictionsEnd>(), 72 + 5 * 8);
    }

    #[test]
    fn type_names_are_stable_across_binaries() {
        use iceoryx2::prelude::ZeroCopySend;
        // SAFETY: `type_name` is only unsafe to implement, reading it is always fine.
        unsafe {
            assert_eq!(SensorSample::type_name(), "terrain::SensorSample");
            assert_eq!(Prediction::type_name(), "terrain::Prediction");
            assert_eq!(EndOfStream::type_name(), "terrain::EndOfStream");
            assert_eq!(PredictionsEnd::type_name(), "terrain::PredictionsEnd");
        }
    }

    #[test]
    fn end_reasons_keep_their_codes_and_names() {
        for (code, reason) in EndReason::ALL.into_iter().enumerate() {
            assert_eq!(EndReason::from_code(code as u32), Some(reason));
            assert_eq!(serde_json::to_value(reason).unwrap(), reason.name());
        }
        assert_eq!(EndReason::from_code(5), None);
        let asked: Vec<bool> = EndReason::ALL.into_iter().map(EndReason::is_as_asked).collect();
        assert_eq!(asked, [true, true, true, false, false]);
    }

    #[test]
    fn model_id_keeps_whole_characters() {
        let id = ModelId::new("haptr2-light", 7);
        assert_eq!(id.name(), "haptr2-light");
        // 31 ASCII bytes then a 2-byte character that would straddle the 32-byte limit.
        let long = format!("{}é", "a".repeat(31));
        assert_eq!(ModelId::new(&long, 0).name(), "a".repeat(31));
    }

    #[test]
    fn sample_exposes_only_valid_channels() {
        let mut sample = SensorSample {
            sequence: 0,
            sensor_time_ns: 0,
            publish_time_ns: 0,
            publisher_run: RunId(1),
            stream_id: 0,
            channel_count: 6,
            values: [0.0; MAX_CHANNELS],
            evaluation_truth: GroundTruth::UNKNOWN,
        };
        sample.values[5] = 1.5;
        sample.values[6] = 9.0;
        assert_eq!(sample.channels().len(), 6);
        assert_eq!(sample.channels()[5], 1.5);
    }
}
