//! BorealTC (Husky A200, five terrains): one folder per class, and per run `imu_XX.csv`
//! (`time,wx,wy,wz,ax,ay,az`, 100 Hz in the published set) and `pro_XX.csv`
//! (`time,curL,curR,velL,velR`, about 6.5 Hz).
//!
//! The IMU rate is read off the timestamps (the median interval of each run), so a recording in
//! the same layout at another rate reads as well; every run of a directory must have the same
//! rate, and the protocol's seconds become samples at that rate.
//!
//! A run becomes one 10-channel stream on the IMU's timestamps, the wheel service data held at
//! its last value (its first value before its first reading). The published protocol cuts
//! every run into 5 s partitions, drawn into stratified folds, and each partition into 1.7 s
//! windows every 0.1 s ([`BorealTcProtocol`]).

use std::path::{Path, PathBuf};

use super::csv_columns::{Column, check_increasing, read_numeric_columns};
use crate::dataset_files::{DataError, file_error};
use crate::folds::{PooledWindows, balanced_folds};
use common::dataset::{DatasetInfo, Modality, WindowSet, Windowing};

const IMU_COLUMNS: [&str; 6] = ["wx", "wy", "wz", "ax", "ay", "az"];
const WHEEL_COLUMNS: [&str; 4] = ["curL", "curR", "velL", "velR"];
pub const CHANNELS: usize = IMU_COLUMNS.len() + WHEEL_COLUMNS.len();
/// Consecutive IMU readings further apart than this many periods are a gap in the recording.
const MAX_GAP_PERIODS: f64 = 1.5;
/// Runs whose rates differ by more than this share are not one data set.
const RATE_TOLERANCE: f64 = 0.02;
/// The published data set: its class folders and IMU rate (the published figures belong to it
/// and to nothing else in this layout).
pub const PUBLISHED_CLASSES: [&str; 5] = ["ASPHALT", "FLOORING", "ICE", "SANDY_LOAM", "SNOW"];
pub const PUBLISHED_RATE_HZ: f64 = 100.0;

/// The four modalities of a run's ten channels.
pub fn modalities() -> Vec<Modality> {
    vec![
        Modality::new("gyroscope", 0..3),
        Modality::new("accelerometer", 3..6),
        Modality::new("motor_current", 6..8),
        Modality::new("wheel_velocity", 8..10),
    ]
}

/// One run: a 10-channel stream at the data set's rate.
#[derive(Debug, Clone, PartialEq)]
pub struct BorealRun {
    pub class: u16,
    /// `CLASS/XX`, for messages and reports.
    pub name: String,
    /// Row-major `len x CHANNELS`: wx, wy, wz (rad/s), ax, ay, az (m/s^2), curL, curR (A),
    /// velL, velR (m/s).
    pub samples: Vec<f32>,
}

impl BorealRun {
    pub fn len(&self) -> usize {
        self.samples.len() / CHANNELS
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    pub fn sample(&self, index: usize) -> &[f32] {
        &self.samples[index * CHANNELS..(index + 1) * CHANNELS]
    }
}

/// Every run of a BorealTC directory.
#[derive(Debug, Clone, PartialEq)]
pub struct BorealTc {
    pub dir: PathBuf,
    /// Folder names, in sorted order: the class indices.
    pub class_names: Vec<String>,
    /// The IMU rate every run has, from the timestamps.
    pub sample_rate_hz: f64,
    /// By class, then run number.
    pub runs: Vec<BorealRun>,
}

/// How runs are cut into windows and what folds are drawn over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BorealTcProtocol {
    pub partition_s: f64,
    pub window_s: f64,
    pub stride_s: f64,
}

impl Default for BorealTcProtocol {
    /// The published protocol: 5 s partitions, 1.7 s windows, 0.1 s stride.
    fn default() -> Self {
        Self {
            partition_s: 5.0,
            window_s: 1.7,
            stride_s: 0.1,
        }
    }
}

