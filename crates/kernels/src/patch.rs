//! The mViT's patch embedding: a `P x P` convolution with stride `P` (no padding, bias), as a GEMM over the
//! patches, with its im2col built a few channels at a time so that the block stays in L2 and is reused (the whole
//! im2col of a 48x240x320 input would be 14.7 MB written to fresh memory).

use crate::KernelError;
use crate::gemm::{COL_ALIGN, PackedLhs, gemm_depth};

/// Bytes of im2col rows per block (a few channels' `P·P` rows over all patches).
const BLOCK_BYTES: usize = 1 << 20;

/// A `patch x patch` convolution with stride `patch`.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchEmbed {
    /// `[c_out][c_in·P·P]`, packed.
    weight: PackedLhs,
    bias: Vec<f32>,
    c_in: usize,
    patch: usize,
}

impl PatchEmbed {
    /// From PyTorch's layout: `weight` `[c_out, c_in, P, P]` and `bias` `[c_out]`.
    pub fn new(c_in: usize, c_out: usize, patch: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        let k = c_in * patch * patch;
        if k == 0 || c_out == 0 || weight.len() != c_out * k || bias.len() != c_out {
            return Err(KernelError::Shape(format!(
                "patch embedding {c_in} -> {c_out} ({patch}x{patch}): weight {} values, bias {}",
                weight.len(),
                bias.len()
            )));
        }
        Ok(Self { weight: PackedLhs::from_fn(c_out, k, |o, i| weight[o * k + i]), bias: bias.to_vec(), c_in, patch })
    }

    /// # Shapes
    /// `[batch, c_in, h, w]` → `[batch, c_out, h / P, w / P]` (rows and columns past the last whole patch unused)
    pub fn forward(&self, x: &[f32], batch: usize, h: usize, w: usize) -> Result<Vec<f32>, KernelError> {
        let (c_in, p) = (self.c_in, self.patch);
        let (ph, pw) = (h / p, w / p);
        let patches = ph * pw;
        if x.len() != batch * c_in * h * w || patches == 0 {
            return Err(KernelError::Shape(format!(
                "patch embedding input has {} values for {batch}x{c_in}x{h}x{w} ({p}x{p} patches)",
                x.len()
            )));
        }
        let c_out = self.bias.len();
        let ld = patches.div_ceil(COL_ALIGN) * COL_ALIGN;
        let rows_per_channel = p * p;
        let block_channels = (BLOCK_BYTES / (rows_per_channel * ld * 4)).clamp(1, c_in);
        let mut acc = vec![0f32; self.weight.padded_rows() * ld];
        let mut cols = vec![0f32; block_channels * rows_per_channel * ld];
        let mut out = Vec::with_capacity(batch * c_out * patches);
        for image in x.chunks_exact(c_in * h * w) {
            for c0 in (0..c_in).step_by(block_channels) {
                let channels = c0..(c0 + block_channels).min(c_in);
                // cols[(c, ky, kx)][(py, px)] = x[c][P·py + ky][P·px + kx], written in order.
                let rows = cols.chunks_exact_mut(ld);
                let keys = channels.clone().flat_map(|c| (0..rows_per_channel).map(move |k| (c, k / p, k % p)));
                for (dst, (c, ky, kx)) in rows.zip(keys) {
                    let plane = &image[c * h * w..(c + 1) * h * w];
                    let mut dst = dst.iter_mut();
                    for py in 0..ph {
                        let row = &plane[(p * py + ky) * w + kx..];
                        // The finite side first, so that `dst` is not advanced past the row.
                        for (&v, d) in row.iter().step_by(p).take(pw).zip(dst.by_ref()) {
                            *d = v;
                        }
                    }
                }
                let depth = channels.start * rows_per_channel..channels.end * rows_per_channel;
                gemm_depth(&self.weight, depth, c0 > 0, &cols, ld, patches, &mut acc, ld);
            }
            for (row, &b) in acc.chunks_exact(ld).zip(&self.bias) {
                out.extend(row[..patches].iter().map(|&v| v + b));
            }
        }
        Ok(out)
    }
}
