//! Fitting the classical baselines on a data set's training split: DTW-KNN keeps the z-scored
//! windows; ROCKET and MiniRocket transform them and fit the ridge head with leave-one-out
//! penalty selection ([`crate::ridge`]). The transforms of the training windows run in parallel
//! (rayon); nothing here looks at the validation or test split.

use std::time::Instant;

use common::dataset::{DatasetInfo, WindowSet};
use common::model::ModelMetadata;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use terrain_classical::minirocket::MiniRocket;
use terrain_classical::{
    Band, ClassicalModel, DtwKnn, FeatureTransform, MiniRocketClassifier, Rocket, RocketKernels,
};
use terrain_data::dataset_files::LoadedDataset;

use crate::ridge::{FeatureColumns, default_penalties, fit_ridge, fit_ridge_columns};
use crate::rocket_columns::RocketColumns;

/// Which classical model, with its settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ClassicalSpec {
    DtwKnn {
        k: usize,
        band: Band,
    },
    /// `kernels` random kernels, each applied to every channel.
    Rocket {
        kernels: usize,
        seed: u64,
    },
    MiniRocket {
        features: usize,
        seed: u64,
    },
}

/// What fitting did, for the model card.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ClassicalFit {
    pub spec: ClassicalSpec,
    pub features: Option<usize>,
    /// The ridge penalty chosen, and the mean squared leave-one-out residual of each tried.
    pub penalty: Option<f64>,
    pub loo_errors: Vec<(f64, f64)>,
    pub seconds: f64,
}

/// The training split z-scored with the data set's normalisation, flat.
fn z_scored(set: &WindowSet, data: &LoadedDataset) -> Vec<f32> {
    let mut set = set.clone();
    data.normalisation.normalise(&mut set);
    set.windows.iter().copied().collect()
}

pub fn fit_classical(
    spec: ClassicalSpec,
    data: &LoadedDataset,
    progress: bool,
) -> Result<(ClassicalModel, ClassicalFit), String> {
    let started = Instant::now();
    let info = &data.dataset.info;
    let train = &data.dataset.train;
    if train.is_empty() {
        return Err("the training split is empty".into());
    }
    let shape = (info.window_length, info.channel_count());
    let windows = z_scored(train, data);
    let classes = info.class_count();
    let labels = train.labels.clone();
    let (model, features, ridge) = match spec {
        ClassicalSpec::DtwKnn { k, band } => (
            ClassicalModel::DtwKnn(DtwKnn::new(windows, labels, shape, classes, k, band)?),
            None,
            None,
        ),
        ClassicalSpec::Rocket { kernels, seed } => {
            let kernels = RocketKernels::generate(kernels, info.window_length, seed);
            let (features, fit) = fit_rocket_head(&kernels, shape.1, &windows, &labels, classes, progress)?;
            let model = ClassicalModel::Rocket(Rocket {
                kernels,
                channels: shape.1,
                head: fit.head,
            });
            (model, Some(features), Some((fit.penalty, fit.loo_errors)))
        }
        ClassicalSpec::MiniRocket { features, seed } => {
            let transform = MiniRocket::fit(&windows, shape, features, seed)?;
            let (count, fit) = transform_and_fit(
                FeatureTransform::MiniRocket(&transform),
                &windows,
                shape,
                &labels,
                classes,
                progress,
            )?;
            let model = ClassicalModel::MiniRocket(MiniRocketClassifier {
                transform,
                head: fit.head,
            });
            (model, Some(count), Some((fit.penalty, fit.loo_errors)))
        }
    };
    let (penalty, loo_errors) = ridge.map_or((None, Vec::new()), |(p, e)| (Some(p), e));
    Ok((
        model,
        ClassicalFit {
            spec,
            features,
            penalty,
            loo_errors,
            seconds: started.elapsed().as_secs_f64(),
        },
    ))
}

/// ROCKET's head, fitted on its features a block of kernels at a time (see
/// [`RocketColumns`]); a progress bar over the blocks, each computed twice.
fn fit_rocket_head(
    kernels: &RocketKernels,
    channels: usize,
    windows: &[f32],
    labels: &[u16],
    classes: usize,
    progress: bool,
) -> Result<(usize, crate::ridge::RidgeFit), String> {
    let bar = if progress {
        ProgressBar::new(0)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} feature blocks computed, ETA {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let columns = RocketColumns::new(kernels, channels, windows, bar.clone());
    bar.set_length(2 * columns.blocks().len() as u64);
    let fit = fit_ridge_columns(&columns, labels, classes, &default_penalties())?;
    bar.finish_and_clear();
    Ok((columns.features(), fit))
}

/// Transforms every training window (a progress bar over them) and fits the ridge head.
fn transform_and_fit(
    transform: FeatureTransform<'_>,
    windows: &[f32],
    shape: (usize, usize),
    labels: &[u16],
    classes: usize,
    progress: bool,
) -> Result<(usize, crate::ridge::RidgeFit), String> {
    let per_window = shape.0 * shape.1;
    let p = transform.feature_count();
    let mut features = vec![0f32; labels.len() * p];
    let bar = if progress {
        ProgressBar::new(labels.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} windows transformed")
            .expect("valid template")
            .progress_chars("=> "),
    );
    features
        .par_chunks_mut(p)
        .zip(windows.par_chunks(per_window))
        .for_each(|(out, window)| {
            transform.features_into(window, out);
            bar.inc(1);
        });
    bar.finish_and_clear();
    if progress {
        eprintln!("fitting the ridge head on {} x {p} features", labels.len());
    }
    Ok((p, fit_ridge(&features, p, labels, classes, &default_penalties())?))
}

/// The metadata a classical model fitted on `info` carries.
pub fn classical_metadata(
    model: &ClassicalModel,
    spec: ClassicalSpec,
    info: &DatasetInfo,
    data: &LoadedDataset,
) -> ModelMetadata {
    let variant = match spec {
        ClassicalSpec::DtwKnn { band, .. } => band.name(),
        ClassicalSpec::Rocket { .. } => "per-channel".into(),
        ClassicalSpec::MiniRocket { .. } => "multivariate".into(),
    };
    ModelMetadata::for_data(
        model.kind(),
        &variant,
        false,
        model.stored_values(),
        info,
        &data.normalisation,
    )
}
