//! The latest predictions of each stream as the bridge put them on Zenoh, for a subscriber
//! that joins late and asks (`terrain/<robot>/predictions/latest`).
//!
//! Zenoh's own publisher cache lives in `zenoh-ext` and answers only its advanced
//! subscribers; a queryable answers a plain `get` from any Zenoh binding, so the cache is kept
//! here: a few JSON messages per stream, already serialised.

use std::collections::VecDeque;

use common::messages::MAX_STREAMS;

/// Up to `per_stream` messages of each of at most [`MAX_STREAMS`] streams.
#[derive(Debug)]
pub struct LatestPredictions {
    per_stream: usize,
    /// By stream id: (the order the message was put in, its JSON).
    streams: Vec<VecDeque<(u64, Vec<u8>)>>,
    put: u64,
}

impl LatestPredictions {
    pub fn new(per_stream: usize) -> Self {
        Self {
            per_stream,
            streams: vec![VecDeque::new(); MAX_STREAMS],
            put: 0,
        }
    }

    /// Keeps `json`, the message of a prediction of `stream`, in place of that stream's
    /// oldest when it has `per_stream` already. A stream id of [`MAX_STREAMS`] or more is
    /// beyond the contract (no classifier forms it) and is not kept; the caller says so.
    pub fn keep(&mut self, stream: u32, json: Vec<u8>) -> bool {
        let Some(kept) = self.streams.get_mut(stream as usize) else {
            return false;
        };
        if self.per_stream == 0 {
            return true;
        }
        if kept.len() == self.per_stream {
            kept.pop_front();
        }
        kept.push_back((self.put, json));
        self.put += 1;
        true
    }

    /// A JSON array of the kept messages, in the order they were put.
    pub fn to_json_array(&self) -> Vec<u8> {
        let mut kept: Vec<&(u64, Vec<u8>)> = self.streams.iter().flatten().collect();
        kept.sort_unstable_by_key(|(order, _)| *order);
        let length = kept.iter().map(|(_, json)| json.len() + 1).sum::<usize>() + 2;
        let mut array = Vec::with_capacity(length);
        array.push(b'[');
        for (i, (_, json)) in kept.iter().enumerate() {
            if i > 0 {
                array.push(b',');
            }
            array.extend_from_slice(json);
        }
        array.push(b']');
        array
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(stream: u32, window: u64) -> Vec<u8> {
        serde_json::to_vec(&serde_json::json!({ "stream": stream, "window": window })).unwrap()
    }

    fn windows(cache: &LatestPredictions) -> Vec<(u64, u64)> {
        let array: Vec<serde_json::Value> = serde_json::from_slice(&cache.to_json_array()).unwrap();
        array
            .iter()
            .map(|m| (m["stream"].as_u64().unwrap(), m["window"].as_u64().unwrap()))
            .collect()
    }

    #[test]
    fn keeps_the_latest_of_each_stream_in_the_order_they_were_put() {
        let mut cache = LatestPredictions::new(2);
        assert_eq!(cache.to_json_array(), b"[]");
        for (stream, window) in [(0, 0), (1, 0), (0, 1), (0, 2), (63, 0), (1, 1), (0, 3)] {
            assert!(cache.keep(stream, message(stream, window)));
        }
        // Stream 0's windows 0 and 1 made way for 2 and 3; a quiet stream keeps its own.
        assert_eq!(windows(&cache), [(1, 0), (0, 2), (63, 0), (1, 1), (0, 3)]);
    }

    #[test]
    fn a_stream_beyond_the_contract_is_not_kept_and_says_so() {
        let mut cache = LatestPredictions::new(16);
        assert!(!cache.keep(MAX_STREAMS as u32, message(64, 0)));
        assert!(!cache.keep(u32::MAX, message(u32::MAX, 0)));
        assert_eq!(windows(&cache), []);
        let mut none = LatestPredictions::new(0);
        assert!(none.keep(0, message(0, 0)));
        assert_eq!(windows(&none), []);
    }
}
