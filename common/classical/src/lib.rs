//! The classical baselines of the HAPTR2 paper, as the robot runs them: DTW-KNN, ROCKET and
//! MiniRocket (SPEC 4.5, 4.6), and the model file they are stored in ([`mod@file`]).
//!
//! Fitting the ridge heads needs linear algebra and lives in the training tool; everything a
//! fitted model needs to classify a window is here, with no dependency beyond `common`.
//! Windows are z-scored (the model file's normalisation) and row-major `length x channels`.

// A robot-side crate (see [workspace.lints] in Cargo.toml).
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod dtw;
pub mod file;
pub mod linear;
pub mod minirocket;
pub mod rocket;
mod simd;

pub use dtw::{Band, DtwKnn, Neighbour, SearchCounts};
pub use file::{ClassicalError, read_model, write_model};
pub use linear::LinearHead;
pub use minirocket::MiniRocket;
pub use rocket::RocketKernels;

/// ROCKET with its head: every kernel on every channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Rocket {
    pub kernels: RocketKernels,
    pub channels: usize,
    pub head: LinearHead,
}

/// MiniRocket with its head.
#[derive(Debug, Clone, PartialEq)]
pub struct MiniRocketClassifier {
    pub transform: MiniRocket,
    pub head: LinearHead,
}

/// A ridge model's class scores for one window, accumulated as the features are produced,
/// compiled for the CPU's vectors (see [`simd`]).
enum Scores<'a> {
    Rocket(&'a Rocket, &'a [f32]),
    MiniRocket(&'a MiniRocketClassifier, &'a [f32]),
}

impl simd::WithSimd for Scores<'_> {
    type Output = Vec<f32>;

    #[inline(always)]
    fn with_simd<S: simd::Simd>(self, s: S) -> Vec<f32> {
        match self {
            Scores::Rocket(m, window) => {
                let mut scores = m.head.start();
                m.kernels
                    .transform(s, window, m.channels, &mut |f, v| m.head.add(&mut scores, f, v));
                scores
            }
            Scores::MiniRocket(m, window) => {
                let mut scores = m.head.start();
                m.transform
                    .transform(s, window, &mut |f, v| m.head.add(&mut scores, f, v));
                scores
            }
        }
    }
}

/// A classical model, ready to classify.
#[derive(Debug, Clone, PartialEq)]
pub enum ClassicalModel {
    DtwKnn(DtwKnn),
    Rocket(Rocket),
    MiniRocket(MiniRocketClassifier),
}

/// One window's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Classification {
    pub class: usize,
    /// For DTW-KNN the neighbours' votes; for the ridge heads the softmax of the class scores
    /// (a ranking, not a calibrated probability).
    pub probabilities: Vec<f32>,
}

impl ClassicalModel {
    /// The architecture name a model file's metadata carries.
    pub fn kind(&self) -> &'static str {
        match self {
            ClassicalModel::DtwKnn(_) => "dtw-knn",
            ClassicalModel::Rocket(_) => "rocket",
            ClassicalModel::MiniRocket(_) => "minirocket",
        }
    }

    /// `(length, channels)` of the windows it takes.
    pub fn window_shape(&self) -> (usize, usize) {
        match self {
            ClassicalModel::DtwKnn(m) => m.shape(),
            ClassicalModel::Rocket(m) => (m.kernels.input_length, m.channels),
            ClassicalModel::MiniRocket(m) => (m.transform.input_length, m.transform.channels),
        }
    }

    pub fn classes(&self) -> usize {
        match self {
            ClassicalModel::DtwKnn(m) => m.classes(),
            ClassicalModel::Rocket(m) => m.head.classes(),
            ClassicalModel::MiniRocket(m) => m.head.classes(),
        }
    }

    /// Values the model keeps: its "size" beside a network's parameter count.
    pub fn stored_values(&self) -> usize {
        let head = |h: &LinearHead| h.weights.len() + h.intercepts.len() + 2 * h.features();
        match self {
            ClassicalModel::DtwKnn(m) => m.windows().len() + m.labels().len(),
            ClassicalModel::Rocket(m) => m.kernels.weights.len() + 4 * m.kernels.count() + head(&m.head),
            ClassicalModel::MiniRocket(m) => {
                let t = &m.transform;
                t.biases.len() + t.channel_indices.len() + t.channels_per_combination.len() + head(&m.head)
            }
        }
    }

    /// Classifies one z-scored window, on this thread.
    pub fn classify(&self, window: &[f32]) -> Classification {
        match self {
            ClassicalModel::DtwKnn(m) => {
                let (neighbours, _) = m.neighbours(window);
                let (probabilities, class) = m.vote(&neighbours);
                Classification { class, probabilities }
            }
            ClassicalModel::Rocket(m) => ridge_classification(&simd::wide(Scores::Rocket(m, window))),
            ClassicalModel::MiniRocket(m) => ridge_classification(&simd::wide(Scores::MiniRocket(m, window))),
        }
    }
}

