//! Classification metrics: Acc, Acc_min (the worst per-class recall) with its class, per-class
//! recall, macro F1 and the confusion matrix they all come from.

use serde::{Deserialize, Serialize};

use super::markdown_table;
use crate::error::InvalidParameter;

/// Counts of (true class, predicted class) pairs; rows are the true class.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfusionMatrix {
    classes: usize,
    counts: Vec<u64>,
}

impl ConfusionMatrix {
    pub fn new(classes: usize) -> Self {
        Self {
            classes,
            counts: vec![0; classes * classes],
        }
    }

    pub fn class_count(&self) -> usize {
        self.classes
    }

    /// The matrix [`rows`](Self::rows) gave (a report read back); refused unless square.
    pub fn from_rows(rows: &[Vec<u64>]) -> Result<Self, InvalidParameter> {
        let classes = rows.len();
        if let Some(row) = rows.iter().find(|r| r.len() != classes) {
            return Err(InvalidParameter::new(
                "confusion matrix row",
                row.len(),
                format!("{classes} counts, one per class"),
            ));
        }
        Ok(Self {
            classes,
            counts: rows.concat(),
        })
    }

    /// Counts one decision. An index outside the classes is an error, never a silent skip.
    pub fn record(&mut self, truth: usize, predicted: usize) -> Result<(), InvalidParameter> {
        for (name, index) in [("true class", truth), ("predicted class", predicted)] {
            if index >= self.classes {
                return Err(InvalidParameter::new(
                    name,
                    index,
                    format!("a class index in 0..{}", self.classes),
                ));
            }
        }
        self.counts[truth * self.classes + predicted] += 1;
        Ok(())
    }

    /// Adds `other`'s counts (the folds of a cross-validation pooled into one matrix).
    ///
    /// # Panics
    /// If `other` has another class count: a programming error, the folds share the classes.
    pub fn add(&mut self, other: &ConfusionMatrix) {
        assert_eq!(self.classes, other.classes, "matrices of the same classes");
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }

    pub fn count(&self, truth: usize, predicted: usize) -> u64 {
        self.counts[truth * self.classes + predicted]
    }

