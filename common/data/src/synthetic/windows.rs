//! The synthetic stream cut into labelled windows: one window of `window_length` samples per
//! true contact, from the first sample in stance (PUTany crops from the instant of contact),
//! put in the split of the walk it belongs to.

use super::stream::{ContactRecord, SyntheticStream};
use super::{CHANNEL_NAMES, CHANNELS, FEET, SyntheticConfig, Terrain, WalkPlan, modalities};
use common::dataset::{Dataset, DatasetInfo, Split, WindowSet, Windowing};
use common::error::InvalidParameter;

/// The labelled data set of a synthetic campaign, with its ground truth.
#[derive(Debug, Clone)]
pub struct SyntheticWindows {
    pub dataset: Dataset,
    pub walks: Vec<WalkPlan>,
    /// Every true contact of the campaign, in the order they ended.
    pub contacts: Vec<ContactRecord>,
}

/// A window being filled from a contact's onset.
struct OpenWindow {
    terrain: u16,
    walk: u32,
    values: Vec<f32>,
}

/// Generates `config`'s campaign and cuts it into the labelled splits.
pub fn synthetic_dataset(config: &SyntheticConfig) -> Result<SyntheticWindows, InvalidParameter> {
    let stream = SyntheticStream::new(config)?;
    let walks = stream.walks().to_vec();
    let length = config.window_length;
    let info = DatasetInfo {
        name: format!("synthetic (seed {})", config.seed),
        class_names: Terrain::ALL.iter().map(|t| t.name().to_owned()).collect(),
        channel_names: CHANNEL_NAMES.iter().map(|c| (*c).to_owned()).collect(),
        modalities: modalities(),
        sample_rate_hz: config.sample_rate_hz,
        window_length: length,
        windowing: Windowing::Contact,
    };
    let mut sets = Split::ALL.map(|_| WindowSet::empty(length, CHANNELS));
    // More than one window per foot can be open when the gait cycle is shorter than a window.
    let mut open: [Vec<OpenWindow>; FEET] = Default::default();
    let mut last_contact = [None; FEET];
    let mut contacts = Vec::new();
    for tick in stream {
        for (foot, reading) in tick.feet.iter().enumerate() {
            let truth = reading.truth;
            if truth.is_stance() && last_contact[foot] != Some(truth.contact) {
                last_contact[foot] = Some(truth.contact);
                open[foot].push(OpenWindow {
                    terrain: truth.terrain,
                    walk: reading.walk,
                    values: Vec::with_capacity(length * CHANNELS),
                });
            }
            for window in &mut open[foot] {
                window.values.extend_from_slice(&reading.values);
            }
            open[foot].retain(|window| {
                let full = window.values.len() == length * CHANNELS;
                if full {
                    let split = walks[window.walk as usize].split;
                    sets[split as usize].push(&window.values, window.terrain, window.walk);
                }
                !full
            });
            contacts.extend(reading.ended);
        }
    }
    let [train, validation, test] = sets;
    Ok(SyntheticWindows {
        dataset: Dataset {
            info,
            train,
            validation,
            test,
        },
        walks,
        contacts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_contact_gives_one_window_in_its_walks_split() {
        let mut config = SyntheticConfig::with_seed(5);
        config.walks_per_terrain = [3, 0, 3, 0, 0, 0, 0, 0];
        config.walk_duration_s = (4.0, 6.0);
        let data = synthetic_dataset(&config).unwrap();
        let d = &data.dataset;
        assert_eq!(
            d.train.len() + d.validation.len() + d.test.len(),
            data.contacts.len()
        );
        for split in Split::ALL {
            let set = d.split(split);
            assert_eq!(set.windows.shape()[1..], [160, 6]);
            for (&label, &walk) in set.labels.iter().zip(&set.groups) {
                let plan = &data.walks[walk as usize];
                assert_eq!(plan.split, split);
                assert_eq!(label, plan.terrain.index());
            }
        }
        // A window starts at touchdown: its first samples already carry load.
        let first = d.train.window(0);
        assert!(
            first[[20, 2]] > 30.0,
            "fz 50 ms after touchdown: {}",
            first[[20, 2]]
        );
    }
}
