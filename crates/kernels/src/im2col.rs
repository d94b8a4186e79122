//! 3x3 convolution (stride 1, zero padding 1, bias) by im2col and the packed GEMM, for the deep, small layers
//! where Winograd's transformed filters (4x the weights) would cost more memory than their few tiles gain.
//! Same interface as [`crate::WinogradConv3x3`].

use rayon::prelude::*;

use crate::KernelError;
use crate::gemm::{COL_ALIGN, MR, PackedLhs, gemm_panels};
use crate::winograd::{Activation, Planes, check_inputs};

/// Output-channel panels per thread aimed at.
const PANELS_PER_THREAD: usize = 2;

/// A 3x3 convolution with its weights packed for the GEMM (`c_out x 9·c_in`).
#[derive(Clone, Debug, PartialEq)]
pub struct GemmConv3x3 {
    c_in: usize,
    weight: PackedLhs,
    bias: Vec<f32>,
}

impl GemmConv3x3 {
    /// From PyTorch's layout: `weight` `[c_out, c_in, 3, 3]` and `bias` `[c_out]`.
    pub fn new(c_in: usize, c_out: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        if c_in == 0 || c_out == 0 || weight.len() != c_out * c_in * 9 || bias.len() != c_out {
            return Err(KernelError::Shape(format!(
                "conv3x3 {c_in} -> {c_out}: weight has {} values (expected {}), bias {}",
                weight.len(),
                c_out * c_in * 9,
                bias.len()
            )));
        }
        let depth = c_in * 9;
        Ok(Self { c_in, weight: PackedLhs::from_fn(c_out, depth, |o, k| weight[o * depth + k]), bias: bias.to_vec() })
    }

    /// Output channels.
    pub fn c_out(&self) -> usize {
        self.weight.rows()
    }

    /// # Shapes
    /// `inputs` `[batch, c_i, height, width]` with `Σ c_i = c_in` → `[batch, c_out, height, width]`
    pub fn forward(
        &self,
        inputs: &[Planes<'_>],
        batch: usize,
        height: usize,
        width: usize,
        activation: Activation,
    ) -> Result<Vec<f32>, KernelError> {
        check_inputs(inputs, self.c_in, batch, height, width)?;
        let (plane, c_out) = (height * width, self.c_out());
        let mut output = vec![0f32; batch * c_out * plane];
        if plane == 0 {
            return Ok(output);
        }
        let np = plane.div_ceil(COL_ALIGN) * COL_ALIGN;
        let panels = c_out.div_ceil(MR);
        let per_task = panels.div_ceil(PANELS_PER_THREAD * rayon::current_num_threads()).max(1);
        for (image, out_image) in output.chunks_mut(c_out * plane).enumerate() {
            // im2col: row (c, ky, kx), column (y, x) = input (c, y + ky - 1, x + kx - 1), zero outside.
            let sources: Vec<&[f32]> = inputs
                .iter()
                .flat_map(|p| (0..p.channels).map(move |c| &p.data[(image * p.channels + c) * plane..][..plane]))
                .collect();
            let mut cols = vec![0f32; self.c_in * 9 * np];
            cols.par_chunks_mut(9 * np).zip(sources.par_iter()).for_each(|(rows, src)| {
                for (k, dst) in rows.chunks_exact_mut(np).enumerate() {
                    let (ky, kx) = (k / 3, k % 3);
                    for (y, d) in dst[..plane].chunks_exact_mut(width).enumerate() {
                        let Some(sy) = (y + ky).checked_sub(1).filter(|&sy| sy < height) else { continue };
                        let s = &src[sy * width..(sy + 1) * width];
                        // d[x] = s[x + kx - 1]: a shifted copy, zero where it falls outside.
                        match kx {
                            0 => d[1..].copy_from_slice(&s[..width - 1]),
                            1 => d.copy_from_slice(s),
                            _ => d[..width - 1].copy_from_slice(&s[1..]),
                        }
                    }
                }
            });
            out_image.par_chunks_mut(per_task * MR * plane).enumerate().for_each_init(Vec::new, |out, (task, dst)| {
                let p0 = task * per_task;
                let range = p0..(p0 + per_task).min(panels);
                let rows = range.len() * MR;
                if out.len() < rows * np {
                    out.resize(rows * np, 0.0);
                }
                gemm_panels(&self.weight, range, &cols, np, np, out, np);
                for (o, d) in dst.chunks_exact_mut(plane).enumerate() {
                    let b = self.bias[p0 * MR + o];
                    for (v, &m) in d.iter_mut().zip(&out[o * np..o * np + plane]) {
                        *v = activation.apply(m + b);
                    }
                }
            });
        }
        Ok(output)
    }
}
