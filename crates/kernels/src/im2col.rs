//! 3x3 convolution (stride 1, zero padding 1, bias) by im2col and the packed GEMM, for the deep, small layers
//! where Winograd's transformed filters (4x the weights) would cost more memory than their few tiles gain.
//! Same interface as [`crate::WinogradConv3x3`].

use rayon::prelude::*;

use crate::KernelError;
use crate::gemm::COL_ALIGN;
use crate::mobilenet::Pointwise;
use crate::winograd::{Activation, Planes, check_inputs};

/// A 3x3 convolution as a 1x1 convolution over the im2col rows (`c_out x 9·c_in`).
#[derive(Clone, Debug, PartialEq)]
pub struct GemmConv3x3 {
    c_in: usize,
    conv: Pointwise,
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
        Ok(Self { c_in, conv: Pointwise::new(c_in * 9, c_out, weight, bias, false)? })
    }

    /// Output channels.
    pub fn c_out(&self) -> usize {
        self.conv.c_out()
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
            // The GEMM runs over the padded width (zero columns) and keeps the image's pixels.
            self.conv.forward_image(&cols, np, np, out_image, |v| activation.apply(v));
        }
        Ok(output)
    }
}
