//! Data sets on disk, in a format other tools read too, and the `--data` argument.
//!
//! A data set directory holds:
//!
//! - `manifest.json`: format version, the [`DatasetInfo`] (classes, channels, modalities, sample
//!   rate, window length), the training set's [`ChannelStats`], and per split its file and
//!   window count;
//! - `train.npz`, `validation.npz`, `test.npz`: numpy archives with `windows` (float32,
//!   `n x length x channels`, raw sensor units), `labels` (int64, class index) and `groups`
//!   (int64, the walk or run each window was cut from).
//!
//! In Python: `np.load("train.npz")["windows"]`.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::synthetic::{SyntheticConfig, synthetic_dataset};
use common::dataset::{ChannelStats, Dataset, DatasetInfo, Split, WindowSet};
use ndarray::{Array1, Array3};
use ndarray_npy::{NpzReader, NpzWriter};
use serde::{Deserialize, Serialize};

pub const MANIFEST: &str = "manifest.json";
const FORMAT_VERSION: u32 = 1;

/// Why a data set cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("--data {0:?}: expected a directory written by `terrain synth` or synthetic:SEED")]
    Spec(String),
    #[error(transparent)]
    Parameter(#[from] common::InvalidParameter),
}

pub(crate) fn file_error(path: &Path, reason: impl std::fmt::Display) -> DataError {
    DataError::File {
        path: path.to_owned(),
        reason: reason.to_string(),
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct SplitEntry {
    file: String,
    windows: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Manifest {
    format_version: u32,
    info: DatasetInfo,
    /// Computed on the training split; every consumer applies these.
    normalisation: ChannelStats,
    train: SplitEntry,
    validation: SplitEntry,
    test: SplitEntry,
}

/// A data set with its training statistics.
#[derive(Debug, Clone)]
pub struct LoadedDataset {
    pub dataset: Dataset,
    pub normalisation: ChannelStats,
}

impl LoadedDataset {
    pub fn from_dataset(dataset: Dataset) -> Self {
        let normalisation = ChannelStats::from_training(&dataset.train);
        Self {
            dataset,
            normalisation,
        }
    }
}

/// Reads `--data`: a directory written by [`write_dataset`], or `synthetic:SEED` to generate
/// the default synthetic campaign of that seed in memory.
pub fn load_dataset(spec: &str) -> Result<LoadedDataset, DataError> {
    if let Some(seed) = spec.strip_prefix("synthetic:") {
        let seed = seed
            .parse::<u64>()
            .map_err(|_| DataError::Spec(spec.to_owned()))?;
        let windows = synthetic_dataset(&SyntheticConfig::with_seed(seed))?;
        return Ok(LoadedDataset::from_dataset(windows.dataset));
    }
    let dir = Path::new(spec);
    if !dir.is_dir() {
        return Err(DataError::Spec(spec.to_owned()));
    }
    read_dataset(dir)
}

/// Writes a data set directory (see the module documentation).
#[expect(clippy::expect_used, reason = "a manifest of plain fields always serialises")]
pub fn write_dataset(data: &LoadedDataset, dir: &Path) -> Result<(), DataError> {
    std::fs::create_dir_all(dir).map_err(|e| file_error(dir, e))?;
    let entry = |split: Split| SplitEntry {
        file: format!("{}.npz", split.name()),
        windows: data.dataset.split(split).len(),
    };
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        info: data.dataset.info.clone(),
        normalisation: data.normalisation.clone(),
        train: entry(Split::Train),
        validation: entry(Split::Validation),
        test: entry(Split::Test),
    };
    for split in Split::ALL {
        let path = dir.join(format!("{}.npz", split.name()));
        let set = data.dataset.split(split);
        let file = File::create(&path).map_err(|e| file_error(&path, e))?;
        let mut npz = NpzWriter::new(file);
        let labels: Array1<i64> = set.labels.iter().map(|&l| i64::from(l)).collect();
        let groups: Array1<i64> = set.groups.iter().map(|&g| i64::from(g)).collect();
        npz.add_array("windows", &set.windows)
            .map_err(|e| file_error(&path, e))?;
        npz.add_array("labels", &labels)
            .map_err(|e| file_error(&path, e))?;
        npz.add_array("groups", &groups)
            .map_err(|e| file_error(&path, e))?;
        npz.finish().map_err(|e| file_error(&path, e))?;
    }
    // The manifest last: a directory without one was not written completely.
    let path = dir.join(MANIFEST);
    let json = serde_json::to_string_pretty(&manifest).expect("manifest serialises");
    std::fs::write(&path, json).map_err(|e| file_error(&path, e))
}

fn read_dataset(dir: &Path) -> Result<LoadedDataset, DataError> {
    let path = dir.join(MANIFEST);
    let text = common::input_file::read_to_string(&path).map_err(|e| {
        file_error(
            &path,
            format!("{e} (expected the manifest of a `terrain synth` directory)"),
        )
    })?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(|e| file_error(&path, e))?;
    if manifest.format_version != FORMAT_VERSION {
        return Err(file_error(
            &path,
            format!(
                "format version {} (this build reads {FORMAT_VERSION})",
                manifest.format_version
            ),
        ));
    }
    let info = &manifest.info;
    info.validate()
        .and_then(|()| manifest.normalisation.check(&info.channel_names))
        .map_err(|reason| file_error(&path, reason))?;
    let read = |entry: &SplitEntry| read_split(&dir.join(&entry.file), entry.windows, info);
    Ok(LoadedDataset {
        dataset: Dataset {
            info: info.clone(),
            train: read(&manifest.train)?,
            validation: read(&manifest.validation)?,
            test: read(&manifest.test)?,
        },
        normalisation: manifest.normalisation,
    })
}

fn read_split(path: &Path, expected_windows: usize, info: &DatasetInfo) -> Result<WindowSet, DataError> {
    let (length, channels) = (info.window_length, info.channel_count());
    check_array_headers(
        path,
        &[
            ("windows", &[expected_windows, length, channels], 4),
            ("labels", &[expected_windows], 8),
            ("groups", &[expected_windows], 8),
        ],
    )?;
    let file = common::input_file::open(path).map_err(|e| file_error(path, e))?;
    let mut npz =
        NpzReader::new(file).map_err(|e| file_error(path, format!("not a numpy .npz archive: {e}")))?;
    let windows: Array3<f32> = npz.by_name("windows").map_err(|e| {
        file_error(
            path,
            format!(
                "array `windows` (float32, n x {} x {}): {e}",
                info.window_length,
                info.channel_count()
            ),
        )
    })?;
    let labels: Array1<i64> = npz
        .by_name("labels")
        .map_err(|e| file_error(path, format!("array `labels` (int64): {e}")))?;
    let groups: Array1<i64> = npz
        .by_name("groups")
        .map_err(|e| file_error(path, format!("array `groups` (int64): {e}")))?;
    let shape = windows.shape();
    if shape != [expected_windows, info.window_length, info.channel_count()] {
        return Err(file_error(
            path,
            format!(
                "windows of shape {shape:?}, the manifest says [{expected_windows}, {}, {}]",
                info.window_length,
                info.channel_count()
            ),
        ));
    }
    if labels.len() != expected_windows || groups.len() != expected_windows {
        return Err(file_error(
            path,
            format!(
                "{} labels and {} groups for {expected_windows} windows",
                labels.len(),
                groups.len()
            ),
        ));
    }
    if let Some((i, l)) = labels
        .iter()
        .enumerate()
        .find(|(_, l)| !(0..info.class_count() as i64).contains(l))
    {
        return Err(file_error(
            path,
            format!(
                "label {l} of window {i} is not a class index in 0..{}",
                info.class_count()
            ),
        ));
    }
    if let Some((i, g)) = groups
        .iter()
        .enumerate()
        .find(|(_, g)| !(0..=i64::from(u32::MAX)).contains(g))
    {
        return Err(file_error(
            path,
            format!("group {g} of window {i} is not in 0..=4294967295"),
        ));
    }
    if let Some(i) = windows.iter().position(|v| !v.is_finite()) {
        let per_window = info.window_length * info.channel_count();
        return Err(file_error(
            path,
            format!("non-finite value in window {}", i / per_window),
        ));
    }
    Ok(WindowSet {
        windows,
        labels: labels.iter().map(|&l| l as u16).collect(),
        groups: groups.iter().map(|&g| g as u32).collect(),
    })
}

/// Checks each array's `.npy` header against the shape the manifest gives, and that the archive
/// holds its bytes, before the numpy reader sizes a buffer: it allocates whatever shape a header
/// declares. The archives are stored, not compressed (ndarray-npy is built without deflate),
/// so an array that fits its entry fits in the file.
fn check_array_headers(path: &Path, arrays: &[(&str, &[usize], u64)]) -> Result<(), DataError> {
    let file = common::input_file::open(path).map_err(|e| file_error(path, e))?;
    let file_bytes = file.metadata().map_err(|e| file_error(path, e))?.len();
    let mut zip =
        zip::ZipArchive::new(file).map_err(|e| file_error(path, format!("not a numpy .npz archive: {e}")))?;
    for &(name, shape, element_bytes) in arrays {
        let array_error = |reason: String| file_error(path, format!("array `{name}`: {reason}"));
        let mut entry = zip
            .by_name(&format!("{name}.npy"))
            .map_err(|e| array_error(e.to_string()))?;
        let entry_bytes = entry.compressed_size().max(entry.size());
        let header = ndarray_npy::npy::header::Header::from_reader(&mut entry)
            .map_err(|e| array_error(format!("not a numpy array header: {e}")))?;
        if header.shape != shape {
            return Err(array_error(format!(
                "shape {:?} in its header, the manifest says {shape:?}",
                header.shape
            )));
        }
        let data_bytes = shape
            .iter()
            .try_fold(element_bytes, |bytes, &n| bytes.checked_mul(n as u64));
        if data_bytes.is_none_or(|bytes| bytes > entry_bytes || entry_bytes > file_bytes) {
            return Err(array_error(format!(
                "shape {shape:?} needs more bytes than the archive holds ({entry_bytes} in its entry, {file_bytes} in the file)"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::dataset::Modality;

    fn tiny() -> LoadedDataset {
        let info = DatasetInfo {
            name: "tiny".into(),
            class_names: vec!["a".into(), "b".into()],
            channel_names: vec!["x".into(), "y".into()],
            modalities: vec![Modality::new("x", 0..1), Modality::new("y", 1..2)],
            sample_rate_hz: 100.0,
            window_length: 3,
            windowing: Default::default(),
        };
        let mut set = WindowSet::empty(3, 2);
        set.push(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 1, 7);
        set.push(&[0.5; 6], 0, 8);
        LoadedDataset::from_dataset(Dataset {
            info,
            train: set.clone(),
            validation: set.clone(),
            test: set,
        })
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("terrain-data-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn round_trips_through_npz() {
        let dir = scratch("roundtrip");
        let data = tiny();
        write_dataset(&data, &dir).unwrap();
        let back = load_dataset(dir.to_str().unwrap()).unwrap();
        assert_eq!(back.dataset, data.dataset);
        assert_eq!(back.normalisation, data.normalisation);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn broken_directories_name_the_file_and_the_expectation() {
        let dir = scratch("broken");
        write_dataset(&tiny(), &dir).unwrap();
        std::fs::write(dir.join("test.npz"), b"not a zip").unwrap();
        let err = load_dataset(dir.to_str().unwrap()).unwrap_err().to_string();
        assert!(
            err.contains("test.npz") && err.contains("not a numpy .npz archive"),
            "{err}"
        );

        std::fs::remove_file(dir.join(MANIFEST)).unwrap();
        let err = load_dataset(dir.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("manifest.json"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();

        let err = load_dataset("synthetic:x").unwrap_err().to_string();
        assert!(err.contains("synthetic:SEED"), "{err}");
    }

    /// An `.npy` entry whose header declares `shape` (float32) and which holds no data.
    fn npy_header_only(shape: &str) -> Vec<u8> {
        let mut dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + dict.len() + 1) % 64 != 0 {
            dict.push(' ');
        }
        dict.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        bytes.extend_from_slice(dict.as_bytes());
        bytes
    }

    #[test]
    fn an_array_header_that_declares_a_huge_shape_is_refused_before_any_allocation() {
        use std::io::Write;
        let dir = scratch("huge");
        write_dataset(&tiny(), &dir).unwrap();
        // test.npz with its windows replaced by a header of 10^12 windows (24 TB as float32)
        // and no data.
        let path = dir.join("test.npz");
        let mut old = zip::ZipArchive::new(File::open(&path).unwrap()).unwrap();
        let forged = dir.join("forged.npz");
        let mut out = zip::ZipWriter::new(File::create(&forged).unwrap());
        for name in ["labels.npy", "groups.npy"] {
            out.raw_copy_file(old.by_name(name).unwrap()).unwrap();
        }
        let stored =
            zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
        out.start_file("windows.npy", stored).unwrap();
        out.write_all(&npy_header_only("(1000000000000, 3, 2)")).unwrap();
        out.finish().unwrap();
        std::fs::rename(&forged, &path).unwrap();
        let err = load_dataset(dir.to_str().unwrap()).unwrap_err().to_string();
        assert!(
            err.contains("test.npz")
                && err.contains(
                    "array `windows`: shape [1000000000000, 3, 2] in its header, the manifest says [2, 3, 2]"
                ),
            "{err}"
        );
        // A manifest that agrees with the header does not help: the archive lacks the bytes.
        let manifest = dir.join(MANIFEST);
        let mut json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
        json["test"]["windows"] = 1_000_000_000_000u64.into();
        std::fs::write(&manifest, json.to_string()).unwrap();
        let err = load_dataset(dir.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("needs more bytes than the archive holds"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_manifest_that_cannot_describe_its_windows_is_refused_by_name() {
        let dir = scratch("manifest");
        write_dataset(&tiny(), &dir).unwrap();
        let manifest = dir.join(MANIFEST);
        let original: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
        let refused = |edit: &dyn Fn(&mut serde_json::Value)| {
            let mut json = original.clone();
            edit(&mut json);
            std::fs::write(&manifest, json.to_string()).unwrap();
            load_dataset(dir.to_str().unwrap()).unwrap_err().to_string()
        };
        // A modality past the channels (the publisher's perturbations indexed by it).
        let err = refused(&|j| j["info"]["modalities"][1]["channels"]["end"] = 5.into());
        assert!(
            err.contains("manifest.json") && err.contains("modality y covers channels 1..5, outside 0..2"),
            "{err}"
        );
        // A rate that would pace the replay at one reading per eternity.
        let err = refused(&|j| j["info"]["sample_rate_hz"] = 0.into());
        assert!(err.contains("sample rate 0 Hz"), "{err}");
        let err = refused(&|j| j["normalisation"]["std"][0] = 0.into());
        assert!(err.contains("normalisation of channel 0 (x)"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_manifest_that_disagrees_with_the_arrays_is_rejected() {
        let dir = scratch("disagree");
        write_dataset(&tiny(), &dir).unwrap();
        let path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replace("\"window_length\": 3", "\"window_length\": 4");
        std::fs::write(&path, text).unwrap();
        let err = load_dataset(dir.to_str().unwrap()).unwrap_err().to_string();
        assert!(
            err.contains("train.npz") && err.contains("shape [2, 3, 2]"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
