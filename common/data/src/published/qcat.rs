//! QCAT (DyRET, six terrains, 100 Hz): per terrain and speed, `{terrain}_{speed}_legSensors_imu.csv`
//! (14 columns: 4-13 angular velocity xyz, linear acceleration xyz, orientation quaternion xyzw)
//! and `..._raw.csv` (16 columns: 4-15 the 12 foot forces), each with a header row, column 3 the
//! trial number (columns counted from 0).
//!
//! Each trial is cut into 8 equal steps (length: the trial's shorter file / 8, rounded down),
//! each zero-padded to 662 samples; channels are the 12 forces, then the 10 IMU values. Unlike
//! the authors' loader, every speed (1-6) is read once, the channels of each modality are the
//! ones named, and normalisation is left to the training folds' statistics.

use std::collections::BTreeMap;
use std::path::Path;

use super::csv_columns::{Column, read_numeric_columns};
use crate::dataset_files::{DataError, file_error};
use crate::folds::PooledWindows;
use common::dataset::{DatasetInfo, Modality, WindowSet, Windowing};

pub const TERRAINS: usize = 6;
pub const SPEEDS: std::ops::RangeInclusive<u32> = 1..=6;
pub const STEPS_PER_TRIAL: usize = 8;
/// Samples per step after padding: the longest step of the published data.
pub const WINDOW_LENGTH: usize = 662;
pub const SAMPLE_RATE_HZ: f64 = 100.0;
const TRIAL_COLUMN: usize = 3;
/// The force columns of a `raw` file.
pub const FORCE_COLUMNS: std::ops::Range<usize> = 4..16;
/// The IMU columns of an `imu` file.
pub const IMU_COLUMNS: std::ops::Range<usize> = 4..14;
pub const CHANNELS: usize = 22;

pub fn info(dir: &Path) -> DatasetInfo {
    let mut channel_names = Vec::new();
    for foot in ["fl", "fr", "rl", "rr"] {
        for axis in ["x", "y", "z"] {
            channel_names.push(format!("force_{foot}_{axis}"));
        }
    }
    for name in ["wx", "wy", "wz", "ax", "ay", "az", "qx", "qy", "qz", "qw"] {
        channel_names.push(name.to_owned());
    }
    DatasetInfo {
        name: format!("QCAT ({})", dir.display()),
        // The files name terrains by number only.
        class_names: (0..TERRAINS).map(|t| format!("terrain_{t}")).collect(),
        channel_names,
        modalities: vec![Modality::new("forces", 0..12), Modality::new("imu", 12..22)],
        sample_rate_hz: SAMPLE_RATE_HZ,
        window_length: WINDOW_LENGTH,
        windowing: Windowing::Contact,
    }
}

/// Reads every terrain and speed of `dir`: each step one window (its own unit), each trial a
/// recording. Refuses a missing file of any terrain and speed, a trial that is in one file but
/// not the other, a trial too short for 8 steps and a step longer than 662 samples.
pub fn read_qcat(dir: &Path) -> Result<PooledWindows, DataError> {
    let info = info(dir);
    let mut windows = WindowSet::empty(WINDOW_LENGTH, CHANNELS);
    let mut recording = 0u32;
    for terrain in 0..TERRAINS as u16 {
        for speed in SPEEDS {
            for trial in read_terrain_speed(dir, terrain, speed)? {
                let step = trial.step_length();
                if step == 0 || step > WINDOW_LENGTH {
                    return Err(file_error(
                        &file_path(dir, terrain, speed, "raw"),
                        format!(
                            "trial {}: {} rows, {step} per step (expected 8 steps of 1..={WINDOW_LENGTH} samples)",
                            trial.trial,
                            trial.len()
                        ),
                    ));
                }
                for s in 0..STEPS_PER_TRIAL {
                    let mut values = vec![0f32; WINDOW_LENGTH * CHANNELS];
                    let rows = s * step * CHANNELS..(s + 1) * step * CHANNELS;
                    values[..step * CHANNELS].copy_from_slice(&trial.rows[rows]);
                    windows.push(&values, terrain, recording);
                }
                recording += 1;
            }
        }
    }
    Ok(PooledWindows {
        info,
        units: (0..windows.len() as u32).collect(),
        windows,
    })
}

/// One trial as the robot recorded it: every row of the 22 channels (the 12 forces, then the
/// 10 IMU values), as many rows as the shorter of its two files has.
#[derive(Debug, Clone, PartialEq)]
pub struct QcatTrial {
    pub terrain: u16,
    pub speed: u32,
    /// The trial number of the files' column 3.
    pub trial: i64,
    /// Row-major, [`CHANNELS`] values a row.
    pub rows: Vec<f32>,
}

impl QcatTrial {
    /// `TERRAIN_SPEED/TRIAL`, as `publisher --runs` names it (`2_3/1`).
    pub fn name(&self) -> String {
        format!("{}_{}/{}", self.terrain, self.speed, self.trial)
    }

