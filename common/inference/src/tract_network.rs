//! A network file run by tract: the general engine, for every architecture the exporter
//! writes, and the reference the native engine is checked against at load.

use std::path::Path;
use std::sync::Arc;

use common::model::ModelMetadata;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

use crate::{MODALITY_WEIGHTS, ModelError, PROBABILITIES};

/// An ONNX network optimised by tract for a fixed batch.
pub struct TractNetwork {
    plan: Arc<TypedRunnableModel>,
    /// Output indices of the probabilities and, if present, the modality weights.
    probabilities: usize,
    modality_weights: Option<usize>,
    shape: [usize; 3],
}

impl TractNetwork {
    /// Builds the plan of `proto` (from `path`) for `batch` windows of the metadata's shape, and
    /// checks that the graph takes and gives what the metadata declares.
    pub fn build(
        path: &Path,
        proto: &tract_onnx::pb::ModelProto,
        metadata: &ModelMetadata,
        batch: usize,
    ) -> Result<Self, ModelError> {
        let tract_error = |e: TractError| ModelError::Tract {
            path: path.to_owned(),
            reason: format!("{e:#}"),
        };
        let mismatch = |reason: String| ModelError::GraphMismatch {
            path: path.to_owned(),
            reason,
        };
        let (length, channels) = (metadata.window_length, metadata.channel_count());
        let mut model = tract_onnx::onnx()
            .model_for_proto_model(proto)
            .map_err(tract_error)?;
        if model.input_outlets().map_err(tract_error)?.len() != 1 {
            return Err(mismatch("expected exactly one input".into()));
        }
        let declared = model.input_fact(0).map_err(tract_error)?.clone();
        // The batch dimension may be symbolic; the window dimensions must be the metadata's.
        let fits = declared.shape.rank().concretize() == Some(3)
            && declared.shape.dim(1).and_then(|d| d.concretize()) == Some(length.to_dim())
            && declared.shape.dim(2).and_then(|d| d.concretize()) == Some(channels.to_dim());
        if !fits {
            return Err(mismatch(format!(
                "input of shape {:?}, the metadata says [batch, {length}, {channels}]",
                declared.shape
            )));
        }
        let wanted = InferenceFact::dt_shape(f32::datum_type(), [batch, length, channels]);
        // If the graph cannot be analysed for the declared window, the file contradicts itself.
        let misfit = |e: TractError| {
            mismatch(format!(
                "it cannot take the [{batch}, {length}, {channels}] windows its metadata declares: {e:#}"
            ))
        };
        model = model.with_input_fact(0, wanted).map_err(misfit)?;
        let model = model.into_optimized().map_err(misfit)?;
        let outputs: Vec<String> = model
            .output_outlets()
            .map_err(tract_error)?
            .iter()
            .map(|&o| {
                model
                    .outlet_label(o)
                    .map(str::to_owned)
                    .unwrap_or_else(|| model.node(o.node).name.clone())
            })
            .collect();
        let find = |name: &str| outputs.iter().position(|o| o == name);
        let probabilities = find(PROBABILITIES).ok_or_else(|| {
            mismatch(format!(
                "no output named {PROBABILITIES:?} (outputs: {outputs:?})"
            ))
        })?;
        let modality_weights = find(MODALITY_WEIGHTS);
        let output_shape = |index: usize| -> Result<Vec<usize>, ModelError> {
            let outlet = model.output_outlets().map_err(tract_error)?[index];
            let fact = model.outlet_fact(outlet).map_err(tract_error)?;
            fact.shape
                .as_concrete()
                .map(<[usize]>::to_vec)
                .ok_or_else(|| mismatch(format!("output {} has a symbolic shape", outputs[index])))
        };
        let classes = metadata.class_count();
        if output_shape(probabilities)? != [batch, classes] {
            return Err(mismatch(format!(
                "probabilities of shape {:?}, metadata names {classes} classes",
                output_shape(probabilities)?
            )));
        }
        let plan = model.into_runnable().map_err(tract_error)?;
        Ok(Self {
            plan,
            probabilities,
            modality_weights,
            shape: [batch, length, channels],
        })
    }

    pub fn has_modality_weights(&self) -> bool {
        self.modality_weights.is_some()
    }

    /// Runs `windows` (the plan's batch, row-major) into `probabilities` and, if the graph has
    /// them, `modality_weights` (both cleared first).
    pub fn run(
        &self,
        path: &Path,
        windows: &[f32],
        probabilities: &mut Vec<f32>,
        modality_weights: &mut Vec<f32>,
    ) -> Result<(), ModelError> {
        let tract_error = |e: TractError| ModelError::Tract {
            path: path.to_owned(),
            reason: format!("{e:#}"),
        };
        let input = Tensor::from_shape(&self.shape, windows).map_err(tract_error)?;
        let outputs = self.plan.run(tvec!(input.into())).map_err(tract_error)?;
        let copy = |index: usize, into: &mut Vec<f32>| -> Result<(), ModelError> {
            into.clear();
            into.extend(
                outputs[index]
                    .to_plain_array_view::<f32>()
                    .map_err(tract_error)?
                    .iter(),
            );
            Ok(())
        };
        copy(self.probabilities, probabilities)?;
        match self.modality_weights {
            Some(index) => copy(index, modality_weights)?,
            None => modality_weights.clear(),
        }
        Ok(())
    }
}
