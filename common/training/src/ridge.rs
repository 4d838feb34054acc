//! Ridge regression with the penalty chosen by efficient leave-one-out cross-validation, as
//! scikit-learn's `RidgeClassifierCV` (the ROCKET papers' classifier): features standardised,
//! targets +1 / -1 one-vs-rest, an unpenalised intercept, and for every penalty the exact
//! leave-one-out residuals from one eigendecomposition, `(y_i - yhat_i) / (1 - h_ii)`; the
//! penalty with the smallest mean squared residual wins.
//!
//! With `n` windows and `p` features, the eigendecomposition is of the smaller Gram matrix:
//! `Z Z^T` (n x n) when n <= p (ROCKET's case), `Z^T Z` (p x p) otherwise. Either way it gives an
//! orthonormal basis `A` of the column space of `Z` and eigenvalues `l`, and then
//! `H = A diag(l / (l + a)) A^T`, `W = Z^T A diag(1 / (l + a)) A^T Y`. faer does the dense
//! algebra.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Side};
use terrain_classical::LinearHead;

/// The penalties searched: `logspace(-3, 3, 10)`, as the paper's ROCKET.
pub fn default_penalties() -> Vec<f64> {
    (0..10).map(|i| 10f64.powf(-3.0 + 6.0 * i as f64 / 9.0)).collect()
}

/// What the fit chose.
#[derive(Debug, Clone)]
pub struct RidgeFit {
    pub head: LinearHead,
    pub penalty: f64,
    /// Mean squared leave-one-out residual per penalty searched.
    pub loo_errors: Vec<(f64, f64)>,
}

/// The feature matrix as the fit reads it: a block of columns at a time, every window's
/// values of those features. A transform with many features (ROCKET: 120,000 on six channels)
/// recomputes its blocks when asked instead of holding all `n x p` values: with `n <= p` the
/// fit keeps only the `n x n` Gram matrix and one block, and reads every block twice (the Gram
/// matrix, then the weights).
pub trait FeatureColumns: Sync {
    fn windows(&self) -> usize;
    fn features(&self) -> usize;
    /// The blocks, each a list of feature indices; together every feature once.
    fn blocks(&self) -> Vec<Vec<usize>>;
    /// The values of block `block`'s features for every window, row-major
    /// `windows x blocks()[block].len()`.
    fn block(&self, block: usize, features: &[usize], out: &mut [f32]);
}

/// A feature matrix already in memory (row-major `windows x p`), one block.
pub struct StoredFeatures<'a> {
    pub values: &'a [f32],
    pub p: usize,
}

impl FeatureColumns for StoredFeatures<'_> {
    fn windows(&self) -> usize {
        self.values.len() / self.p.max(1)
    }

    fn features(&self) -> usize {
        self.p
    }

    fn blocks(&self) -> Vec<Vec<usize>> {
        vec![(0..self.p).collect()]
    }

    fn block(&self, _: usize, features: &[usize], out: &mut [f32]) {
        for (row, values) in out
            .chunks_exact_mut(features.len())
            .zip(self.values.chunks_exact(self.p))
        {
            for (o, &f) in row.iter_mut().zip(features) {
                *o = values[f];
            }
        }
    }
}

/// Fits the head on `features` (row-major `windows x p`) with `labels` in `0..classes`.
pub fn fit_ridge(
    features: &[f32],
    p: usize,
    labels: &[u16],
    classes: usize,
    penalties: &[f64],
) -> Result<RidgeFit, String> {
    if p == 0 || features.len() != labels.len() * p {
        return Err(format!(
            "{} feature values for {} windows of {p} features",
            features.len(),
            labels.len()
        ));
    }
    fit_ridge_columns(
        &StoredFeatures { values: features, p },
        labels,
        classes,
        penalties,
    )
}

/// Block `block`'s values (`windows x features.len()`) into `scratch`.
fn read_block<'s>(
    columns: &impl FeatureColumns,
    block: usize,
    features: &[usize],
    scratch: &'s mut Vec<f32>,
) -> &'s [f32] {
    scratch.resize(columns.windows() * features.len(), 0.0);
    columns.block(block, features, scratch);
    scratch
}

/// Population mean and standard deviation (in f64; a constant feature keeps std 1) of each
/// of a block's `features` over its `values`, into `mean` and `std` (indexed by feature).
fn statistics(values: &[f32], features: &[usize], mean: &mut [f64], std: &mut [f64]) {
    let width = features.len();
    let n = (values.len() / width) as f64;
    for (j, &f) in features.iter().enumerate() {
        let (mut sum, mut square) = (0f64, 0f64);
        for row in values.chunks_exact(width) {
            let v = f64::from(row[j]);
            sum += v;
            square += v * v;
        }
        let m = sum / n;
        let var = (square / n - m * m).max(0.0);
        mean[f] = m;
        std[f] = if var > 1e-12 { var.sqrt() } else { 1.0 };
    }
}

/// A block's `values` standardised, in f64 (`windows x features.len()`).
fn standardised(values: &[f32], features: &[usize], mean: &[f64], std: &[f64]) -> Mat<f64> {
    let width = features.len();
    Mat::<f64>::from_fn(values.len() / width, width, |i, j| {
        let f = features[j];
        (f64::from(values[i * width + j]) - mean[f]) / std[f]
    })
}

