//! The mViT's patch embedding: a `P x P` convolution with stride `P` (no padding, bias), as a GEMM over the
//! patches, with its im2col built a few channels at a time so that the block stays in L2 and is reused (the whole
//! im2col of a 48x240x320 input would be 14.7 MB written to fresh memory).

use rayon::prelude::*;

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
    ///
    /// The rows of patches are split into one band per thread of the current rayon pool (the patches of a band
    /// read only its rows of the input); each output value is the same sum in the same order whatever the split.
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
        let bands = rayon::current_num_threads().clamp(1, ph);
        let band_rows = ph.div_ceil(bands);
        let starts: Vec<usize> = (0..ph).step_by(band_rows).collect();
        let mut out = vec![0f32; batch * c_out * patches];
        for (image, out_image) in x.chunks_exact(c_in * h * w).zip(out.chunks_exact_mut(c_out * patches)) {
            let results: Vec<Vec<f32>> =
                starts.par_iter().map(|&py0| self.band(image, h, w, py0..(py0 + band_rows).min(ph))).collect();
            // Band results are `[c_out][its patches]`; its patches are contiguous in each output plane.
            for (&py0, band) in starts.iter().zip(&results) {
                let band_patches = band.len() / c_out;
                for (plane, values) in out_image.chunks_exact_mut(patches).zip(band.chunks_exact(band_patches)) {
                    plane[py0 * pw..][..band_patches].copy_from_slice(values);
                }
            }
        }
        Ok(out)
    }

    /// The patches of the patch rows `rows` of one image `[c_in, h, w]`, as `[c_out][rows.len() · (w / P)]`.
    fn band(&self, image: &[f32], h: usize, w: usize, rows: std::ops::Range<usize>) -> Vec<f32> {
        let (c_in, p) = (self.c_in, self.patch);
        let pw = w / p;
        let patches = rows.len() * pw;
        let c_out = self.bias.len();
        let ld = patches.div_ceil(COL_ALIGN) * COL_ALIGN;
        let rows_per_channel = p * p;
        let block_channels = (BLOCK_BYTES / (rows_per_channel * ld * 4)).clamp(1, c_in);
        let mut acc = vec![0f32; self.weight.padded_rows() * ld];
        let mut cols = vec![0f32; block_channels * rows_per_channel * ld];
        for c0 in (0..c_in).step_by(block_channels) {
            let channels = c0..(c0 + block_channels).min(c_in);
            im2col(image, (h, w), p, channels.clone(), rows.clone(), &mut cols, ld);
            let depth = channels.start * rows_per_channel..channels.end * rows_per_channel;
            gemm_depth(&self.weight, depth, c0 > 0, &cols, ld, patches, &mut acc, ld);
        }
        let mut out = Vec::with_capacity(c_out * patches);
        for (row, &b) in acc.chunks_exact(ld).zip(&self.bias) {
            out.extend(row[..patches].iter().map(|&v| v + b));
        }
        out
    }
}

/// The im2col of the patch rows `rows` and `channels` of one image: `cols[(c, ky, kx)][(py, px)] =
/// image[c][P·py + ky][P·px + kx]` (rows relative to `channels.start` and `rows.start`, `ld` apart). Each input
/// row is split by column position in the patch (column mod P); for P = 16 on AVX-512 that is a 16x16 transpose
/// in registers per 16 patches, where the strided gather moved one value at a time.
fn im2col(
    image: &[f32],
    (h, w): (usize, usize),
    p: usize,
    channels: std::ops::Range<usize>,
    rows: std::ops::Range<usize>,
    cols: &mut [f32],
    ld: usize,
) {
    let op = Im2col { image, h, w, p, channels, rows, cols, ld };
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    if let Some(simd) = pulp::x86::V4::try_new().filter(|_| p == crate::avx512::QUADS) {
        return pulp::Simd::vectorize(simd, Sixteen(op, simd));
    }
    op.run(|_, _, _| 0);
}

/// The arguments of [`im2col`].
struct Im2col<'a> {
    image: &'a [f32],
    h: usize,
    w: usize,
    p: usize,
    channels: std::ops::Range<usize>,
    rows: std::ops::Range<usize>,
    cols: &'a mut [f32],
    ld: usize,
}

impl Im2col<'_> {
    /// The im2col, with `split(src, block, col0)` doing a leading part of each input row's patches (returning
    /// how many) and the plain loop the rest.
    #[inline(always)]
    fn run(self, mut split: impl FnMut(&[f32], &mut [f32], usize) -> usize) {
        let Self { image, h, w, p, channels, rows, cols, ld } = self;
        let pw = w / p;
        for c in channels.clone() {
            let plane = &image[c * h * w..(c + 1) * h * w];
            for ky in 0..p {
                // The P rows (c, ky, 0..P).
                let block = &mut cols[((c - channels.start) * p + ky) * p * ld..];
                for (i, py) in rows.clone().enumerate() {
                    let src = &plane[(p * py + ky) * w..][..p * pw];
                    let col0 = i * pw;
                    let done = split(src, block, col0);
                    for (px, patch) in src.chunks_exact(p).enumerate().skip(done) {
                        for (kx, &v) in patch.iter().enumerate() {
                            block[kx * ld + col0 + px] = v;
                        }
                    }
                }
            }
        }
    }
}

/// [`Im2col`] for 16x16 patches with AVX-512's transposes.
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
struct Sixteen<'a>(Im2col<'a>, pulp::x86::V4);

#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
impl pulp::WithSimd for Sixteen<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        use crate::avx512::{QUADS, split_sixteen};
        let Self(op, simd) = self;
        let ld = op.ld;
        op.run(|src, block, col0| {
            let mut done = 0;
            for group in src.chunks_exact(QUADS * QUADS) {
                split_sixteen(simd, group, &mut block[col0 + done..], ld);
                done += QUADS;
            }
            done
        });
    }
}
