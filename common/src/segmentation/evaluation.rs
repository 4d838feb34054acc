//! How the contacts a segmenter found compare with the true ones.

use serde::Serialize;

/// A true stance in one stream: sample indices, `end` exclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrueContact {
    pub onset: u64,
    pub end: u64,
}

/// Contacts found, missed and invented, and how far the found onsets are from the true ones.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentationEvaluation {
    pub true_contacts: usize,
    /// True contacts with a detected window.
    pub found: usize,
    pub missed: usize,
    /// Detections that match no true contact, or a contact already found.
    pub false_contacts: usize,
    /// Share of true contacts found, 0..1.
    pub found_share: f64,
    /// Detected minus true onset, in samples, over the found contacts.
    pub onset_error_mean: f64,
    pub onset_error_median: i64,
    /// 99th percentile and maximum of the absolute onset error, in samples.
    pub onset_error_abs_p99: u64,
    pub onset_error_abs_max: u64,
}

/// Matches detected window onsets to true contacts, stream by stream, and sums up.
///
/// A detection matches the contact in which its onset lies, or the next one if the onset is at
/// most `early_tolerance` samples before it (an onset taken from noise just before touchdown).
#[derive(Debug, Clone)]
pub struct ContactMatcher {
    early_tolerance: u64,
    true_contacts: usize,
    false_contacts: usize,
    /// Detected minus true onset of every found contact.
    errors: Vec<i64>,
}

impl ContactMatcher {
    pub fn new(early_tolerance: u64) -> Self {
        Self {
            early_tolerance,
            true_contacts: 0,
            false_contacts: 0,
            errors: Vec::new(),
        }
    }

    /// Adds one stream; both lists sorted by onset, in that stream's sample indices.
    pub fn add_stream(&mut self, truth: &[TrueContact], detected_onsets: &[u64]) {
        let mut matched = vec![false; truth.len()];
        for &onset in detected_onsets {
            // The first true contact that has not ended by this onset.
            let candidate = truth.partition_point(|c| c.end <= onset);
            match truth.get(candidate) {
                Some(contact) if onset + self.early_tolerance >= contact.onset && !matched[candidate] => {
                    matched[candidate] = true;
                    self.errors.push(onset as i64 - contact.onset as i64);
                }
                _ => self.false_contacts += 1,
            }
        }
        self.true_contacts += truth.len();
    }

    pub fn evaluation(&self) -> SegmentationEvaluation {
        let found = self.errors.len();
        let mut sorted = self.errors.clone();
        sorted.sort_unstable();
        let mut abs: Vec<u64> = self.errors.iter().map(|e| e.unsigned_abs()).collect();
        abs.sort_unstable();
        let p99_rank = ((found as f64 * 0.99).ceil() as usize).saturating_sub(1);
        SegmentationEvaluation {
            true_contacts: self.true_contacts,
            found,
            missed: self.true_contacts - found,
            false_contacts: self.false_contacts,
            found_share: if self.true_contacts == 0 {
                1.0
            } else {
                found as f64 / self.true_contacts as f64
            },
            onset_error_mean: if found == 0 {
                0.0
            } else {
                self.errors.iter().sum::<i64>() as f64 / found as f64
            },
            onset_error_median: sorted.get(found / 2).copied().unwrap_or(0),
            onset_error_abs_p99: abs.get(p99_rank).copied().unwrap_or(0),
            onset_error_abs_max: abs.last().copied().unwrap_or(0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_misses_false_and_duplicate_detections() {
        let truth = [
            TrueContact { onset: 100, end: 250 },
            TrueContact { onset: 400, end: 550 },
            TrueContact { onset: 700, end: 850 },
        ];
        // 102 finds the first; 180 is a second detection inside it (false); 398 is 2 early
        // (within tolerance) for the second; 600 is in swing (false); the third is missed.
        let mut matcher = ContactMatcher::new(3);
        matcher.add_stream(&truth, &[102, 180, 398, 600]);
        let eval = matcher.evaluation();
        assert_eq!((eval.found, eval.missed, eval.false_contacts), (2, 1, 2));
        assert!((eval.found_share - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(eval.onset_error_mean, 0.0);
        assert_eq!(eval.onset_error_abs_max, 2);
        // Too early for the tolerance: false.
        matcher.add_stream(&truth, &[390]);
        let eval = matcher.evaluation();
        assert_eq!((eval.true_contacts, eval.found, eval.false_contacts), (6, 2, 3));
    }
}