/// The protocol's lengths in samples at one rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProtocolSamples {
    pub window: usize,
    /// At least 1.
    pub hop: usize,
    pub partition: usize,
}

impl ProtocolSamples {
    /// Windows in one partition (0 when a window is longer than a partition).
    pub fn windows_per_partition(&self) -> usize {
        if self.window > self.partition {
            0
        } else {
            (self.partition - self.window) / self.hop + 1
        }
    }
}

impl BorealTcProtocol {
    /// The protocol's seconds in samples at `rate_hz`, rounded.
    pub fn at(&self, rate_hz: f64) -> ProtocolSamples {
        let samples = |seconds: f64| (seconds * rate_hz).round() as usize;
        // At least one sample each, and a partition that holds a window, whatever the rate:
        // the windows of a partition are counted by division.
        let window = samples(self.window_s).max(1);
        ProtocolSamples {
            window,
            hop: samples(self.stride_s).max(1),
            partition: samples(self.partition_s).max(window),
        }
    }
}

impl BorealTc {
    /// Reads every class folder of `dir` (a folder per class, holding `imu_XX.csv` and
    /// `pro_XX.csv` pairs). Refuses a class folder without runs, an IMU file without its wheel
    /// file (or the reverse), and any file that `read_run` refuses.
    pub fn read(dir: &Path) -> Result<Self, DataError> {
        let entries = std::fs::read_dir(dir).map_err(|e| {
            file_error(
                dir,
                format!("{e} (expected a BorealTC directory with a folder per class)"),
            )
        })?;
        let mut class_dirs: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect();
        class_dirs.sort();
        if class_dirs.len() < 2 {
            return Err(file_error(
                dir,
                format!(
                    "{} class folders, expected at least 2 (ASPHALT, FLOORING, ...)",
                    class_dirs.len()
                ),
            ));
        }
        let mut class_names = Vec::new();
        let mut runs = Vec::new();
        // The first run's rate and file, which every other run must match.
        let mut rate: Option<(f64, PathBuf)> = None;
        for (class, class_dir) in class_dirs.iter().enumerate() {
            let class_name = class_dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let mut numbers = Vec::new();
            for entry in std::fs::read_dir(class_dir).map_err(|e| file_error(class_dir, e))? {
                let name = entry.map_err(|e| file_error(class_dir, e))?.file_name();
                let name = name.to_string_lossy();
                if let Some(number) = name.strip_prefix("imu_").and_then(|n| n.strip_suffix(".csv")) {
                    numbers.push(number.to_owned());
                } else if let Some(number) = name.strip_prefix("pro_").and_then(|n| n.strip_suffix(".csv"))
                    && !class_dir.join(format!("imu_{number}.csv")).is_file()
                {
                    return Err(file_error(
                        &class_dir.join(&*name),
                        format!("no imu_{number}.csv beside it (every run has both files)"),
                    ));
                }
            }
            if numbers.is_empty() {
                return Err(file_error(
                    class_dir,
                    "a class folder with no runs (no imu_XX.csv)",
                ));
            }
            // In numeric order, whether runs count from 0 or 1 and with or without leading
            // zeros (`imu_2` before `imu_10`); names that are not numbers after them.
            numbers.sort_by_key(|n| (n.parse::<u64>().map_or(u64::MAX, |v| v), n.clone()));
            for number in numbers {
                let (run, run_rate) = read_run(class_dir, &number, class as u16, &class_name)?;
                let imu_path = class_dir.join(format!("imu_{number}.csv"));
                match &rate {
                    None => rate = Some((run_rate, imu_path)),
                    Some((first, first_path)) if (run_rate / first - 1.0).abs() > RATE_TOLERANCE => {
                        return Err(file_error(
                            &imu_path,
                            format!(
                                "readings at {run_rate:.2} Hz, while {} has {first:.2} Hz (every run of a \
                                 data set must have one rate)",
                                first_path.display()
                            ),
                        ));
                    }
                    Some(_) => {}
                }
                runs.push(run);
            }
            class_names.push(class_name);
        }
        Ok(Self {
            dir: dir.to_owned(),
            class_names,
            sample_rate_hz: rate.map_or(PUBLISHED_RATE_HZ, |(r, _)| r),
            runs,
        })
    }

