//! Cross-validation: every window of a data set pooled, folds drawn over units of windows
//! (a partition of a run, a step, a whole recording), and each fold's train / validation / test
//! split.
//!
//! Fold `k` tests, fold `k + 1` (cyclically) is the validation set the model and its epoch are
//! chosen on, and the other folds train: test numbers are never used to choose anything.

use std::collections::BTreeMap;

use common::dataset::{Dataset, DatasetInfo, WindowSet};
use common::error::InvalidParameter;
use common::random::Noise;

/// What folds are drawn over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FoldUnit {
    /// The published protocol's unit (BorealTC: 5 s partitions; QCAT: steps; PUTany:
    /// windows), stratified by class.
    Published,
    /// Whole recordings (`WindowSet::groups`: runs, trials), so no recording is in two folds.
    Recording,
}

impl FoldUnit {
    pub fn name(self) -> &'static str {
        match self {
            FoldUnit::Published => "published",
            FoldUnit::Recording => "recording-disjoint",
        }
    }
}

/// Every window of a data set, each with the published protocol's unit it belongs to.
#[derive(Debug, Clone)]
pub struct PooledWindows {
    pub info: DatasetInfo,
    pub windows: WindowSet,
    /// `units[i]`: the unit of window `i` (windows of one unit always share a fold).
    pub units: Vec<u32>,
}

impl PooledWindows {
    /// The fold of every window, for `folds` folds over `unit`s; `seed` shuffles the
    /// published units (recordings are dealt deterministically, largest first).
    pub fn assign_folds(
        &self,
        unit: FoldUnit,
        folds: usize,
        seed: u64,
    ) -> Result<Vec<usize>, InvalidParameter> {
        if folds < 3 {
            return Err(InvalidParameter::new(
                "folds",
                folds,
                "at least 3 (one tests, one validates, the rest train)",
            ));
        }
        let keys: &[u32] = match unit {
            FoldUnit::Published => &self.units,
            FoldUnit::Recording => &self.windows.groups,
        };
        // Each unit's class (its first window's) and size, in order of first appearance.
        let mut order = Vec::new();
        let mut units: BTreeMap<u32, (u16, usize)> = BTreeMap::new();
        for (&key, &label) in keys.iter().zip(&self.windows.labels) {
            units
                .entry(key)
                .or_insert_with(|| {
                    order.push(key);
                    (label, 0)
                })
                .1 += 1;
        }
        let labels: Vec<u16> = order.iter().map(|k| units[k].0).collect();
        let sizes: Vec<usize> = order.iter().map(|k| units[k].1).collect();
        let fold_of_unit = match unit {
            FoldUnit::Published => stratified_folds(&labels, folds, seed),
            FoldUnit::Recording => balanced_folds(&labels, &sizes, folds),
        };
        let fold_of_key: BTreeMap<u32, usize> = order.into_iter().zip(fold_of_unit).collect();
        Ok(keys.iter().map(|k| fold_of_key[k]).collect())
    }

    /// Fold `k` of `folds` as a data set: test fold `k`, validation fold `(k + 1) % folds`,
    /// training the rest.
    pub fn fold(&self, fold_of_window: &[usize], k: usize, folds: usize) -> Dataset {
        let pick = |wanted: &dyn Fn(usize) -> bool| {
            let indices: Vec<usize> = (0..fold_of_window.len())
                .filter(|&i| wanted(fold_of_window[i]))
                .collect();
            self.windows.select(&indices)
        };
        let validation = (k + 1) % folds;
        Dataset {
            info: self.info.clone(),
            train: pick(&|f| f != k && f != validation),
            validation: pick(&|f| f == validation),
            test: pick(&|f| f == k),
        }
    }
}

/// Units of each class shuffled and dealt round robin, the deal going on from class to class,
/// so every fold gets each class's units to within one and the folds' sizes to within one.
fn stratified_folds(labels: &[u16], folds: usize, seed: u64) -> Vec<usize> {
    let mut by_class: BTreeMap<u16, Vec<usize>> = BTreeMap::new();
    for (unit, &label) in labels.iter().enumerate() {
        by_class.entry(label).or_default().push(unit);
    }
    let mut noise = Noise::new(seed, 0xf01d);
    let mut fold_of_unit = vec![0; labels.len()];
    let mut next = 0;
    for units in by_class.values_mut() {
        noise.shuffle(units);
        for &unit in units.iter() {
            fold_of_unit[unit] = next % folds;
            next += 1;
        }
    }
    fold_of_unit
}

