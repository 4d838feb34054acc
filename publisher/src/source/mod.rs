//! What the publisher replays: a source of ticks, one reading per stream (foot) per tick.
//!
//! - [`SyntheticSource`]: the built-in synthetic four-foot stream, or a selection of its walks;
//! - [`StitchedWindows`]: a data set's windows (a `terrain synth` directory's, a PUTany
//!   pickle's) stitched into streams with swing gaps;
//! - [`BorealTcRuns`]: BorealTC runs at their recorded rate, one stream per run;
//! - [`QcatTrials`]: QCAT trials as recorded, one continuous stream per trial;
//! - [`McapReadings`]: the readings of an MCAP file the recorder wrote (`--record-samples`);
//! - [`NetFtSensor`]: a live F/T sensor speaking ATI's Net F/T RDT protocol over UDP.

mod borealtc;
mod mcap_readings;
mod netft;
mod qcat;
mod stitched;
mod synthetic;

pub use borealtc::{BorealTcRuns, RunSelection};
pub use mcap_readings::McapReadings;
pub use netft::{NetFtSensor, NetFtSettings, RDT_PORT, RECORD_LEN, RdtRecord, rdt_request};
pub use qcat::QcatTrials;
pub use stitched::StitchedWindows;
pub use synthetic::{MAX_ROBOTS, STREAMS_PER_ROBOT, SyntheticSelection, SyntheticSource};

use common::dataset::{ChannelStats, Modality};
use common::messages::{GroundTruth, MAX_CHANNELS};
use terrain_data::dataset_files::DataError;

/// One stream's reading at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The first `channel_count` values are meaningful.
    pub values: [f32; MAX_CHANNELS],
    pub truth: GroundTruth,
    /// `false` once the stream has ended (a recording shorter than the others): nothing is sent
    /// for it from then on.
    pub present: bool,
}

impl Default for Reading {
    fn default() -> Self {
        Self {
            values: [0.0; MAX_CHANNELS],
            truth: GroundTruth::UNKNOWN,
            present: true,
        }
    }
}

/// Why a source cannot be opened.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Parameter(#[from] common::InvalidParameter),
    #[error("{0}")]
    Empty(String),
}

/// A replayable multi-stream source.
pub trait SampleSource {
    /// One line for the start-up message.
    fn describe(&self) -> String;
    fn stream_count(&self) -> usize;
    fn channel_count(&self) -> usize;
    fn sample_rate_hz(&self) -> f64;
    fn modalities(&self) -> Vec<Modality>;
    /// Ticks the replay will have, for the progress bar.
    fn tick_count(&self) -> u64;
    /// Per-channel statistics of the source's training data: the unit of the perturbations.
    fn training_stats(&self) -> Result<ChannelStats, SourceError>;
    /// Fills one reading per stream with the next tick; `false` once the source is exhausted.
    fn next_tick(&mut self, readings: &mut [Reading]) -> bool;
    /// A live source (a sensor) keeps its own pace: the replay sends each tick as it comes,
    /// whatever `--speed`.
    fn is_live(&self) -> bool {
        false
    }
    /// Ticks the source lost just before the one `next_tick` gave (a sensor's dropped
    /// packets): the replay numbers the readings past them, so that every reader counts them
    /// as missing.
    fn ticks_lost(&self) -> u64 {
        0
    }
    /// Why the source stopped before its end, once `next_tick` returned `false` (a sensor that
    /// reported an error): the replay ends the streams, then fails with it.
    fn failure(&self) -> Option<String> {
        None
    }
    /// Why the source ends before its end although it replays (a file cut short or damaged,
    /// opened with `--allow-truncated`): its streams end as cut short, and the report is
    /// incomplete.
    fn cut_short(&self) -> Option<String> {
        None
    }
}
