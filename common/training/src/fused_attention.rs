//! Multi-head self-attention with dropout on its weights as one burn operation with its own
//! backward pass, on burn's `flex` CPU backend: the training step's largest cost done in one
//! pass per (window, head) pair instead of a dozen passes over `batch x heads x length x length`
//! tensors (the arithmetic and why: [`crate::attention_kernel`]).
//!
//! ```
//! use burn::nn::DropoutConfig;
//! use burn::prelude::*;
//! use terrain_training::fused_attention::fused_attention;
//!
//! let device = Device::flex().autodiff();
//! // One window of 3 steps, 2 heads of width 2.
//! let q = Tensor::<3>::ones([1, 3, 4], &device).require_grad();
//! let k = Tensor::<3>::ones([1, 3, 4], &device);
//! let v = Tensor::<3>::from_floats([[[1., 2., 3., 4.], [1., 2., 3., 4.], [1., 2., 3., 4.]]], &device);
//! let no_dropout = DropoutConfig::new(0.0).init();
//! let out = fused_attention(q.clone(), k, v, 2, &no_dropout);
//! // Equal scores: each output is the mean of the values.
//! assert_eq!(out.clone().into_data().try_to_vec::<f32>().unwrap(), vec![1., 2., 3., 4.].repeat(3));
//! let gradients = out.sum().backward();
//! assert!(q.grad(&gradients).is_some());
//! ```

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::nn::Dropout;
use burn::prelude::*;
use burn::tensor::{DType, TensorData};

use crate::attention_kernel::{self, AttentionShape};
use crate::dropout::DropoutMask;

/// `softmax(q k^T / sqrt(head width))` per head, dropout on those weights as `dropout` says (on
/// while training, off in evaluation, exactly where burn's own `Dropout` would be), times `v`.
/// `q`, `k`, `v` and the result are `[batch, length, heads x head width]`: the rows of the
/// attention's input projections, heads side by side, as burn's `MultiHeadAttention` splits them.
///
/// Runs on the flex backend only (the one this tool trains on); the mask's seed is drawn from the
/// device's seeded generator, so a seeded run is reproducible.
pub fn fused_attention(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    heads: usize,
    dropout: &Dropout,
) -> Tensor<3> {
    let DropoutMask { keep, seed } = DropoutMask::for_layer(dropout, &q.device());
    Tensor::from_dispatch(Dispatch::fused_attention(
        q.into_dispatch(),
        k.into_dispatch(),
        v.into_dispatch(),
        heads,
        keep,
        seed,
    ))
}

#[backend_extension(Flex, Autodiff)]
pub trait FusedAttentionBackend: Backend {
    /// See [`fused_attention`]; `keep` is the keep probability of the weights (1: no dropout).
    fn fused_attention(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        heads: usize,
        keep: f32,
        seed: u64,
    ) -> FloatTensor<Self>;
}

impl FusedAttentionBackend for Flex {
    fn fused_attention(
        q: FlexTensor,
        k: FlexTensor,
        v: FlexTensor,
        heads: usize,
        keep: f32,
        seed: u64,
    ) -> FlexTensor {
        Forward::run(&q, &k, &v, heads, DropoutMask { keep, seed }).out
    }
}

impl<C: CheckpointStrategy> FusedAttentionBackend for Autodiff<Flex, C> {
    fn fused_attention(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        heads: usize,
        keep: f32,
        seed: u64,
    ) -> FloatTensor<Self> {
        let dropout = DropoutMask { keep, seed };
        let prepared = FusedAttentionBackward
            .prepare::<C>([q.node(), k.node(), v.node()])
            .compute_bound()
            .stateful();
        let (q_in, k_in, v_in) = (
            q.primitive().clone(),
            k.primitive().clone(),
            v.primitive().clone(),
        );
        let forward = Forward::run(&q_in, &k_in, &v_in, heads, dropout);
        match prepared {
            OpsKind::Tracked(prep) => {
                let state = BackwardState {
                    q: q_in,
                    k: k_in,
                    v: v_in,
                    out: forward.out.clone(),
                    lse: forward.lse,
                    shape: forward.shape,
                    dropout,
                };
                prep.finish(state, forward.out)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward.out),
        }
    }
}

/// The forward pass's output and what its backward pass needs.
struct Forward {
    out: FlexTensor,
    lse: Vec<f32>,
    shape: AttentionShape,
}

impl Forward {
    fn run(q: &FlexTensor, k: &FlexTensor, v: &FlexTensor, heads: usize, dropout: DropoutMask) -> Forward {
        let shape = attention_shape(q, heads);
        let (q, k, v) = (contiguous(q), contiguous(k), contiguous(v));
        let mut out = vec![0.0; shape.elements()];
        let mut lse = vec![0.0; shape.rows()];
        attention_kernel::forward(
            shape,
            dropout,
            values(&q),
            values(&k),
            values(&v),
            &mut out,
            &mut lse,
        );
        Forward {
            out: to_tensor(out, shape),
            lse,
            shape,
        }
    }
}

#[derive(Debug)]
struct FusedAttentionBackward;

#[derive(Debug, Clone)]
struct BackwardState {
    q: FlexTensor,
    k: FlexTensor,
    v: FlexTensor,
    out: FlexTensor,
    lse: Vec<f32>,
    shape: AttentionShape,
    dropout: DropoutMask,
}

