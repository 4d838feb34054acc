//! What a reader of the lossy live predictions missed, counted from the messages alone: each
//! stream of each publisher run numbers its windows from 0 (`window_sequence`), and its end
//! says how many were published (`windows_published`).
//!
//! ```
//! use common::prediction_gaps::PredictionGaps;
//! # let prediction = |window_sequence| common::messages::Prediction {
//! #     window_sequence, first_sample_sequence: 0, last_sample_sequence: 0,
//! #     last_sample_publish_ns: 0, last_sample_receive_ns: 0, inference_start_ns: 0,
//! #     inference_end_ns: 0, publish_time_ns: 0, publisher_run: common::messages::RunId(1),
//! #     classifier_run: common::messages::RunId(2), model: common::messages::ModelId::new("m", 0),
//! #     stream_id: 0, class: 0, class_count: 0,
//! #     evaluation_truth: common::messages::GroundTruth::UNKNOWN,
//! #     probabilities: [0.0; 16], modality_weights: [0.0; 8], engine: 0, reserved: 0 };
//! let mut gaps = PredictionGaps::default();
//! assert_eq!(gaps.on_prediction(&prediction(0)), 0);
//! // Windows 1 to 3 were overwritten while the reader was paused.
//! assert_eq!(gaps.on_prediction(&prediction(4)), 3);
//! assert_eq!(gaps.missed(), 3);
//! ```

use std::collections::HashMap;

use crate::messages::{Prediction, PredictionsEnd};

/// A stream of one classifier run and one publisher run.
type StreamKey = (u64, u64, u32);

/// The gaps a reader saw, per stream, and in all.
#[derive(Debug, Default, Clone)]
pub struct PredictionGaps {
    /// Per stream: the window after the last one taken, and how many were taken.
    streams: HashMap<StreamKey, (u64, u64)>,
    taken: u64,
    missed: u64,
}

impl PredictionGaps {
    /// Takes one prediction; returns how many of its stream's windows before it were missed.
    /// A stream's first prediction numbered `n` missed the `n` before it; an older or repeated
    /// window number (a replay) is taken without a gap.
    pub fn on_prediction(&mut self, prediction: &Prediction) -> u64 {
        let key = (
            prediction.classifier_run.0,
            prediction.publisher_run.0,
            prediction.stream_id,
        );
        let (next, taken) = self.streams.entry(key).or_insert((0, 0));
        let missed = prediction.window_sequence.saturating_sub(*next);
        *next = (*next).max(prediction.window_sequence.saturating_add(1));
        *taken += 1;
        self.taken += 1;
        self.missed += missed;
        missed
    }

    /// Takes a stream's end; returns how many of its last windows were missed (published
    /// after the last one taken). The stream is forgotten.
    pub fn on_end(&mut self, end: &PredictionsEnd) -> u64 {
        let key = (
            end.classifier_run.0,
            end.stream.publisher_run.0,
            end.stream.stream_id,
        );
        let next = self.streams.remove(&key).map_or(0, |(next, _)| next);
        let missed = end.windows_published.saturating_sub(next);
        self.missed += missed;
        missed
    }

    /// Predictions taken.
    pub fn taken(&self) -> u64 {
        self.taken
    }

    /// Predictions published that were never taken, as far as the gaps and ends tell.
    pub fn missed(&self) -> u64 {
        self.missed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{EndOfStream, RunId, test_prediction as prediction};

    fn end(publisher_run: u64, stream_id: u32, windows_published: u64) -> PredictionsEnd {
        PredictionsEnd {
            stream: EndOfStream {
                samples_sent: 0,
                samples_unheard: 0,
                contacts_announced: 0,
                publish_time_ns: 0,
                publisher_run: RunId(publisher_run),
                stream_id,
                stream_count: 2,
                ticks_replayed: 0,
                source_ticks: 0,
                end_reason: crate::messages::EndReason::SourceEnd as u32,
                reserved: 0,
            },
            classifier_run: RunId(9),
            samples_received: 0,
            samples_missing: 0,
            windows_published,
            windows_discarded: 0,
        }
    }

    #[test]
    fn gaps_are_counted_per_stream_and_run_and_closed_by_the_ends() {
        let mut gaps = PredictionGaps::default();
        // A late reader: stream 0 from window 5, stream 1 from its start.
        assert_eq!(gaps.on_prediction(&prediction(1, 0, 5)), 5);
        assert_eq!(gaps.on_prediction(&prediction(1, 1, 0)), 0);
        assert_eq!(gaps.on_prediction(&prediction(1, 0, 6)), 0);
        // A pause: stream 1 lost windows 1 and 2.
        assert_eq!(gaps.on_prediction(&prediction(1, 1, 3)), 2);
        // A repeated window is no gap, and does not move the stream back.
        assert_eq!(gaps.on_prediction(&prediction(1, 1, 3)), 0);
        // A new publisher run numbers from 0 again: another stream.
        assert_eq!(gaps.on_prediction(&prediction(2, 0, 0)), 0);
        // Stream 0 published 9: windows 7 and 8 came after the last one taken.
        assert_eq!(gaps.on_end(&end(1, 0, 9)), 2);
        assert_eq!(gaps.on_end(&end(1, 1, 4)), 0);
        // An end of a stream never seen: every window was missed.
        assert_eq!(gaps.on_end(&end(3, 0, 4)), 4);
        assert_eq!(gaps.taken(), 6);
        assert_eq!(gaps.missed(), 5 + 2 + 2 + 4);
    }
}