    pub fn len(&self) -> usize {
        self.rows.len() / CHANNELS
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Row `i`'s 22 values.
    pub fn sample(&self, i: usize) -> &[f32] {
        &self.rows[i * CHANNELS..(i + 1) * CHANNELS]
    }

    /// Rows per step of the published cut: the trial in 8 equal steps, the rest dropped.
    pub fn step_length(&self) -> usize {
        self.len() / STEPS_PER_TRIAL
    }
}

/// `{terrain}_{speed}_legSensors_{kind}.csv` in `dir`.
fn file_path(dir: &Path, terrain: u16, speed: u32, kind: &str) -> std::path::PathBuf {
    dir.join(format!("{terrain}_{speed}_legSensors_{kind}.csv"))
}

/// Every trial of one terrain and speed, in trial order, its forces and IMU rows side by side.
/// Refuses a missing file and a trial that is in one file but not the other.
pub fn read_terrain_speed(dir: &Path, terrain: u16, speed: u32) -> Result<Vec<QcatTrial>, DataError> {
    let path = |kind: &str| file_path(dir, terrain, speed, kind);
    let raw = read_trials(&path("raw"), FORCE_COLUMNS)?;
    let imu = read_trials(&path("imu"), IMU_COLUMNS)?;
    if raw.keys().ne(imu.keys()) {
        return Err(file_error(
            &path("imu"),
            format!(
                "trials {:?}, but {} has trials {:?} (expected the same trials in both)",
                imu.keys().collect::<Vec<_>>(),
                path("raw").display(),
                raw.keys().collect::<Vec<_>>()
            ),
        ));
    }
    let forces_per_row = FORCE_COLUMNS.len();
    let imu_per_row = IMU_COLUMNS.len();
    Ok(raw
        .into_iter()
        .map(|(trial, forces)| {
            let imu_rows = &imu[&trial];
            let len = (forces.len() / forces_per_row).min(imu_rows.len() / imu_per_row);
            let mut rows = Vec::with_capacity(len * CHANNELS);
            for r in 0..len {
                rows.extend_from_slice(&forces[r * forces_per_row..(r + 1) * forces_per_row]);
                rows.extend_from_slice(&imu_rows[r * imu_per_row..(r + 1) * imu_per_row]);
            }
            QcatTrial {
                terrain,
                speed,
                trial,
                rows,
            }
        })
        .collect())
}

/// The `columns` of every row of `path` (one QCAT file: [`FORCE_COLUMNS`] of a `raw` file,
/// [`IMU_COLUMNS`] of an `imu` one), by trial (row-major per trial, in file order).
pub fn read_trials(
    path: &Path,
    columns: std::ops::Range<usize>,
) -> Result<BTreeMap<i64, Vec<f32>>, DataError> {
    if !path.is_file() {
        return Err(file_error(
            path,
            "missing (a QCAT directory holds {terrain 0-5}_{speed 1-6}_legSensors_{imu,raw}.csv)",
        ));
    }
    let wanted: Vec<Column<'_>> = std::iter::once(Column::At(TRIAL_COLUMN))
        .chain(columns.clone().map(Column::At))
        .collect();
    let table = read_numeric_columns(path, &wanted)?;
    if table.header.len() != columns.end {
        return Err(file_error(
            path,
            format!("{} columns, expected {}", table.header.len(), columns.end),
        ));
    }
    let mut trials: BTreeMap<i64, Vec<f32>> = BTreeMap::new();
    for (row, &trial) in table.values[0].iter().enumerate() {
        if trial.fract() != 0.0 {
            return Err(file_error(
                path,
                format!("line {}: trial number {trial} (expected a whole number)", row + 2),
            ));
        }
        let out = trials.entry(trial as i64).or_default();
        out.extend(table.values[1..].iter().map(|c| c[row] as f32));
    }
    Ok(trials)
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/qcat")
    }

    /// The fixture's value: see make_fixture.py (terrain, speed, trial, row, column).
    fn expected(terrain: usize, speed: usize, trial: usize, row: usize, column: usize) -> f32 {
        (terrain * 10_000 + speed * 1000 + trial * 100 + row) as f32 + column as f32 / 32.0
    }

    #[test]
    fn trials_are_cut_into_eight_padded_steps_of_forces_then_imu() {
        let pooled = read_qcat(&fixture()).unwrap();
        // 6 terrains x 6 speeds x 2 trials x 8 steps.
        assert_eq!(pooled.windows.len(), 6 * 6 * 2 * 8);
        assert_eq!(pooled.windows.window_length(), 662);
        assert_eq!(pooled.windows.channel_count(), 22);
        // Terrain 2, speed 3, trial 1 (recording 2 * 12 + 2 * 2 + 1 = 29): 42 raw rows and 43
        // IMU rows, so 5 rows per step; step 2 starts at row 10.
        let index = 29 * 8 + 2;
        let window = pooled.windows.window(index);
        assert_eq!(pooled.windows.labels[index], 2);
        assert_eq!(pooled.windows.groups[index], 29);
        assert_eq!(window[[0, 0]], expected(2, 3, 1, 10, 4));
        assert_eq!(window[[4, 11]], expected(2, 3, 1, 14, 15));
        assert_eq!(window[[4, 12]], expected(2, 3, 1, 14, 4));
        assert_eq!(window[[4, 21]], expected(2, 3, 1, 14, 13));
        assert!(window.slice(ndarray::s![5.., ..]).iter().all(|&v| v == 0.0));
        assert_eq!(pooled.info.modalities[1].channels, 12..22);
    }

    #[test]
    fn missing_files_and_mismatched_trials_are_named() {
        let dir = std::env::temp_dir().join(format!("qcat-bad-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for entry in std::fs::read_dir(fixture()).unwrap() {
            let path = entry.unwrap().path();
            std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
        }
        std::fs::remove_file(dir.join("5_6_legSensors_imu.csv")).unwrap();
        let m = read_qcat(&dir).unwrap_err().to_string();
        assert!(m.contains("5_6_legSensors_imu.csv: missing"), "{m}");

        let raw = dir.join("0_1_legSensors_raw.csv");
        let text = std::fs::read_to_string(&raw).unwrap();
        let cut: Vec<&str> = text.lines().collect();
        std::fs::write(&raw, format!("{}\n{}\n", cut[..10].join("\n"), &cut[10][..12])).unwrap();
        let m = read_qcat(&dir).unwrap_err().to_string();
        assert!(
            m.contains("0_1_legSensors_raw.csv: line 11:") && m.contains("the header has 16"),
            "{m}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
