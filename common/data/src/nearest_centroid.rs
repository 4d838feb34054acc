//! The nearest-centroid classifier: every window is assigned the class whose mean window is
//! closest (Euclidean, over all time steps and channels). No model is simpler, so its accuracy
//! is a yardstick of how hard a data set is: far above chance means the classes differ, far
//! below the good models means they overlap the way real terrains do.

use common::dataset::WindowSet;
use common::metrics::ConfusionMatrix;

#[derive(Debug, Clone, PartialEq)]
pub struct NearestCentroid {
    /// Mean window per class, flattened; `None` for a class absent from training.
    centroids: Vec<Option<Vec<f32>>>,
}

impl NearestCentroid {
    /// Means of the training windows of each of `class_count` classes (normalise first: the
    /// distance adds up channels of different units).
    pub fn fit(train: &WindowSet, class_count: usize) -> Self {
        let values = train.window_length() * train.channel_count();
        let mut sums = vec![vec![0f64; values]; class_count];
        let mut counts = vec![0usize; class_count];
        for (i, &label) in train.labels.iter().enumerate() {
            let class = usize::from(label);
            counts[class] += 1;
            for (sum, &v) in sums[class].iter_mut().zip(train.window(i).iter()) {
                *sum += f64::from(v);
            }
        }
        let centroids = sums
            .into_iter()
            .zip(counts)
            .map(|(sum, n)| (n > 0).then(|| sum.iter().map(|s| (s / n as f64) as f32).collect()))
            .collect();
        Self { centroids }
    }

    /// The class of the nearest centroid to a flattened window.
    pub fn predict(&self, window: &[f32]) -> usize {
        let distance =
            |centroid: &[f32]| -> f32 { centroid.iter().zip(window).map(|(c, v)| (c - v) * (c - v)).sum() };
        self.centroids
            .iter()
            .enumerate()
            .filter_map(|(class, c)| c.as_deref().map(|c| (class, distance(c))))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |(class, _)| class)
    }

    /// The confusion matrix over a whole set.
    #[expect(
        clippy::expect_used,
        reason = "the set's windows are contiguous and its labels are its classes"
    )]
    pub fn evaluate(&self, set: &WindowSet) -> ConfusionMatrix {
        let mut matrix = ConfusionMatrix::new(self.centroids.len());
        for (i, &label) in set.labels.iter().enumerate() {
            let window = set.window(i);
            let predicted = self.predict(window.as_slice().expect("windows are stored contiguously"));
            matrix
                .record(usize::from(label), predicted)
                .expect("labels and predictions are classes of the set");
        }
        matrix
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assigns_the_closest_mean() {
        let mut train = WindowSet::empty(1, 2);
        train.push(&[0.0, 0.0], 0, 0);
        train.push(&[0.0, 2.0], 0, 0);
        train.push(&[10.0, 10.0], 2, 1);
        let model = NearestCentroid::fit(&train, 3);
        assert_eq!(model.predict(&[1.0, 1.0]), 0);
        assert_eq!(model.predict(&[6.0, 6.0]), 2);
        // Class 1 never occurred in training and is never predicted.
        assert_eq!(model.predict(&[5.5, 6.0]), 2);
        let matrix = model.evaluate(&train);
        assert_eq!(matrix.accuracy(), Some(1.0));
    }
}
