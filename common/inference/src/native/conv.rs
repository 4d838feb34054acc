//! A 1-D convolution over time, as the TCN and the CNN-RNN use it: rows of a time-major
//! `length x inputs` buffer gathered tap by tap into a `length x (kernel x inputs)` buffer
//! (im2col), then one product with [`affine`]. At these sizes (at most 160 steps, 64 channels,
//! kernel 3) the gathered buffer stays in L2 and the product runs at the kernel's full rate.

use pulp::Simd;

use super::kernels::affine;
use super::weights::Linear;

/// ONNX's `Conv` on one window, with its weight rearranged for the product.
#[derive(Debug, Clone, PartialEq)]
pub struct Conv1d {
    pub inputs: usize,
    /// Values per step of the input buffer: `inputs`, or more where the channels before were
    /// widened (the extra ones are zero and are not gathered).
    pub row_stride: usize,
    pub kernel: usize,
    pub dilation: usize,
    /// Zeros before the first step and after the last.
    pub pads: [usize; 2],
    /// `(kernel x inputs) x outputs`: row `j * inputs + i` weights tap `j` of input `i`.
    pub product: Linear,
}

impl Conv1d {
    /// From ONNX's weight `[outputs, inputs, kernel]` and bias `[outputs]`.
    pub fn from_onnx(
        dims: [usize; 3],
        weight: &[f32],
        bias: Vec<f32>,
        dilation: usize,
        pads: [usize; 2],
    ) -> Self {
        let [outputs, inputs, kernel] = dims;
        let mut rearranged = vec![0f32; weight.len()];
        for o in 0..outputs {
            for i in 0..inputs {
                for j in 0..kernel {
                    rearranged[(j * inputs + i) * outputs + o] = weight[(o * inputs + i) * kernel + j];
                }
            }
        }
        Self {
            inputs,
            row_stride: inputs,
            kernel,
            dilation,
            pads,
            product: Linear {
                inputs: kernel * inputs,
                weight: rearranged,
                bias,
            },
        }
    }

    pub fn outputs(&self) -> usize {
        self.product.outputs()
    }

    /// The same convolution on input steps of `row_stride` values (at least its inputs) to
    /// `outputs` channels (at least its own), the new output channels zero: widths that fill
    /// whole vectors. A gathering convolution still gathers only its real inputs; a 1x1 one
    /// takes the rows as they are, so the extra inputs get zero weights.
    pub fn widened(&self, row_stride: usize, outputs: usize) -> Conv1d {
        if self.pointwise() {
            Conv1d {
                inputs: row_stride,
                row_stride,
                product: self.product.widened(row_stride, |r| r, outputs),
                ..self.clone()
            }
        } else {
            Conv1d {
                row_stride,
                product: self.product.widened(self.product.inputs, |r| r, outputs),
                ..self.clone()
            }
        }
    }

    /// Steps out for `length` steps in; `None` when the kernel does not fit.
    pub fn output_length(&self, length: usize) -> Option<usize> {
        (length + self.pads[0] + self.pads[1]).checked_sub(self.dilation * (self.kernel - 1))
    }

    /// Whether the product can take the input rows as they are (a 1x1 convolution).
    fn pointwise(&self) -> bool {
        self.kernel == 1 && self.pads == [0, 0]
    }

    /// Values of the gathered buffer [`Conv1d::apply`] needs for `length` steps.
    pub fn columns_len(&self, length: usize) -> usize {
        if self.pointwise() {
            0
        } else {
            self.output_length(length).unwrap_or(0) * self.product.inputs
        }
    }