    pub fn rows(&self) -> Vec<Vec<u64>> {
        self.counts
            .chunks(self.classes.max(1))
            .map(<[u64]>::to_vec)
            .collect()
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    pub fn correct(&self) -> u64 {
        (0..self.classes).map(|c| self.count(c, c)).sum()
    }

    /// Windows whose true class is `class`.
    pub fn support(&self, class: usize) -> u64 {
        (0..self.classes).map(|p| self.count(class, p)).sum()
    }

    fn predicted(&self, class: usize) -> u64 {
        (0..self.classes).map(|t| self.count(t, class)).sum()
    }

    /// Correct / total; `None` with no decisions.
    pub fn accuracy(&self) -> Option<f64> {
        let total = self.total();
        (total > 0).then(|| self.correct() as f64 / total as f64)
    }

    /// Share of the class's windows predicted as it; `None` for a class with no windows.
    pub fn recall(&self, class: usize) -> Option<f64> {
        let support = self.support(class);
        (support > 0).then(|| self.count(class, class) as f64 / support as f64)
    }

    /// Share of the predictions of the class that are right; `None` if it was never predicted.
    pub fn precision(&self, class: usize) -> Option<f64> {
        let predicted = self.predicted(class);
        (predicted > 0).then(|| self.count(class, class) as f64 / predicted as f64)
    }

    /// F1 of the class: 0 where precision or recall is undefined or zero.
    pub fn f1(&self, class: usize) -> f64 {
        match (self.precision(class), self.recall(class)) {
            (Some(p), Some(r)) if p + r > 0.0 => 2.0 * p * r / (p + r),
            _ => 0.0,
        }
    }

    /// The lowest per-class recall and its class, over the classes that have windows.
    pub fn acc_min(&self) -> Option<(usize, f64)> {
        (0..self.classes)
            .filter_map(|c| self.recall(c).map(|r| (c, r)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Unweighted mean F1 over the classes that occur as truth or as prediction.
    pub fn macro_f1(&self) -> Option<f64> {
        let present: Vec<usize> = (0..self.classes)
            .filter(|&c| self.support(c) > 0 || self.predicted(c) > 0)
            .collect();
        (!present.is_empty()).then(|| present.iter().map(|&c| self.f1(c)).sum::<f64>() / present.len() as f64)
    }
}

/// Everything a classification run is judged by, ready for `report.json` and `report.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassificationReport {
    pub classes: Vec<String>,
    pub total: u64,
    /// Fractions 0..1; `None` (JSON null) when there was nothing to score.
    pub accuracy: Option<f64>,
    pub acc_min: Option<f64>,
    pub acc_min_class: Option<String>,
    /// Recall per class, in `classes` order; null for a class with no windows.
    pub per_class_recall: Vec<Option<f64>>,
    pub per_class_support: Vec<u64>,
    pub macro_f1: Option<f64>,
    /// Rows are the true class, columns the predicted class.
    pub confusion: Vec<Vec<u64>>,
}

impl ClassificationReport {
    pub fn new(classes: &[String], matrix: &ConfusionMatrix) -> Self {
        let acc_min = matrix.acc_min();
        Self {
            classes: classes.to_vec(),
            total: matrix.total(),
            accuracy: matrix.accuracy(),
            acc_min: acc_min.map(|(_, r)| r),
            acc_min_class: acc_min.map(|(c, _)| classes[c].clone()),
            per_class_recall: (0..matrix.class_count()).map(|c| matrix.recall(c)).collect(),
            per_class_support: (0..matrix.class_count()).map(|c| matrix.support(c)).collect(),
            macro_f1: matrix.macro_f1(),
            confusion: matrix.rows(),
        }
    }

    /// Acc_min in % to `decimals` places with its class, as a table cell: `10.5 (pvc)`, or
    /// `- (-)` when nothing was scored.
    pub fn acc_min_cell(&self, decimals: usize) -> String {
        let value = self
            .acc_min
            .map_or_else(|| "-".to_owned(), |v| format!("{:.*}", decimals, 100.0 * v));
        format!("{value} ({})", self.acc_min_class.as_deref().unwrap_or("-"))
    }

    /// The summary line, the per-class table and the confusion matrix, in Markdown.
    pub fn to_markdown(&self) -> String {
        let percent = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{:.1} %", 100.0 * v));
        let mut out = format!(
            "Acc {} · Acc_min {} ({}) · macro F1 {} · {} windows\n\n",
            percent(self.accuracy),
            percent(self.acc_min),
            self.acc_min_class.as_deref().unwrap_or("-"),
            self.macro_f1
                .map_or_else(|| "-".to_owned(), |f| format!("{f:.3}")),
            self.total
        );
        let rows: Vec<Vec<String>> = self
            .classes
            .iter()
            .enumerate()
            .map(|(c, name)| {
                vec![
                    name.clone(),
                    self.per_class_support[c].to_string(),
                    percent(self.per_class_recall[c]),
                ]
            })
            .collect();
        out.push_str(&markdown_table(&["class", "windows", "recall"], &rows));
        out.push_str("\nConfusion matrix (rows: true class, columns: predicted):\n\n");
        let mut header = vec!["true \\ predicted".to_owned()];
        header.extend(self.classes.iter().cloned());
        let rows: Vec<Vec<String>> = self
            .confusion
            .iter()
            .zip(&self.classes)
            .map(|(row, name)| {
                std::iter::once(name.clone())
                    .chain(row.iter().map(u64::to_string))
                    .collect()
            })
            .collect();
        out.push_str(&markdown_table(&header, &rows));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed case, 3 classes:
    ///
    /// ```text
    ///            pred a  pred b  pred c
    /// true a       4       1       0      recall 4/5
    /// true b       2       2       0      recall 2/4
    /// true c       0       1       3      recall 3/4
    /// ```
    /// Acc = 9/13; Acc_min = 0.5 (b); precision a 4/6, b 2/4, c 3/3;
    /// F1 a = 2(2/3)(4/5)/(2/3+4/5) = 8/11, b = 1/2, c = 6/7; macro F1 = (8/11 + 1/2 + 6/7)/3.
    fn matrix() -> ConfusionMatrix {
        let mut m = ConfusionMatrix::new(3);
        for (t, p, n) in [(0, 0, 4), (0, 1, 1), (1, 0, 2), (1, 1, 2), (2, 1, 1), (2, 2, 3)] {
            for _ in 0..n {
                m.record(t, p).unwrap();
            }
        }
        m
    }

    #[test]
    fn hand_computed_metrics() {
        let m = matrix();
        assert_eq!(m.total(), 13);
        assert_eq!(m.accuracy(), Some(9.0 / 13.0));
        assert_eq!(m.recall(0), Some(0.8));
        assert_eq!(m.acc_min(), Some((1, 0.5)));
        assert_eq!(m.precision(0), Some(4.0 / 6.0));
        assert!((m.f1(0) - 8.0 / 11.0).abs() < 1e-12);
        let macro_f1 = (8.0 / 11.0 + 0.5 + 6.0 / 7.0) / 3.0;
        assert!((m.macro_f1().unwrap() - macro_f1).abs() < 1e-12);
        assert_eq!(m.rows(), vec![vec![4, 1, 0], vec![2, 2, 0], vec![0, 1, 3]]);
        let mut pooled = m.clone();
        pooled.add(&m);
        assert_eq!(pooled.rows(), vec![vec![8, 2, 0], vec![4, 4, 0], vec![0, 2, 6]]);
        assert_eq!(pooled.accuracy(), m.accuracy());
    }

    #[test]
    fn a_matrix_read_back_from_its_rows_is_the_same_and_must_be_square() {
        let mut m = ConfusionMatrix::new(3);
        for (t, p) in [(0, 0), (0, 1), (2, 2), (1, 0)] {
            m.record(t, p).unwrap();
        }
        assert_eq!(ConfusionMatrix::from_rows(&m.rows()).unwrap(), m);
        let err = ConfusionMatrix::from_rows(&[vec![1, 2], vec![3]]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid confusion matrix row = 1: expected 2 counts, one per class"
        );
    }

    #[test]
    fn absent_classes_do_not_count_for_acc_min() {
        let mut m = ConfusionMatrix::new(4);
        m.record(0, 0).unwrap();
        m.record(1, 0).unwrap();
        // Class 2 and 3 have no windows: their recall is undefined, not 0.
        assert_eq!(m.recall(2), None);
        assert_eq!(m.acc_min(), Some((1, 0.0)));
        // Macro F1 over the classes present (0 and 1): F1(0) = 2/3, F1(1) = 0.
        assert!((m.macro_f1().unwrap() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(ConfusionMatrix::new(2).accuracy(), None);
    }

    #[test]
    fn out_of_range_class_is_an_error() {
        let err = ConfusionMatrix::new(3).record(0, 3).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid predicted class = 3: expected a class index in 0..3"
        );
    }

    #[test]
    fn report_renders_json_and_markdown() {
        let classes: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let report = ClassificationReport::new(&classes, &matrix());
        let json: serde_json::Value = serde_json::to_value(&report).unwrap();
        assert_eq!(json["acc_min_class"], "b");
        assert_eq!(json["confusion"][1][0], 2);
        assert_eq!(json["per_class_recall"][2], 0.75);
        let md = report.to_markdown();
        assert!(md.starts_with("Acc 69.2 % · Acc_min 50.0 % (b)"), "{md}");
        assert_eq!(report.acc_min_cell(1), "50.0 (b)");
        assert_eq!(report.acc_min_cell(2), "50.00 (b)");
        let empty = ClassificationReport::new(&classes, &ConfusionMatrix::new(3));
        assert_eq!(empty.acc_min_cell(1), "- (-)");
        assert!(md.contains("| c | 0 | 1 | 3 |"), "{md}");
        let back: ClassificationReport = serde_json::from_value(json).unwrap();
        assert_eq!(back, report);
    }
}