/// The highest score wins; the scores' softmax ranks the classes.
fn ridge_classification(scores: &[f32]) -> Classification {
    let class = scores
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i);
    let top = scores[class];
    let exp: Vec<f32> = scores.iter().map(|s| (s - top).exp()).collect();
    let total: f32 = exp.iter().sum();
    Classification {
        class,
        probabilities: exp.iter().map(|e| e / total).collect(),
    }
}

/// The feature transform of a ROCKET model, for fitting its head.
#[derive(Debug, Clone, Copy)]
pub enum FeatureTransform<'a> {
    Rocket {
        kernels: &'a RocketKernels,
        channels: usize,
    },
    MiniRocket(&'a MiniRocket),
}

impl FeatureTransform<'_> {
    pub fn feature_count(&self) -> usize {
        match self {
            FeatureTransform::Rocket { kernels, channels } => kernels.features_per_channel() * channels,
            FeatureTransform::MiniRocket(m) => m.feature_count(),
        }
    }

    /// Writes the features of one z-scored window into `out` (`feature_count` values).
    pub fn features_into(&self, window: &[f32], out: &mut [f32]) {
        simd::wide(Features {
            transform: *self,
            window,
            out,
        })
    }
}

/// ROCKET's features of kernels `range` only, on every channel, into `out` (`2 x range.len()
/// x channels` values) in the whole transform's order (channel by channel, two per kernel):
/// for fitting the head a block of kernels at a time.
pub fn rocket_kernels_into(
    kernels: &RocketKernels,
    channels: usize,
    window: &[f32],
    range: std::ops::Range<usize>,
    out: &mut [f32],
) {
    simd::wide(RocketBlock {
        kernels,
        channels,
        window,
        range,
        out,
    })
}

struct RocketBlock<'a> {
    kernels: &'a RocketKernels,
    channels: usize,
    window: &'a [f32],
    range: std::ops::Range<usize>,
    out: &'a mut [f32],
}

impl simd::WithSimd for RocketBlock<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: simd::Simd>(self, s: S) {
        let RocketBlock {
            kernels,
            channels,
            window,
            range,
            out,
        } = self;
        let (per_channel, width) = (kernels.features_per_channel(), 2 * range.len());
        let first = 2 * range.start;
        kernels.transform_kernels(s, window, channels, range, &mut |f, v| {
            let channel = f / per_channel;
            out[channel * width + f - channel * per_channel - first] = v;
        })
    }
}

/// One window's features, compiled for the CPU's vectors (see [`simd`]).
struct Features<'a> {
    transform: FeatureTransform<'a>,
    window: &'a [f32],
    out: &'a mut [f32],
}

impl simd::WithSimd for Features<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: simd::Simd>(self, s: S) {
        let Features {
            transform,
            window,
            out,
        } = self;
        match transform {
            FeatureTransform::Rocket { kernels, channels } => {
                kernels.transform(s, window, channels, &mut |f, v| out[f] = v)
            }
            FeatureTransform::MiniRocket(m) => m.transform(s, window, &mut |f, v| out[f] = v),
        }
    }
}
