//! GELU in its exact form, `x / 2 (1 + erf(x / sqrt 2))`, as one burn operation with its own
//! backward pass on flex, in vectors (the inference engine's erf and exp).
//!
//! Why: flex computes both GELU passes with a scalar libm `erf` per element, 12 % of a HAPTR2
//! training step once the attention was fused (profiled); the feed-forward layers' GELU sees
//! `batch x length x 128` values per layer, forward and backward.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::prelude::*;
use burn::tensor::{DType, TensorData};
use pulp::{Simd, WithSimd};
use terrain_inference::native::{Isa, erf, exp, gelu as gelu_vector};

use crate::fused_attention::{contiguous, values};

/// `x / 2 (1 + erf(x / sqrt 2))` elementwise (burn's `gelu`, on the flex backend).
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(Dispatch::fused_gelu(x.into_dispatch()))
}

#[backend_extension(Flex, Autodiff)]
pub trait FusedGeluBackend: Backend {
    /// See [`gelu`].
    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self>;
}

impl FusedGeluBackend for Flex {
    fn fused_gelu(x: FlexTensor) -> FlexTensor {
        map(&x, None, Pass::Forward)
    }
}

impl<C: CheckpointStrategy> FusedGeluBackend for Autodiff<Flex, C> {
    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let prepared = GeluBackward.prepare::<C>([x.node()]).compute_bound().stateful();
        let input = x.primitive().clone();
        let output = map(&input, None, Pass::Forward);
        match prepared {
            OpsKind::Tracked(prep) => prep.finish(input, output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        }
    }
}

#[derive(Debug)]
struct GeluBackward;

impl Backward<Flex, 1> for GeluBackward {
    /// The input.
    type State = FlexTensor;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        if let Some(node) = node {
            grads.register::<Flex>(node.id, map(&ops.state, Some(&grad), Pass::Backward));
        }
    }
}

#[derive(Clone, Copy)]
enum Pass {
    /// `gelu(x)`
    Forward,
    /// `grad * gelu'(x)`, `gelu'(x) = (1 + erf(x / sqrt 2)) / 2 + x e^(-x^2 / 2) / sqrt(2 pi)`
    Backward,
}

/// One pass over `x` (and `grad` for the backward pass), into a new tensor of `x`'s shape.
fn map(x: &FlexTensor, grad: Option<&FlexTensor>, pass: Pass) -> FlexTensor {
    assert_eq!(x.dtype(), DType::F32, "fused GELU: f32 tensors only");
    let x = contiguous(x);
    let grad = grad.map(contiguous);
    let mut out = vec![0.0; values(&x).len()];
    Isa::detect().run(Elementwise {
        x: values(&x),
        grad: grad.as_ref().map(values),
        out: &mut out,
        pass,
    });
    FlexTensor::from_data(TensorData::new(out, x.layout().shape().clone()))
}

struct Elementwise<'a> {
    x: &'a [f32],
    grad: Option<&'a [f32]>,
    out: &'a mut [f32],
    pass: Pass,
}

impl WithSimd for Elementwise<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let lanes = std::mem::size_of::<S::f32s>() / 4;
        let whole = self.x.len() / lanes * lanes;
        let grad = self.grad.unwrap_or(self.x);
        let (x, _) = S::as_simd_f32s(&self.x[..whole]);
        let (g, _) = S::as_simd_f32s(&grad[..whole]);
        let (out, _) = S::as_mut_simd_f32s(&mut self.out[..whole]);
        for ((o, &x), &g) in out.iter_mut().zip(x).zip(g) {
            *o = value(s, self.pass, x, g);
        }
        // The tail shorter than a vector, one lane at a time with the same arithmetic.
        let scalar = pulp::Scalar::new();
        for i in whole..self.x.len() {
            self.out[i] = value(scalar, self.pass, self.x[i], grad[i]);
        }
    }
}

#[inline(always)]
fn value<S: Simd>(s: S, pass: Pass, x: S::f32s, grad: S::f32s) -> S::f32s {
    match pass {
        Pass::Forward => gelu_vector(s, x),
        Pass::Backward => {
            let half = s.splat_f32s(0.5);
            let cdf = s.mul_f32s(
                half,
                s.add_f32s(
                    s.splat_f32s(1.0),
                    erf(s, s.mul_f32s(x, s.splat_f32s(std::f32::consts::FRAC_1_SQRT_2))),
                ),
            );
            let density = s.mul_f32s(
                exp(s, s.neg_f32s(s.mul_f32s(half, s.mul_f32s(x, x)))),
                s.splat_f32s(0.398_942_3),
            );
            s.mul_f32s(grad, s.mul_add_e_f32s(x, density, cdf))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn equals_burns_gelu_forward_and_backward() {
        let device = Device::flex().autodiff();
        device.seed(4);
        // 1001 values: whole vectors and a tail at every width; magnitudes up to about 8.
        let x = Tensor::<2>::random([7, 143], Distribution::Normal(0.0, 3.0), &device).require_grad();
        let weights = Tensor::<2>::random([7, 143], Distribution::Normal(0.0, 1.0), &device);
        let ours = gelu(x.clone());
        let burns = burn::tensor::activation::gelu(x.clone());
        let largest = (ours.clone() - burns.clone()).abs().max().into_scalar::<f32>();
        assert!(largest < 1e-5, "forward differs by {largest}");
        let (a, b) = (
            x.grad(&(ours * weights.clone()).sum().backward()).unwrap(),
            x.grad(&(burns * weights).sum().backward()).unwrap(),
        );
        let largest = (a - b).abs().max().into_scalar::<f32>();
        assert!(largest < 1e-5, "gradient differs by {largest}");
    }
}
