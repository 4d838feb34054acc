//! The native engine: HAPTR2 (with or without the Modality Attention Layer, any depth, heads,
//! window, channels, modalities and classes) and HAPTR v1, read from the same ONNX file tract
//! runs, every buffer allocated at load, SIMD kernels chosen at run time.
//!
//! ```no_run
//! # use terrain_inference::{EngineChoice, TerrainModel};
//! let model = TerrainModel::load_with("models/haptr2-light.onnx".as_ref(), 1, EngineChoice::Native)?;
//! let mut buffers = model.buffers();
//! let window = vec![0.0f32; model.input_len()];
//! let inference = model.infer_into(&window, &mut buffers)?; // no heap allocation
//! println!("{} engine: class {}", model.engine(), inference.classes[0]);
//! # Ok::<(), terrain_inference::ModelError>(())
//! ```

mod forward;
mod graph;
mod kernels;
mod weights;

pub use forward::Scratch;
pub use kernels::Isa;
pub use weights::HaptrWeights;

use common::model::ModelMetadata;
use tract_onnx::pb::GraphProto;

/// A HAPTR network ready to run natively.
#[derive(Debug, Clone)]
pub struct NativeHaptr {
    weights: HaptrWeights,
    isa: Isa,
}

impl NativeHaptr {
    /// Reads the network from `graph` (whose weights the loader checked are finite); the
    /// message says where the graph departs from the architecture the engine implements.
    pub(crate) fn from_graph(graph: &GraphProto, metadata: &ModelMetadata) -> Result<Self, String> {
        let weights = graph::read_haptr(graph, metadata)?;
        Ok(Self {
            weights,
            isa: Isa::detect(),
        })
    }

    /// The same network on another instruction set (the portable path, for tests and for
    /// comparing).
    pub fn with_isa(mut self, isa: Isa) -> Self {
        self.isa = isa;
        self
    }

    pub fn isa(&self) -> Isa {
        self.isa
    }

    pub fn weights(&self) -> &HaptrWeights {
        &self.weights
    }

    pub fn scratch(&self) -> Scratch {
        Scratch::new(&self.weights)
    }

    /// One raw window (`L x C`) to `probabilities` (classes) and, with the MAL,
    /// `modality_weights` (`L x M`; empty without).
    pub fn run(
        &self,
        window: &[f32],
        scratch: &mut Scratch,
        probabilities: &mut [f32],
        modality_weights: &mut [f32],
    ) {
        self.isa.run(forward::Forward {
            weights: &self.weights,
            scratch,
            window,
            probabilities,
            modality_weights,
        })
    }
}