/// [`fit_ridge`] on features read a block of columns at a time (see [`FeatureColumns`]).
pub fn fit_ridge_columns(
    columns: &impl FeatureColumns,
    labels: &[u16],
    classes: usize,
    penalties: &[f64],
) -> Result<RidgeFit, String> {
    let (n, p) = (labels.len(), columns.features());
    if n < 2 || p == 0 || columns.windows() != n {
        return Err(format!(
            "features of {} windows, {p} each, for {n} labels",
            columns.windows()
        ));
    }
    if classes < 2 {
        return Err(format!("{classes} classes"));
    }
    let blocks = columns.blocks();
    let mut scratch = Vec::new();
    let (mut mean, mut std) = (vec![0f64; p], vec![1f64; p]);
    // Targets +1 / -1, centred (the intercept is their mean).
    let target = |i: usize, c: usize| if usize::from(labels[i]) == c { 1.0 } else { -1.0 };
    let intercepts: Vec<f64> = (0..classes)
        .map(|c| (0..n).map(|i| target(i, c)).sum::<f64>() / n as f64)
        .collect();
    let y = Mat::<f64>::from_fn(n, classes, |i, c| target(i, c) - intercepts[c]);

    // `z` is kept whole only when p < n (its p x p Gram matrix is then the smaller one).
    let mut z = None;
    let (basis, eigenvalues) = if n <= p {
        let mut gram = Mat::<f64>::zeros(n, n);
        for (b, features) in blocks.iter().enumerate() {
            let values = read_block(columns, b, features, &mut scratch);
            statistics(values, features, &mut mean, &mut std);
            let zb = standardised(values, features, &mean, &std);
            // In place: `gram += zb zb^T` with an n x n temporary would double the memory. The
            // threads faer uses for its other products (`*` takes the global setting).
            matmul(
                &mut gram,
                Accum::Add,
                &zb,
                zb.transpose(),
                1.0,
                faer::get_global_parallelism(),
            );
        }
        let eigen = gram
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| format!("eigendecomposition: {e:?}"))?;
        let values: Vec<f64> = eigen.S().column_vector().iter().map(|&l| l.max(0.0)).collect();
        (eigen.U().to_owned(), values)
    } else {
        let mut whole = Mat::<f64>::zeros(n, p);
        for (b, features) in blocks.iter().enumerate() {
            let values = read_block(columns, b, features, &mut scratch);
            statistics(values, features, &mut mean, &mut std);
            let zb = standardised(values, features, &mean, &std);
            for (j, &f) in features.iter().enumerate() {
                whole.col_mut(f).copy_from(zb.col(j));
            }
        }
        let gram = whole.transpose() * &whole;
        let eigen = gram
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| format!("eigendecomposition: {e:?}"))?;
        // A = Z V / sqrt(l) for the non-zero eigenvalues.
        let largest = eigen.S().column_vector().iter().copied().fold(0f64, f64::max);
        let kept: Vec<usize> = (0..p)
            .filter(|&j| eigen.S().column_vector()[j] > largest * 1e-12)
            .collect();
        let zv = &whole * eigen.U();
        let values: Vec<f64> = kept.iter().map(|&j| eigen.S().column_vector()[j]).collect();
        let basis = Mat::<f64>::from_fn(n, kept.len(), |i, k| zv[(i, kept[k])] / values[k].sqrt());
        z = Some(whole);
        (basis, values)
    };
    let projected = basis.transpose() * &y;
    let r = eigenvalues.len();

    let mut loo_errors = Vec::with_capacity(penalties.len());
    for &penalty in penalties {
        let shrink: Vec<f64> = eigenvalues.iter().map(|l| l / (l + penalty)).collect();
        let mut error = 0.0;
        for i in 0..n {
            // The intercept's own leverage, 1 / n, adds to the hat matrix's diagonal.
            let leverage = 1.0 / n as f64
                + (0..r)
                    .map(|j| basis[(i, j)] * basis[(i, j)] * shrink[j])
                    .sum::<f64>();
            for c in 0..classes {
                let fitted: f64 = (0..r)
                    .map(|j| basis[(i, j)] * shrink[j] * projected[(j, c)])
                    .sum();
                let residual = (y[(i, c)] - fitted) / (1.0 - leverage);
                error += residual * residual;
            }
        }
        loo_errors.push((penalty, error / (n * classes) as f64));
    }
    let &(penalty, _) = loo_errors
        .iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("at least one penalty");

    // W = Z^T M with M = A diag(1 / (l + a)) A^T Y, block by block when Z is not kept.
    let scaled = Mat::<f64>::from_fn(r, classes, |j, c| projected[(j, c)] / (eigenvalues[j] + penalty));
    let m = &basis * &scaled;
    let mut weights = vec![0f32; classes * p];
    let mut place = |features: &[usize], wb: &Mat<f64>| {
        for (j, &f) in features.iter().enumerate() {
            for c in 0..classes {
                weights[c * p + f] = wb[(j, c)] as f32;
            }
        }
    };
    match &z {
        Some(whole) => place(&(0..p).collect::<Vec<_>>(), &(whole.transpose() * &m)),
        None => {
            for (b, features) in blocks.iter().enumerate() {
                let values = read_block(columns, b, features, &mut scratch);
                let zb = standardised(values, features, &mean, &std);
                place(features, &(zb.transpose() * &m));
            }
        }
    }
    let head = LinearHead::new(
        mean.iter().map(|&m| m as f32).collect(),
        std.iter().map(|&s| s as f32).collect(),
        weights,
        intercepts.iter().map(|&b| b as f32).collect(),
    )?;
    Ok(RidgeFit {
        head,
        penalty,
        loo_errors,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed-form ridge for one penalty by the normal equations, and its leave-one-out
    /// residuals by refitting n times: what the efficient formulas must reproduce.
    fn brute_force(x: &[Vec<f64>], y: &[f64], penalty: f64) -> (Vec<f64>, f64, f64) {
        let (n, p) = (x.len(), x[0].len());
        let fit = |rows: &[usize]| {
            let m = rows.len() as f64;
            let mx: Vec<f64> = (0..p)
                .map(|f| rows.iter().map(|&i| x[i][f]).sum::<f64>() / m)
                .collect();
            let my = rows.iter().map(|&i| y[i]).sum::<f64>() / m;
            let a = Mat::<f64>::from_fn(p, p, |f, g| {
                rows.iter()
                    .map(|&i| (x[i][f] - mx[f]) * (x[i][g] - mx[g]))
                    .sum::<f64>()
                    + if f == g { penalty } else { 0.0 }
            });
            let b = Mat::<f64>::from_fn(p, 1, |f, _| {
                rows.iter().map(|&i| (x[i][f] - mx[f]) * (y[i] - my)).sum()
            });
            let w = a.self_adjoint_eigen(Side::Lower).unwrap().pseudoinverse() * b;
            let w: Vec<f64> = (0..p).map(|f| w[(f, 0)]).collect();
            let b0 = my - (0..p).map(|f| w[f] * mx[f]).sum::<f64>();
            (w, b0)
        };
        let (w, b0) = fit(&(0..n).collect::<Vec<_>>());
        let mut loo = 0.0;
        for out in 0..n {
            let rows: Vec<usize> = (0..n).filter(|&i| i != out).collect();
            let (wo, bo) = fit(&rows);
            let predicted = bo + (0..p).map(|f| wo[f] * x[out][f]).sum::<f64>();
            loo += (y[out] - predicted).powi(2);
        }
        (w, b0, loo / n as f64)
    }

    fn check(n: usize, p: usize) {
        // Hand-made data: two classes, features with a little structure.
        let x: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..p)
                    .map(|f| (((i * 7 + f * 3) % 11) as f64 - 5.0) * 0.3 + (i % 2) as f64 * f as f64 * 0.1)
                    .collect()
            })
            .collect();
        let labels: Vec<u16> = (0..n).map(|i| (i % 2) as u16).collect();
        let features: Vec<f32> = x.iter().flatten().map(|&v| v as f32).collect();
        let penalties = [0.1, 1.0, 10.0];
        let fit = fit_ridge(&features, p, &labels, 2, &penalties).unwrap();
        // Standardised as the head stores them, in f64, from the same f32 values.
        let xs: Vec<Vec<f64>> = x
            .iter()
            .map(|row| {
                row.iter()
                    .enumerate()
                    .map(|(f, &v)| {
                        (f64::from(v as f32) - f64::from(fit.head.feature_mean[f]))
                            / f64::from(fit.head.feature_std[f])
                    })
                    .collect()
            })
            .collect();
        for (k, &penalty) in penalties.iter().enumerate() {
            let y: Vec<f64> = labels.iter().map(|&l| if l == 0 { 1.0 } else { -1.0 }).collect();
            let (w, b0, loo0) = brute_force(&xs, &y, penalty);
            let y1: Vec<f64> = y.iter().map(|v| -v).collect();
            let (_, _, loo1) = brute_force(&xs, &y1, penalty);
            let expected = (loo0 + loo1) / 2.0;
            let found = fit.loo_errors[k].1;
            assert!(
                (found - expected).abs() < 1e-4 * expected.max(1.0),
                "n {n} p {p} penalty {penalty}: LOO {found} vs {expected}"
            );
            if penalty == fit.penalty {
                for f in 0..p {
                    assert!((f64::from(fit.head.weights[f]) - w[f]).abs() < 1e-4, "weight {f}");
                }
                assert!((f64::from(fit.head.intercepts[0]) - b0).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn leave_one_out_equals_refitting_with_more_windows_than_features() {
        check(12, 3);
    }

    #[test]
    fn leave_one_out_equals_refitting_with_more_features_than_windows() {
        check(6, 9);
    }

    #[test]
    fn penalties_are_the_papers_logspace() {
        let p = default_penalties();
        assert_eq!(p.len(), 10);
        assert!((p[0] - 1e-3).abs() < 1e-15 && (p[9] - 1e3).abs() < 1e-9);
    }
}
