//! PUTany (ANYmal, eight terrains): a Python pickle of a dict with `train_ds`, `val_ds` and
//! `test_ds` (lists of `{'signal': float array (T, 6), 'label': int}`), `signal_stats` (the
//! per-channel mean and std every split is normalised with) and `classes_weights`.
//!
//! Windows are `signal[0:160]` as in the reference code (channels 0-2 force, 3-5 torque). The
//! pickle says nothing about which walk a window came from, so each window is its own unit and
//! its own recording.

use std::path::Path;

use super::pickle::{self, NdArray, Pickle, Value};
use crate::dataset_files::{DataError, LoadedDataset, file_error};
use crate::folds::PooledWindows;
use crate::synthetic::{self, Terrain};
use common::dataset::{ChannelStats, Dataset, DatasetInfo, Split, WindowSet, Windowing};

/// Samples per window: the reference code's `signal[0:160]`.
pub const WINDOW_LENGTH: usize = 160;
pub const SAMPLE_RATE_HZ: f64 = 400.0;
const SPLIT_KEYS: [(Split, &str); 3] = [
    (Split::Train, "train_ds"),
    (Split::Validation, "val_ds"),
    (Split::Test, "test_ds"),
];

/// The data set's description: the eight terrains in the order of the synthetic stream, which
/// follows the paper's list (the pickle stores only label indices).
pub fn info(path: &Path) -> DatasetInfo {
    DatasetInfo {
        name: format!("PUTany ({})", path.display()),
        class_names: Terrain::ALL.iter().map(|t| t.name().to_owned()).collect(),
        channel_names: synthetic::CHANNEL_NAMES.iter().map(|c| (*c).to_owned()).collect(),
        modalities: synthetic::modalities(),
        sample_rate_hz: SAMPLE_RATE_HZ,
        window_length: WINDOW_LENGTH,
        windowing: Windowing::Contact,
    }
}

/// Reads the pickle at `path` into its fixed train / validation / test split, normalised (by
/// every consumer) with the pickle's own `signal_stats`.
#[expect(clippy::expect_used, reason = "every split was read above")]
pub fn read_putany(path: &Path) -> Result<LoadedDataset, DataError> {
    let bytes = common::input_file::read(path).map_err(|e| file_error(path, e))?;
    let pickle =
        pickle::decode(&bytes).map_err(|e| file_error(path, format!("not a readable pickle: {e}")))?;
    let root = pickle.root;
    let key = |name: &str| {
        pickle.get(root, name).ok_or_else(|| {
            file_error(
                path,
                format!(
                    "no key `{name}` (expected train_ds, val_ds, test_ds, signal_stats; the pickle has: {})",
                    pickle.keys(root).join(", ")
                ),
            )
        })
    };
    let info = info(path);
    let mut splits = Vec::new();
    for (split, name) in SPLIT_KEYS {
        splits.push((split, read_split(&pickle, key(name)?, name, path, &info)?));
    }
    let normalisation = read_stats(&pickle, key("signal_stats")?)
        .map_err(|e| file_error(path, format!("signal_stats: {e}")))?;
    let mut take = |wanted: Split| {
        let at = splits
            .iter()
            .position(|(s, _)| *s == wanted)
            .expect("every split read");
        splits.swap_remove(at).1
    };
    Ok(LoadedDataset {
        dataset: Dataset {
            info,
            train: take(Split::Train),
            validation: take(Split::Validation),
            test: take(Split::Test),
        },
        normalisation,
    })
}

/// Every split of `data` pooled for cross-validation, each window its own unit.
#[expect(
    clippy::expect_used,
    reason = "windows of a standard-layout array are contiguous"
)]
pub fn pooled_windows(data: &LoadedDataset) -> PooledWindows {
    let mut windows = WindowSet::empty(WINDOW_LENGTH, synthetic::CHANNELS);
    for split in Split::ALL {
        let set = data.dataset.split(split);
        for i in 0..set.len() {
            let window = set.window(i);
            let index = windows.len() as u32;
            windows.push(
                window.as_slice().expect("contiguous windows"),
                set.labels[i],
                index,
            );
        }
    }
    PooledWindows {
        info: data.dataset.info.clone(),
        units: windows.groups.clone(),
        windows,
    }
}

fn read_split(
    pickle: &Pickle,
    list: Value,
    name: &str,
    path: &Path,
    info: &DatasetInfo,
) -> Result<WindowSet, DataError> {
    let error = |what: String| file_error(path, format!("{name}{what}"));
    let items = pickle
        .items(list)
        .ok_or_else(|| error(format!(": {}, expected a list of dicts", pickle.describe(list))))?;
    let channels = info.channel_count();
    let mut set = WindowSet::empty(WINDOW_LENGTH, channels);
    for (i, &item) in items.iter().enumerate() {
        let field = |key: &str| {
            pickle.get(item, key).ok_or_else(|| {
                error(format!(
                    "[{i}]: no key `{key}` (expected 'signal' and 'label'; it has: {})",
                    pickle.keys(item).join(", ")
                ))
            })
        };
        let signal = NdArray::from_value(pickle, field("signal")?)
            .map_err(|e| error(format!("[{i}]['signal']: {e}")))?;
        if signal.shape.len() != 2 || signal.shape[0] < WINDOW_LENGTH || signal.shape[1] != channels {
            return Err(error(format!(
                "[{i}]['signal']: shape {:?}, expected (T >= {WINDOW_LENGTH}, {channels})",
                signal.shape
            )));
        }
        let values: Vec<f32> = signal.data[..WINDOW_LENGTH * channels]
            .iter()
            .map(|&v| v as f32)
            .collect();
        if let Some(at) = values.iter().position(|v| !v.is_finite()) {
            return Err(error(format!(
                "[{i}]['signal']: {} at time step {}, channel {} (expected finite values)",
                values[at],
                at / channels,
                at % channels
            )));
        }
        let label_value = field("label")?;
        let label = match label_value {
            Value::Int(l) => Some(l),
            other => NdArray::from_value(pickle, other)
                .ok()
                .filter(|a| a.shape.is_empty() && a.data[0].fract() == 0.0)
                .map(|a| a.data[0] as i64),
        };
        let label = label
            .filter(|l| (0..info.class_count() as i64).contains(l))
            .ok_or_else(|| {
                error(format!(
                    "[{i}]['label']: {}, expected a class index in 0..{}",
                    pickle.describe(label_value),
                    info.class_count()
                ))
            })?;
        set.push(&values, label as u16, i as u32);
    }
    Ok(set)
}

