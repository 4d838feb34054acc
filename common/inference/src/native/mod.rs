//! The native engine: HAPTR2 (with or without the Modality Attention Layer, any depth, heads,
//! window, channels, modalities and classes), HAPTR v1, the TCN and the CNN-RNN, read from the
//! same ONNX file tract runs, every buffer allocated at load, SIMD kernels chosen at run time.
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

mod cnn_rnn;
mod conv;
mod convolutional_graph;
mod forward;
mod graph;
mod gru;
mod kernels;
mod tcn;
mod weights;

pub use cnn_rnn::CnnRnnWeights;
// The vector exp, erf and GELU are shared with the training tool's fused operations
// (`terrain-training`).
pub use kernels::{Isa, erf, exp, gelu, lanes};
pub use tcn::TcnWeights;
pub use weights::HaptrWeights;

use common::model::ModelMetadata;
use tract_onnx::pb::GraphProto;

/// A TCN's widths are rounded up to this at load: a whole number of AVX2's vectors (and of
/// NEON's), so that its products never run in scalar code; AVX-512 is chosen where its 16 lanes
/// divide them too.
const TCN_WIDTH_MULTIPLE: usize = 8;

/// The architectures the native engine implements, with their parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum NativeWeights {
    Haptr(HaptrWeights),
    Tcn(TcnWeights),
    CnnRnn(CnnRnnWeights),
}

impl NativeWeights {
    /// The output widths of the products that carry the network's work (the head's, one row,
    /// left out), for choosing the vector width ([`Isa::detect_for`]).
    fn product_widths(&self) -> Vec<usize> {
        match self {
            // Its kernels take every width the loader admits at full vector width.
            NativeWeights::Haptr(_) => Vec::new(),
            NativeWeights::Tcn(w) => w
                .blocks
                .iter()
                .flat_map(|b| [Some(&b.first), Some(&b.second), b.skip.as_ref()])
                .flatten()
                .map(|c| c.outputs())
                .chain([w.hidden.outputs()])
                .collect(),
            NativeWeights::CnnRnn(w) => std::iter::once(&w.stem)
                .chain(w.blocks.iter().flat_map(|b| [&b.first, &b.second]))
                .map(|c| c.outputs())
                .chain(w.recurrent.iter().map(|g| 3 * g.hidden))
                .collect(),
        }
    }
}

/// A network ready to run natively.
#[derive(Debug, Clone)]
pub struct NativeNetwork {
    weights: NativeWeights,
    isa: Isa,
}

/// Every intermediate value of one window's forward pass, allocated once per network (see
/// [`NativeNetwork::scratch`]).
#[derive(Debug, Clone)]
pub struct Scratch(ScratchOf);

#[derive(Debug, Clone)]
enum ScratchOf {
    Haptr(forward::HaptrScratch),
    Tcn(tcn::TcnScratch),
    CnnRnn(cnn_rnn::CnnRnnScratch),
}

impl NativeNetwork {
    /// Reads the network from `graph` (whose weights the loader checked are finite); the
    /// message says where the graph departs from the architecture the engine implements.
    pub(crate) fn from_graph(graph: &GraphProto, metadata: &ModelMetadata) -> Result<Self, String> {
        let weights = match metadata.model.as_str() {
            "haptr2" | "haptr" => NativeWeights::Haptr(graph::read_haptr(graph, metadata)?),
            "tcn" => NativeWeights::Tcn(
                convolutional_graph::read_tcn(graph, metadata)?.widened_to(TCN_WIDTH_MULTIPLE),
            ),
            "cnn-rnn" => NativeWeights::CnnRnn(convolutional_graph::read_cnn_rnn(graph, metadata)?),
            other => {
                return Err(format!(
                    "the native engine runs HAPTR2, HAPTR, TCN and CNN-RNN, this file is a {other} model"
                ));
            }
        };
        let isa = Isa::detect_for(&weights.product_widths());
        Ok(Self { weights, isa })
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

    /// Why `auto` runs tract rather than this network natively: where the native engine was
    /// measured no more than 1.5x faster than tract (docs/engines.md). A TCN whose widths
    /// no vector width divides runs its products in scalar code (widened at load, unless its
    /// first block adds the window itself to a width no vector divides); the CNN-RNN without
    /// AVX-512 was 1.0-1.2x tract's speed.
    pub fn slower_than_tract(&self) -> Option<String> {
        let widths = self.weights.product_widths();
        let lanes = self.isa.lanes();
        match &self.weights {
            NativeWeights::Haptr(_) => None,
            NativeWeights::Tcn(_) => widths.iter().find(|&&w| w % lanes != 0).map(|w| {
                format!(
                    "its width {w} is no multiple of the {lanes} lanes of {}, so the native products would run in scalar code, slower than tract",
                    self.isa.name()
                )
            }),
            NativeWeights::CnnRnn(_) => (lanes < 16).then(|| {
                format!(
                    "on {} the native CNN-RNN is not 1.5x faster than tract (it is with AVX-512)",
                    self.isa.name()
                )
            }),
        }
    }

    pub fn weights(&self) -> &NativeWeights {
        &self.weights
    }

    /// Modalities the network weighs (its Modality Attention Layer's; 0 without one).
    pub fn modalities(&self) -> usize {
        match &self.weights {
            NativeWeights::Haptr(w) => w.modalities(),
            NativeWeights::Tcn(_) | NativeWeights::CnnRnn(_) => 0,
        }
    }

    pub fn scratch(&self) -> Scratch {
        Scratch(match &self.weights {
            NativeWeights::Haptr(w) => ScratchOf::Haptr(forward::HaptrScratch::new(w)),
            NativeWeights::Tcn(w) => ScratchOf::Tcn(tcn::TcnScratch::new(w)),
            NativeWeights::CnnRnn(w) => ScratchOf::CnnRnn(cnn_rnn::CnnRnnScratch::new(w)),
        })
    }

    /// One raw window (`L x C`) to `probabilities` (classes) and, with the MAL,
    /// `modality_weights` (`L x M`; empty without). `scratch` must come from this network's
    /// [`NativeNetwork::scratch`]; another network's is replaced (allocating), never misread.
    pub fn run(
        &self,
        window: &[f32],
        scratch: &mut Scratch,
        probabilities: &mut [f32],
        modality_weights: &mut [f32],
    ) {
        match (&self.weights, &mut scratch.0) {
            (NativeWeights::Haptr(weights), ScratchOf::Haptr(scratch)) => self.isa.run(forward::Forward {
                weights,
                scratch,
                window,
                probabilities,
                modality_weights,
            }),
            (NativeWeights::Tcn(weights), ScratchOf::Tcn(scratch)) => self.isa.run(tcn::TcnForward {
                weights,
                scratch,
                window,
                probabilities,
            }),
            (NativeWeights::CnnRnn(weights), ScratchOf::CnnRnn(scratch)) => {
                self.isa.run(cnn_rnn::CnnRnnForward {
                    weights,
                    scratch,
                    window,
                    probabilities,
                })
            }
            // Another network's buffers: replaced by this one's, then the window runs.
            _ => {
                *scratch = self.scratch();
                self.run(window, scratch, probabilities, modality_weights)
            }
        }
    }
}
