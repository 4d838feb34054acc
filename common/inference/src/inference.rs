//! What an inference call returns, and the buffers that let a caller reuse it.

use crate::native::Scratch;

/// One inference's results, row-major.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Inference {
    /// The class each window is given: the most probable, or for DTW-KNN the vote's winner
    /// (whose ties go to the nearest neighbour).
    pub classes: Vec<usize>,
    /// `batch x classes`.
    pub probabilities: Vec<f32>,
    /// `batch x length x modalities`, for models with a Modality Attention Layer.
    pub modality_weights: Option<Vec<f32>>,
}

/// What one caller keeps between calls so that
/// [`TerrainModel::infer_into`](crate::TerrainModel::infer_into) allocates nothing (on the
/// native engine): the results and the intermediate values of the forward pass.
#[derive(Debug, Clone, Default)]
pub struct InferenceBuffers {
    pub(crate) inference: Inference,
    pub(crate) scratch: Option<Scratch>,
}