/// `signal_stats` as `{'mean': array, 'std': array}`, `(mean, std)` or a `(2, 6)` array.
fn read_stats(pickle: &Pickle, value: Value) -> Result<ChannelStats, String> {
    let pair: (Vec<f64>, Vec<f64>) =
        if let (Some(mean), Some(std)) = (pickle.get(value, "mean"), pickle.get(value, "std")) {
            (
                NdArray::from_value(pickle, mean)?.data,
                NdArray::from_value(pickle, std)?.data,
            )
        } else if let Some([mean, std]) = pickle.items(value) {
            (
                NdArray::from_value(pickle, *mean)?.data,
                NdArray::from_value(pickle, *std)?.data,
            )
        } else {
            let array = NdArray::from_value(pickle, value)
                .map_err(|_| format!("{}, expected mean and std per channel", pickle.describe(value)))?;
            if array.shape != [2, synthetic::CHANNELS] {
                return Err(format!("an array of shape {:?}, expected (2, 6)", array.shape));
            }
            let (mean, std) = array.data.split_at(synthetic::CHANNELS);
            (mean.to_vec(), std.to_vec())
        };
    let (mean, std) = pair;
    // Checked in f32, the precision the models use (1e39 is finite in f64 only), by the same
    // rule as every model file's and manifest's statistics.
    let stats = ChannelStats {
        mean: mean.iter().map(|&v| v as f32).collect(),
        std: std.iter().map(|&v| v as f32).collect(),
    };
    let channel_names = synthetic::CHANNEL_NAMES.map(String::from);
    stats.check(&channel_names)?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/putany")
            .join(name)
    }

    /// The fixture's value at (split, window, time step, channel): see make_fixture.py.
    fn expected(split: usize, window: usize, t: usize, c: usize) -> f32 {
        (split * 100_000 + window * 1000 + t) as f32 + c as f32 / 8.0
    }

    #[test]
    fn reads_the_pickle_written_by_python_and_numpy() {
        for name in ["putany.pkl", "putany-protocol2.pkl", "putany-protocol5.pkl"] {
            let data = read_putany(&fixture(name)).unwrap();
            let d = &data.dataset;
            assert_eq!(
                (d.train.len(), d.validation.len(), d.test.len()),
                (6, 2, 3),
                "{name}"
            );
            assert_eq!(d.train.labels, [0, 1, 2, 3, 4, 5]);
            assert_eq!(d.validation.labels, [7, 6]);
            // numpy.int64 labels, and a column-major signal in the test split.
            assert_eq!(d.test.labels, [3, 4, 5]);
            for (split, set) in [(0, &d.train), (1, &d.validation), (2, &d.test)] {
                assert_eq!(set.window_length(), 160);
                for w in 0..set.len() {
                    for (t, c) in [(0, 0), (1, 5), (159, 3)] {
                        assert_eq!(
                            set.window(w)[[t, c]],
                            expected(split, w, t, c),
                            "{name} {split} {w} {t} {c}"
                        );
                    }
                }
            }
            assert_eq!(data.normalisation.mean, [1.0, 2.0, 3.0, 0.5, 0.25, 0.125]);
            assert_eq!(data.normalisation.std, [10.0, 20.0, 30.0, 1.0, 2.0, 4.0]);
            assert_eq!(d.info.class_names[7], "pvc");
        }
        let pooled = pooled_windows(&read_putany(&fixture("putany.pkl")).unwrap());
        assert_eq!(pooled.windows.len(), 11);
        assert_eq!(pooled.units, (0..11).collect::<Vec<u32>>());
        assert_eq!(pooled.windows.window(10)[[2, 1]], expected(2, 2, 2, 1));
    }

    #[test]
    fn other_keys_and_shapes_are_named() {
        let message = |name: &str| read_putany(&fixture(name)).unwrap_err().to_string();
        let m = message("putany-other-keys.pkl");
        assert!(
            m.contains("putany-other-keys.pkl")
                && m.contains("no key `train_ds`")
                && m.contains("the pickle has: train, test"),
            "{m}"
        );
        let m = message("putany-short-signal.pkl");
        assert!(
            m.contains("test_ds[2]['signal']: shape [100, 6], expected (T >= 160, 6)"),
            "{m}"
        );
        let m = message("putany-five-channels.pkl");
        assert!(m.contains("train_ds[4]['signal']: shape [170, 5]"), "{m}");
        let truncated = std::env::temp_dir().join(format!("putany-truncated-{}.pkl", std::process::id()));
        let bytes = std::fs::read(fixture("putany.pkl")).unwrap();
        std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
        let m = read_putany(&truncated).unwrap_err().to_string();
        assert!(m.contains("not a readable pickle: truncated"), "{m}");
        std::fs::remove_file(&truncated).unwrap();
    }
}