    /// `x` (`length x row_stride`) to `out` (`output_length x outputs`); `columns` holds
    /// [`Conv1d::columns_len`] values.
    #[inline(always)]
    pub fn apply<S: Simd>(&self, s: S, x: &[f32], columns: &mut [f32], out: &mut [f32]) {
        if self.pointwise() {
            return affine(s, x, &self.product, out);
        }
        let (inputs, stride) = (self.inputs, self.row_stride);
        let length = x.len() / stride;
        let steps = out.len() / self.outputs();
        let width = self.product.inputs;
        for (t, row) in columns[..steps * width].chunks_exact_mut(width).enumerate() {
            for (j, tap) in row.chunks_exact_mut(inputs).enumerate() {
                // Output step t reads input step t + j d - pad, zero outside the window.
                match (t + j * self.dilation).checked_sub(self.pads[0]) {
                    Some(source) if source < length => {
                        tap.copy_from_slice(&x[source * stride..source * stride + inputs])
                    }
                    _ => tap.fill(0.0),
                }
            }
        }
        affine(s, &columns[..steps * width], &self.product, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hand_checked_dilated_causal_convolution() {
        // Two inputs, one output, kernel 2, dilation 2, two zeros before (causal): output t
        // is w0 . x[t - 2] + w1 . x[t] + b. ONNX weight [1, 2, 2] = [[w(i0,j0), w(i0,j1)],
        // [w(i1,j0), w(i1,j1)]].
        let conv = Conv1d::from_onnx([1, 2, 2], &[1.0, 10.0, 100.0, 1000.0], vec![0.5], 2, [2, 0]);
        assert_eq!(conv.output_length(4), Some(4));
        // x rows (time-major): [1, 2], [3, 4], [5, 6], [7, 8].
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let mut columns = vec![f32::NAN; conv.columns_len(4)];
        let mut out = [f32::NAN; 4];
        conv.apply(pulp::Scalar::new(), &x, &mut columns, &mut out);
        // t = 0: no x[-2]; 10 * 1 + 1000 * 2 + 0.5. t = 2: 1 * 1 + 100 * 2 + 10 * 5 + 1000 * 6.
        assert_eq!(out, [2010.5, 4030.5, 6251.5, 8473.5]);
    }

    #[test]
    fn same_padding_keeps_the_length_and_reads_zeros_at_both_ends() {
        // One input, one output, kernel 3 (weights 1, 2, 3), one zero each side.
        let conv = Conv1d::from_onnx([1, 1, 3], &[1.0, 2.0, 3.0], vec![0.0], 1, [1, 1]);
        let x = [1.0, 2.0, 3.0];
        let mut columns = vec![f32::NAN; conv.columns_len(3)];
        let mut out = [f32::NAN; 3];
        conv.apply(pulp::Scalar::new(), &x, &mut columns, &mut out);
        assert_eq!(out, [2.0 + 6.0, 1.0 + 4.0 + 9.0, 2.0 + 6.0]);
    }

    #[test]
    fn a_widened_convolution_gives_the_same_outputs_and_zeros_beyond() {
        // Three inputs to five outputs, widened to steps of 4 values and 8 outputs: kernel 2,
        // dilation 2, causal (gathered), and a 1x1 skip (the rows as they are).
        let weight = |taps: usize| -> Vec<f32> {
            (0..5 * 3 * taps)
                .map(|i| ((i * 7 % 11) as f32 - 5.0) / 4.0)
                .collect()
        };
        let bias: Vec<f32> = (0..5).map(|o| o as f32 - 2.0).collect();
        let convs = [
            Conv1d::from_onnx([5, 3, 2], &weight(2), bias.clone(), 2, [2, 0]),
            Conv1d::from_onnx([5, 3, 1], &weight(1), bias, 1, [0, 0]),
        ];
        let length = 6;
        let x: Vec<f32> = (0..length * 3)
            .map(|i| ((i * 5 % 13) as f32 - 6.0) / 3.0)
            .collect();
        // The same rows with a fourth value, zero as a widened channel is.
        let x_wide: Vec<f32> = x.chunks(3).flat_map(|r| [r[0], r[1], r[2], 0.0]).collect();
        for conv in convs {
            let wide = conv.widened(4, 8);
            let (mut out, mut out_wide) = (vec![0f32; length * 5], vec![f32::NAN; length * 8]);
            let mut columns = vec![0.0; conv.columns_len(length)];
            conv.apply(pulp::Scalar::new(), &x, &mut columns, &mut out);
            let mut columns = vec![0.0; wide.columns_len(length)];
            wide.apply(pulp::Scalar::new(), &x_wide, &mut columns, &mut out_wide);
            for (row, wide_row) in out.chunks(5).zip(out_wide.chunks(8)) {
                assert_eq!(row, &wide_row[..5]);
                assert_eq!(wide_row[5..], [0.0; 3]);
            }
        }
    }
}
