//! A fingerprint of the windows a model was fitted to, kept in its training record: a data set's
//! name alone does not say which windows it gave (`synthetic:0` changes whenever the generator
//! does), so `terrain paper --reuse` takes a file only when both agree.

use common::dataset::WindowSet;
use sha2::{Digest, Sha256};
use terrain_data::dataset_files::LoadedDataset;

/// SHA-256, in hex, of the class names and of the training and validation windows (every value
/// as little-endian f32) and labels: what fitting and model selection saw.
pub fn data_digest(data: &LoadedDataset) -> String {
    let mut hash = Sha256::new();
    for name in &data.dataset.info.class_names {
        hash.update(name.as_bytes());
        hash.update([0]);
    }
    let mut add = |set: &WindowSet| {
        hash.update((set.len() as u64).to_le_bytes());
        for v in &set.windows {
            hash.update(v.to_le_bytes());
        }
        for l in &set.labels {
            hash.update(l.to_le_bytes());
        }
    };
    add(&data.dataset.train);
    add(&data.dataset.validation);
    hash.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::dataset::{Dataset, DatasetInfo, Modality, Windowing};
    use ndarray::Array3;

    fn data(first: f32) -> LoadedDataset {
        let set = |v: f32| WindowSet {
            windows: Array3::from_elem((2, 3, 1), v),
            labels: vec![0, 1],
            groups: vec![0, 1],
        };
        LoadedDataset::from_dataset(Dataset {
            info: DatasetInfo {
                name: "t".into(),
                class_names: vec!["a".into(), "b".into()],
                channel_names: vec!["x".into()],
                modalities: vec![Modality::new("x", 0..1)],
                sample_rate_hz: 100.0,
                window_length: 3,
                windowing: Windowing::Contact,
            },
            train: set(first),
            validation: set(2.0),
            test: set(3.0),
        })
    }

    #[test]
    fn the_digest_follows_the_training_windows_not_the_test_split() {
        assert_eq!(data_digest(&data(1.0)), data_digest(&data(1.0)));
        assert_ne!(data_digest(&data(1.0)), data_digest(&data(1.5)));
        let mut other_test = data(1.0);
        other_test.dataset.test.windows.fill(9.0);
        assert_eq!(data_digest(&other_test), data_digest(&data(1.0)));
    }
}
