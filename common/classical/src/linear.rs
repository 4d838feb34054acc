//! The linear head of ROCKET and MiniRocket: features standardised with the training features'
//! mean and standard deviation, then one ridge-regression score per class (one-vs-rest, as
//! scikit-learn's `RidgeClassifierCV`). The training tool fits it; here it is applied.

/// A fitted head, as stored: standardisation, then `weights` (`classes x features`) and
/// `intercepts`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearHead {
    pub feature_mean: Vec<f32>,
    pub feature_std: Vec<f32>,
    pub weights: Vec<f32>,
    pub intercepts: Vec<f32>,
    /// The standardisation folded into the weights, feature-major (`features x classes`), so
    /// that a score accumulates as each feature is produced, with no feature vector stored.
    folded: Vec<f32>,
    folded_intercepts: Vec<f32>,
}

impl LinearHead {
    pub fn new(
        feature_mean: Vec<f32>,
        feature_std: Vec<f32>,
        weights: Vec<f32>,
        intercepts: Vec<f32>,
    ) -> Result<Self, String> {
        let (features, classes) = (feature_mean.len(), intercepts.len());
        if feature_std.len() != features || weights.len() != features * classes || classes < 2 {
            return Err(format!(
                "{} means, {} standard deviations, {} weights and {} intercepts (expected {features} x {classes} weights and at least 2 classes)",
                features,
                feature_std.len(),
                weights.len(),
                classes
            ));
        }
        if let Some(f) = feature_std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(format!("feature {f} has standard deviation {}", feature_std[f]));
        }
        let all = feature_mean.iter().chain(&weights).chain(&intercepts);
        if all.clone().any(|v| !v.is_finite()) {
            return Err("non-finite weights or means".into());
        }
        let mut folded = vec![0f32; features * classes];
        let mut folded_intercepts: Vec<f64> = intercepts.iter().map(|&b| f64::from(b)).collect();
        for f in 0..features {
            for c in 0..classes {
                let w = f64::from(weights[c * features + f]) / f64::from(feature_std[f]);
                folded[f * classes + c] = w as f32;
                folded_intercepts[c] -= w * f64::from(feature_mean[f]);
            }
        }
        Ok(Self {
            feature_mean,
            feature_std,
            weights,
            intercepts,
            folded,
            folded_intercepts: folded_intercepts.into_iter().map(|b| b as f32).collect(),
        })
    }

    pub fn features(&self) -> usize {
        self.feature_mean.len()
    }

    pub fn classes(&self) -> usize {
        self.intercepts.len()
    }

    /// Scores start at the intercepts...
    pub fn start(&self) -> Vec<f32> {
        self.folded_intercepts.clone()
    }

    /// ...and each feature adds its share.
    #[inline(always)]
    pub fn add(&self, scores: &mut [f32], feature: usize, value: f32) {
        let classes = scores.len();
        for (s, w) in scores
            .iter_mut()
            .zip(&self.folded[feature * classes..(feature + 1) * classes])
        {
            *s += w * value;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folded_scores_equal_standardise_then_multiply() {
        let head = LinearHead::new(
            vec![1.0, -2.0],
            vec![2.0, 0.5],
            vec![1.0, 3.0, -1.0, 0.25],
            vec![0.5, -0.5],
        )
        .unwrap();
        let x = [5.0f32, -1.0];
        // z = [(5 - 1) / 2, (-1 + 2) / 0.5] = [2, 2].
        let expected = [0.5 + 1.0 * 2.0 + 3.0 * 2.0, -0.5 - 1.0 * 2.0 + 0.25 * 2.0];
        let mut scores = head.start();
        for (f, &v) in x.iter().enumerate() {
            head.add(&mut scores, f, v);
        }
        for (s, e) in scores.iter().zip(expected) {
            assert!((s - e).abs() < 1e-6, "{scores:?} vs {expected:?}");
        }
    }

    #[test]
    fn inconsistent_heads_are_refused() {
        assert!(LinearHead::new(vec![0.0], vec![1.0], vec![1.0], vec![0.0, 0.0]).is_err());
        let err = LinearHead::new(vec![0.0], vec![0.0], vec![1.0, 1.0], vec![0.0, 0.0]).unwrap_err();
        assert!(err.contains("feature 0"), "{err}");
    }
}
