//! Which true contacts had a window, counted in memory that does not grow with the run: a
//! recorder on a robot runs for days, and one entry per contact ever seen (the first version's
//! map) grew by about 50 bytes a contact, some 1.5 MB an hour at a trot.

use std::collections::{BTreeMap, VecDeque};

use common::messages::RunId;

/// Distinct contacts remembered per stream. A stream's windows are classified in order, so a
/// contact's windows arrive together, and a contact reappears only after a handful of others
/// at most (a window cut late, or a classifier that took the stream over); 64 is far beyond.
const REMEMBERED: usize = 64;

/// The contacts of every (publisher run, stream) that had a window, and the windows beyond
/// each contact's first.
#[derive(Debug, Default)]
pub struct ContactTally {
    streams: BTreeMap<(RunId, u32), StreamContacts>,
    found: u64,
    duplicate_windows: u64,
}

#[derive(Debug, Default)]
struct StreamContacts {
    /// The latest distinct contacts, oldest first.
    recent: VecDeque<u32>,
}

impl ContactTally {
    /// A window of `contact` on `stream` of publisher run `run`.
    pub fn add(&mut self, run: RunId, stream: u32, contact: u32) {
        let recent = &mut self.streams.entry((run, stream)).or_default().recent;
        if recent.contains(&contact) {
            self.duplicate_windows += 1;
            return;
        }
        self.found += 1;
        if recent.len() == REMEMBERED {
            recent.pop_front();
        }
        recent.push_back(contact);
    }

    /// Contacts that had at least one window.
    pub fn found(&self) -> u64 {
        self.found
    }

    /// Windows of a contact beyond its first.
    pub fn duplicate_windows(&self) -> u64 {
        self.duplicate_windows
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_contact_counts_once_per_run_and_stream_and_its_other_windows_are_duplicates() {
        let mut tally = ContactTally::default();
        let (a, b) = (RunId(1), RunId(2));
        for (run, stream, contact) in [(a, 0, 1), (a, 0, 1), (a, 0, 2), (a, 1, 1), (b, 0, 1), (a, 0, 2)] {
            tally.add(run, stream, contact);
        }
        assert_eq!((tally.found(), tally.duplicate_windows()), (4, 2));
    }

    #[test]
    fn memory_stays_bounded_over_a_long_run_and_the_counts_stay_exact() {
        let mut tally = ContactTally::default();
        let run = RunId(1);
        // Ten thousand contacts on four streams, each with a second window, and an earlier
        // contact's window arriving a few contacts late.
        for contact in 0..10_000u32 {
            for stream in 0..4 {
                tally.add(run, stream, contact);
                tally.add(run, stream, contact);
                tally.add(run, stream, contact.saturating_sub(5));
            }
        }
        assert_eq!(tally.found(), 40_000);
        assert_eq!(tally.duplicate_windows(), 80_000);
        assert!(tally.streams.values().all(|s| s.recent.len() == REMEMBERED));
    }
}