/// Whole recordings to folds, largest first, each to the fold with the fewest windows of its
/// class so far (ties to the lower fold): folds as even per class as whole recordings allow.
#[expect(
    clippy::expect_used,
    reason = "the fold count was checked to be at least 3 above"
)]
pub(crate) fn balanced_folds(labels: &[u16], sizes: &[usize], folds: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..labels.len()).collect();
    order.sort_by_key(|&u| (std::cmp::Reverse(sizes[u]), u));
    let mut load: BTreeMap<u16, Vec<usize>> = BTreeMap::new();
    let mut fold_of_unit = vec![0; labels.len()];
    for unit in order {
        let per_fold = load.entry(labels[unit]).or_insert_with(|| vec![0; folds]);
        let fold = (0..folds).min_by_key(|&f| (per_fold[f], f)).expect("folds >= 3");
        per_fold[fold] += sizes[unit];
        fold_of_unit[unit] = fold;
    }
    fold_of_unit
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 12 windows: recordings 0-3 of 4 / 4 / 2 / 2 windows, classes 0, 1, 0, 1; each window its
    /// own published unit except pairs in recording 0.
    fn pool() -> PooledWindows {
        let mut windows = WindowSet::empty(1, 1);
        let recordings = [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 3, 3];
        for (i, &r) in recordings.iter().enumerate() {
            windows.push(&[i as f32], (r % 2) as u16, r);
        }
        PooledWindows {
            info: DatasetInfo {
                name: "pool".into(),
                class_names: vec!["a".into(), "b".into()],
                channel_names: vec!["x".into()],
                modalities: vec![common::dataset::Modality::new("x", 0..1)],
                sample_rate_hz: 100.0,
                window_length: 1,
                windowing: Default::default(),
            },
            windows,
            units: vec![0, 0, 1, 1, 2, 3, 4, 5, 6, 7, 8, 9],
        }
    }

    #[test]
    fn published_units_stay_together_and_classes_spread() {
        let pool = pool();
        let folds = pool.assign_folds(FoldUnit::Published, 3, 7).unwrap();
        assert_eq!(folds[0], folds[1]);
        assert_eq!(folds[2], folds[3]);
        // Class 0 has 4 units and class 1 has 6: each fold gets 1-2 of class 0 and 2 of class 1.
        for f in 0..3 {
            let units_of = |class: u16| {
                let mut units: Vec<u32> = (0..12)
                    .filter(|&i| folds[i] == f && pool.windows.labels[i] == class)
                    .map(|i| pool.units[i])
                    .collect();
                units.dedup();
                units.len()
            };
            assert!((1..=2).contains(&units_of(0)), "fold {f}: {folds:?}");
            assert_eq!(units_of(1), 2, "fold {f}: {folds:?}");
        }
        assert_eq!(folds, pool.assign_folds(FoldUnit::Published, 3, 7).unwrap());
    }

    #[test]
    fn recordings_are_never_split_and_are_balanced() {
        let pool = pool();
        let folds = pool.assign_folds(FoldUnit::Recording, 3, 0).unwrap();
        // Largest first: recording 0 -> fold 0, 1 -> fold 0 (class 1's first), 2 -> fold 1,
        // 3 -> fold 1.
        assert_eq!(folds, [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1]);
        let data = pool.fold(&folds, 1, 3);
        assert_eq!(data.test.groups, [2, 2, 3, 3]);
        assert!(data.validation.is_empty());
        assert_eq!(data.train.len(), 8);
        assert_eq!(data.test.window(0)[[0, 0]], 8.0);
        let err = pool.assign_folds(FoldUnit::Recording, 2, 0).unwrap_err();
        assert!(err.to_string().contains("at least 3"), "{err}");
    }
}