impl Backward<Flex, 3> for FusedAttentionBackward {
    type State = BackwardState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_q, node_k, node_v] = ops.parents;
        let dout = contiguous(&grads.consume::<Flex>(&ops.node));
        let state = ops.state;
        let (q, k, v, out) = (
            contiguous(&state.q),
            contiguous(&state.k),
            contiguous(&state.v),
            contiguous(&state.out),
        );
        let gradients = attention_kernel::backward(
            state.shape,
            state.dropout,
            values(&q),
            values(&k),
            values(&v),
            values(&out),
            &state.lse,
            values(&dout),
        );
        for (node, gradient) in [
            (node_q, gradients.q),
            (node_k, gradients.k),
            (node_v, gradients.v),
        ] {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, to_tensor(gradient, state.shape));
            }
        }
    }
}

fn attention_shape(q: &FlexTensor, heads: usize) -> AttentionShape {
    let dims = q.layout().shape().clone();
    assert!(
        dims.num_dims() == 3 && heads > 0 && dims[2].is_multiple_of(heads),
        "fused attention: expected [batch, length, heads x head width] with {heads} heads, got {dims:?}"
    );
    assert_eq!(q.dtype(), DType::F32, "fused attention: f32 tensors only");
    AttentionShape {
        batch: dims[0],
        length: dims[1],
        heads,
        head_width: dims[2] / heads,
    }
}

/// `tensor` itself when its values are one contiguous f32 run, else a contiguous copy.
pub(crate) fn contiguous(tensor: &FlexTensor) -> FlexTensor {
    if tensor.as_slice::<f32>().is_some() {
        tensor.clone()
    } else {
        tensor.to_contiguous()
    }
}

/// The values of a tensor made contiguous by [`contiguous`].
pub(crate) fn values(tensor: &FlexTensor) -> &[f32] {
    tensor
        .as_slice::<f32>()
        .expect("a contiguous f32 tensor (made so by `contiguous`)")
}

fn to_tensor(values: Vec<f32>, shape: AttentionShape) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(
        values,
        [shape.batch, shape.length, shape.width()],
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::DropoutConfig;
    use burn::tensor::Distribution;
    use burn::tensor::activation::softmax;

    /// burn's own composition of the same attention (what `MultiHeadAttention` computes).
    fn composed(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, heads: usize) -> Tensor<3> {
        let [batch, length, width] = q.dims();
        let split = |x: Tensor<3>| x.reshape([batch, length, heads, width / heads]).swap_dims(1, 2);
        let scores = split(q)
            .matmul(split(k).transpose())
            .div_scalar(((width / heads) as f32).sqrt());
        softmax(scores, 3)
            .matmul(split(v))
            .swap_dims(1, 2)
            .reshape([batch, length, width])
    }

    fn random(shape: [usize; 3], device: &Device) -> Tensor<3> {
        Tensor::random(shape, Distribution::Normal(0.0, 1.0), device).require_grad()
    }

    #[test]
    fn equals_burns_composition_forward_and_backward_without_dropout() {
        let device = Device::flex().autodiff();
        device.seed(3);
        // 19 steps: not a multiple of the vector width; 2 heads of 8.
        let shape = [3, 19, 16];
        let (q, k, v) = (
            random(shape, &device),
            random(shape, &device),
            random(shape, &device),
        );
        let weights = Tensor::<3>::random(shape, Distribution::Normal(0.0, 1.0), &device);
        let none = DropoutConfig::new(0.0).init();
        let fused = fused_attention(q.clone(), k.clone(), v.clone(), 2, &none);
        let reference = composed(q.clone(), k.clone(), v.clone(), 2);
        fused.clone().into_data().assert_approx_eq::<f32>(
            &reference.clone().into_data(),
            burn::tensor::Tolerance::absolute(1e-5),
        );
        let fused_grads = (fused * weights.clone()).sum().backward();
        let reference_grads = (reference * weights).sum().backward();
        for (name, x) in [("q", &q), ("k", &k), ("v", &v)] {
            let (a, b) = (x.grad(&fused_grads).unwrap(), x.grad(&reference_grads).unwrap());
            let largest = (a - b).abs().max().into_scalar::<f32>();
            assert!(largest < 1e-4, "gradient of {name} differs by {largest}");
        }
    }

    #[test]
    fn dropout_only_while_training_and_reproducible_from_the_step_seed() {
        let device = Device::flex().autodiff();
        let shape = [2, 32, 16];
        device.seed(5);
        let (q, k, v) = (
            random(shape, &device),
            random(shape, &device),
            random(shape, &device),
        );
        let dropout = DropoutConfig::new(0.5).init();
        let run = |seed: u64| {
            crate::dropout::seed_dropout_step(seed, 0);
            fused_attention(q.clone(), k.clone(), v.clone(), 4, &dropout)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        let without = fused_attention(
            q.clone(),
            k.clone(),
            v.clone(),
            4,
            &DropoutConfig::new(0.0).init(),
        )
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
        assert_eq!(run(9), run(9), "same step seed, same mask");
        assert_ne!(run(9), run(10), "another seed, another mask");
        assert_ne!(run(9), without, "dropout changes the output while training");
        // Evaluation (no autodiff, as `model.valid()` runs): no dropout.
        let inner = Device::flex();
        let evaluated = fused_attention(
            Tensor::from_data(q.into_data(), &inner),
            Tensor::from_data(k.into_data(), &inner),
            Tensor::from_data(v.into_data(), &inner),
            4,
            &dropout,
        )
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
        assert_eq!(evaluated, without);
    }
}