    /// Whether this is the published data set (its five class folders at its 100 Hz), whose
    /// published figures may be printed beside ours; a recording in the same layout is not.
    pub fn is_published_set(&self) -> bool {
        self.class_names == PUBLISHED_CLASSES
            && (self.sample_rate_hz / PUBLISHED_RATE_HZ - 1.0).abs() <= RATE_TOLERANCE
    }

    /// What windows of this data set are, under `protocol`.
    pub fn info(&self, protocol: &BorealTcProtocol) -> DatasetInfo {
        let channel_names = IMU_COLUMNS
            .iter()
            .chain(&WHEEL_COLUMNS)
            .map(|c| (*c).to_owned())
            .collect();
        DatasetInfo {
            name: format!("BorealTC ({})", self.dir.display()),
            class_names: self.class_names.iter().map(|c| c.to_lowercase()).collect(),
            channel_names,
            modalities: modalities(),
            sample_rate_hz: self.sample_rate_hz,
            window_length: protocol.at(self.sample_rate_hz).window,
            windowing: Windowing::Sliding {
                hop: protocol.at(self.sample_rate_hz).hop,
            },
        }
    }

    /// The fold of each run under the recording-disjoint protocol of `terrain cv` (the same
    /// assignment as [`PooledWindows::assign_folds`] with [`crate::folds::FoldUnit::Recording`]);
    /// `None` for a run shorter than one partition, which has no windows.
    pub fn recording_folds(&self, protocol: &BorealTcProtocol, folds: usize) -> Vec<Option<usize>> {
        let samples = protocol.at(self.sample_rate_hz);
        let with_windows: Vec<usize> = (0..self.runs.len())
            .filter(|&r| self.runs[r].len() >= samples.partition)
            .collect();
        let labels: Vec<u16> = with_windows.iter().map(|&r| self.runs[r].class).collect();
        let sizes: Vec<usize> = with_windows
            .iter()
            .map(|&r| self.runs[r].len() / samples.partition * samples.windows_per_partition())
            .collect();
        let mut fold_of_run = vec![None; self.runs.len()];
        for (&run, fold) in with_windows.iter().zip(balanced_folds(&labels, &sizes, folds)) {
            fold_of_run[run] = Some(fold);
        }
        fold_of_run
    }

    /// Every window of the published protocol: each run cut into whole partitions (the
    /// remainder shorter than a partition is not used), each partition into windows; a
    /// window's group is its run's index in `runs`, its unit its partition.
    pub fn pooled_windows(&self, protocol: &BorealTcProtocol) -> PooledWindows {
        let info = self.info(protocol);
        let samples = protocol.at(self.sample_rate_hz);
        let (length, hop, partition) = (samples.window, samples.hop, samples.partition);
        let mut windows = WindowSet::empty(length, CHANNELS);
        let mut units = Vec::new();
        let mut next_partition = 0u32;
        for (index, run) in self.runs.iter().enumerate() {
            for p in 0..run.len() / partition {
                for w in 0..samples.windows_per_partition() {
                    let start = p * partition + w * hop;
                    let values = &run.samples[start * CHANNELS..(start + length) * CHANNELS];
                    windows.push(values, run.class, index as u32);
                    units.push(next_partition);
                }
                next_partition += 1;
            }
        }
        PooledWindows { info, windows, units }
    }
}

/// Reads run `number` of the class folder `dir`: the IMU file on its own timestamps, the wheel
/// file held onto them; and the IMU rate, one over the median interval between readings.
pub fn read_run(
    dir: &Path,
    number: &str,
    class: u16,
    class_name: &str,
) -> Result<(BorealRun, f64), DataError> {
    let imu_path = dir.join(format!("imu_{number}.csv"));
    let wheel_path = dir.join(format!("pro_{number}.csv"));
    if !wheel_path.is_file() {
        return Err(file_error(
            &wheel_path,
            format!("missing: the wheel file of {}", imu_path.display()),
        ));
    }
    let columns = |names: &[&'static str]| {
        std::iter::once(Column::Named("time"))
            .chain(names.iter().map(|n| Column::Named(n)))
            .collect::<Vec<_>>()
    };
    let imu = read_numeric_columns(&imu_path, &columns(&IMU_COLUMNS))?;
    let wheel = read_numeric_columns(&wheel_path, &columns(&WHEEL_COLUMNS))?;
    let (imu_time, wheel_time) = (&imu.values[0], &wheel.values[0]);
    check_increasing(&imu_path, "time", imu_time)?;
    check_increasing(&wheel_path, "time", wheel_time)?;
    if imu_time.len() < 2 {
        return Err(file_error(
            &imu_path,
            format!(
                "{} reading(s): at least 2 are needed to know the rate",
                imu_time.len()
            ),
        ));
    }
    let mut intervals: Vec<f64> = imu_time.windows(2).map(|pair| pair[1] - pair[0]).collect();
    intervals.sort_by(f64::total_cmp);
    let period = intervals[intervals.len() / 2];
    if let Some(i) = imu_time
        .windows(2)
        .position(|pair| pair[1] - pair[0] > MAX_GAP_PERIODS * period)
    {
        return Err(file_error(
            &imu_path,
            format!(
                "line {}: {:.3} s after the previous reading (expected readings every {period:.4} s, \
                 the run's median interval)",
                i + 3,
                imu_time[i + 1] - imu_time[i]
            ),
        ));
    }
    // To a thousandth of a hertz: the timestamps' decimal steps (0.02 s) are not exact in
    // binary, and a rate of 49.99999999999996 Hz would print as such.
    let rate_hz = (1000.0 / period).round() / 1000.0;
    common::dataset::check_sample_rate(rate_hz).map_err(|why| {
        file_error(
            &imu_path,
            format!("column time: readings every {period} s at the median, a {why}"),
        )
    })?;
    let mut samples = Vec::with_capacity(imu_time.len() * CHANNELS);
    let mut held = 0;
    for (row, &t) in imu_time.iter().enumerate() {
        while held + 1 < wheel_time.len() && wheel_time[held + 1] <= t {
            held += 1;
        }
        samples.extend(imu.values[1..].iter().map(|c| c[row] as f32));
        samples.extend(wheel.values[1..].iter().map(|c| c[held] as f32));
    }
    Ok((
        BorealRun {
            class,
            name: format!("{class_name}/{number}"),
            samples,
        },
        rate_hz,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("borealtc-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// Two classes, one run each: `n` IMU readings at 100 Hz and wheel readings every 0.15 s.
    fn write_runs(dir: &Path, n: usize) {
        write_runs_at(dir, n, ["ICE", "SNOW"], [0.01, 0.01]);
    }

    /// Classes `classes`, one run each: `n` IMU readings every `periods[c]` s.
    fn write_runs_at(dir: &Path, n: usize, classes: [&str; 2], periods: [f64; 2]) {
        for (class, period) in classes.into_iter().zip(periods) {
            std::fs::create_dir_all(dir.join(class)).unwrap();
            let mut imu = String::from("time,wx,wy,wz,ax,ay,az\n");
            for i in 0..n {
                imu.push_str(&format!("{},{i},0,0,0,0,9.81\n", i as f64 * period));
            }
            std::fs::write(dir.join(class).join("imu_00.csv"), imu).unwrap();
            let mut wheel = String::from("time,curL,curR,velL,velR\n");
            for j in 0..=(n / 15) {
                wheel.push_str(&format!("{},{j},-{j},0.5,0.5\n", j as f64 * 0.15));
            }
            std::fs::write(dir.join(class).join("pro_00.csv"), wheel).unwrap();
        }
    }

    #[test]
    fn wheel_data_is_held_at_its_last_value_on_the_imu_timestamps() {
        let dir = scratch("hold");
        write_runs(&dir, 40);
        let data = BorealTc::read(&dir).unwrap();
        assert_eq!(data.class_names, ["ICE", "SNOW"]);
        let run = &data.runs[1];
        assert_eq!((run.name.as_str(), run.class, run.len()), ("SNOW/00", 1, 40));
        // IMU time 0.14 still holds the wheel reading of 0.0; 0.15 takes the one of 0.15.
        assert_eq!(
            run.sample(14),
            [14.0, 0.0, 0.0, 0.0, 0.0, 9.81, 0.0, -0.0, 0.5, 0.5]
        );
        assert_eq!(run.sample(15)[6..8], [1.0, -1.0]);
        assert_eq!(run.sample(39)[6], 2.0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_published_protocol_cuts_partitions_then_windows() {
        let dir = scratch("protocol");
        write_runs(&dir, 1100);
        let data = BorealTc::read(&dir).unwrap();
        let pooled = data.pooled_windows(&BorealTcProtocol::default());
        // Two whole 5 s partitions per run (the last 1 s unused), 34 windows in each.
        assert_eq!(pooled.windows.len(), 2 * 2 * 34);
        assert_eq!(pooled.windows.window_length(), 170);
        assert_eq!(pooled.units[..35], [[0; 34].as_slice(), &[1]].concat());
        assert_eq!(*pooled.units.last().unwrap(), 3);
        // Window 1 of partition 1 starts at sample 510: wx holds the sample index.
        assert_eq!(pooled.windows.window(35)[[0, 0]], 510.0);
        assert_eq!(pooled.windows.groups[68], 1);
        assert_eq!(pooled.info.windowing, Windowing::Sliding { hop: 10 });
        assert_eq!(pooled.info.class_names, ["ice", "snow"]);
        let by_windows = pooled
            .assign_folds(crate::folds::FoldUnit::Recording, 3, 0)
            .unwrap();
        let by_runs = data.recording_folds(&BorealTcProtocol::default(), 3);
        assert_eq!(by_runs, [Some(by_windows[0]), Some(by_windows[68])]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_rate_comes_from_the_timestamps_and_must_be_one_for_all_runs() {
        let dir = scratch("rate");
        // 50 Hz: 1.7 s windows are 85 samples, 5 s partitions 250, the 0.1 s hop 5.
        write_runs_at(&dir, 600, ["ICE", "SNOW"], [0.02, 0.02]);
        let data = BorealTc::read(&dir).unwrap();
        assert!(
            (data.sample_rate_hz - 50.0).abs() < 1e-9,
            "{}",
            data.sample_rate_hz
        );
        let pooled = data.pooled_windows(&BorealTcProtocol::default());
        assert_eq!(pooled.windows.window_length(), 85);
        assert_eq!(pooled.info.windowing, Windowing::Sliding { hop: 5 });
        assert_eq!(pooled.info.sample_rate_hz, 50.0);
        // Two 250-sample partitions per run, (250 - 85) / 5 + 1 = 34 windows each.
        assert_eq!(pooled.windows.len(), 2 * 2 * 34);
        assert!(!data.is_published_set(), "two classes are not the published five");
        std::fs::remove_dir_all(&dir).unwrap();

        write_runs_at(&dir, 600, ["ICE", "SNOW"], [0.02, 0.01]);
        let message = BorealTc::read(&dir).unwrap_err().to_string();
        assert!(
            message.contains("SNOW/imu_00.csv")
                && message.contains("readings at 100.00 Hz, while")
                && message.contains("ICE/imu_00.csv has 50.00 Hz"),
            "{message}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn readings_further_apart_than_a_sensor_reads_are_refused_with_the_range() {
        let dir = scratch("slow");
        // 10,000 s apart: a rate of 0.0001 Hz, which rounds to 0 and made every window 0
        // samples long.
        write_runs_at(&dir, 30, ["ICE", "SNOW"], [10_000.0, 10_000.0]);
        let message = BorealTc::read(&dir).unwrap_err().to_string();
        assert!(
            message.contains("ICE/imu_00.csv")
                && message.contains("readings every 10000 s at the median")
                && message.contains("expected 0.1 to 1000000 Hz"),
            "{message}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
        // The protocol at the slowest rate allowed still has windows of a sample, in partitions
        // that hold them.
        let slowest = BorealTcProtocol::default().at(*common::dataset::SENSOR_RATES_HZ.start());
        assert!(
            slowest.window >= 1 && slowest.partition >= slowest.window,
            "{slowest:?}"
        );
    }

    #[test]
    fn runs_are_in_numeric_order_whether_they_count_from_0_or_1() {
        let dir = scratch("numbers");
        write_runs(&dir, 30);
        for number in ["2", "10", "1"] {
            for kind in ["imu", "pro"] {
                std::fs::copy(
                    dir.join(format!("ICE/{kind}_00.csv")),
                    dir.join(format!("ICE/{kind}_{number}.csv")),
                )
                .unwrap();
            }
        }
        for kind in ["imu", "pro"] {
            std::fs::remove_file(dir.join(format!("ICE/{kind}_00.csv"))).unwrap();
        }
        let data = BorealTc::read(&dir).unwrap();
        let names: Vec<&str> = data.runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["ICE/1", "ICE/2", "ICE/10", "SNOW/00"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn only_the_published_five_classes_at_100_hz_are_the_published_set() {
        let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/borealtc");
        let mut data = BorealTc::read(&fixture).unwrap();
        assert!(
            (data.sample_rate_hz - 100.0).abs() < 0.5,
            "{}",
            data.sample_rate_hz
        );
        assert!(data.is_published_set());
        data.sample_rate_hz = 50.0;
        assert!(!data.is_published_set(), "the same classes at another rate");
        data.sample_rate_hz = 100.0;
        data.class_names[4] = "GRAVEL".into();
        assert!(!data.is_published_set(), "another class");
    }

    #[test]
    fn bad_runs_are_refused_by_file_and_line() {
        let dir = scratch("bad");
        write_runs(&dir, 30);
        let imu = dir.join("ICE/imu_00.csv");
        let text = std::fs::read_to_string(&imu).unwrap();
        let message = |dir: &Path| BorealTc::read(dir).unwrap_err().to_string();

        std::fs::write(&imu, text.replace("0.05,5,", "0.02,5,")).unwrap();
        let m = message(&dir);
        assert!(
            m.contains("imu_00.csv") && m.contains("line 7: `time` goes from 0.04 to 0.02"),
            "{m}"
        );

        std::fs::write(&imu, text.replace("0.05,5,", "0.05,NaN,")).unwrap();
        assert!(message(&dir).contains("line 7, column `wx`: NaN"));

        std::fs::write(&imu, text.replace("wy", "gyro_y")).unwrap();
        assert!(message(&dir).contains("no column `wy`"));

        std::fs::write(&imu, &text[..text.len() - 8]).unwrap();
        assert!(message(&dir).contains("line 31: 5 fields, the header has 7"));

        std::fs::write(&imu, text.replace("0.05,5,", "0.059,5,")).unwrap();
        assert!(
            message(&dir)
                .contains("line 7: 0.019 s after the previous reading (expected readings every 0.0100 s")
        );

        std::fs::write(&imu, &text).unwrap();
        std::fs::remove_file(dir.join("SNOW/pro_00.csv")).unwrap();
        assert!(message(&dir).contains("pro_00.csv: missing: the wheel file"));

        std::fs::remove_dir_all(dir.join("SNOW")).unwrap();
        std::fs::create_dir_all(dir.join("SNOW")).unwrap();
        assert!(message(&dir).contains("SNOW: a class folder with no runs"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
