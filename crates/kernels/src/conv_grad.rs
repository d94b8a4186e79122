//! The gradients of the 3x3 convolution (stride 1, zero padding 1) for training, by the packed GEMM.
//!
//! * Input gradient: the convolution of the output gradient with the filters transposed (`c_in` ↔ `c_out`) and
//!   rotated by 180°, again a 3x3 stride-1 convolution with padding 1, so [`crate::WinogradConv3x3`] or
//!   [`crate::Winograd2x2Conv3x3`] computes it from [`input_grad_weights`].
//! * Weight gradient ([`conv3x3_weight_grad`]): `dW[o][c][ky][kx] = Σ_n Σ_(y,x) dY[n][o][y][x] ·
//!   X[n][c][y + ky - 1][x + kx - 1]`. Per block of image rows, the input is transposed once to channels-last
//!   with a zero border, and the output gradient is packed with two zero columns per row; the border makes
//!   every tap `(ky, kx)` one uniform shift of the pixel index, so each tap is one GEMM
//!   (`c_out x pixels` times `pixels x c_in`) over the same packed operand, without an im2col buffer 9x the input.
//! * The 1x1 convolution's weight gradient ([`conv1x1_weight_grad`]): the same product with the one tap.

use rayon::prelude::*;

use crate::KernelError;
use crate::gemm::{COL_ALIGN, MR, PackedLhs, gemm_accumulate};
use crate::winograd::{Planes, check_inputs};

/// Taps of a 3x3 filter.
const TAPS: usize = 9;
/// Padded pixels (rows x (width + 2)) per block of the weight gradient: the GEMMs' shared dimension.
const BLOCK_PIXELS: usize = 1024;

/// The filters `[c_in, c_out, 3, 3]` of the convolution that maps the output gradient to the input gradient:
/// `w'[c][o][ky][kx] = w[o][c][2 - ky][2 - kx]`, from PyTorch's layout `weight` `[c_out, c_in, 3, 3]`.
pub fn input_grad_weights(weight: &[f32], c_in: usize, c_out: usize) -> Result<Vec<f32>, KernelError> {
    if weight.len() != c_out * c_in * TAPS {
        return Err(KernelError::Shape(format!(
            "conv3x3 {c_in} -> {c_out}: weight has {} values (expected {})",
            weight.len(),
            c_out * c_in * TAPS
        )));
    }
    let mut flipped = crate::buffers::for_overwrite(weight.len());
    flipped.par_chunks_exact_mut((c_out * TAPS).max(1)).enumerate().for_each(|(c, for_c)| {
        for (o, dst) in for_c.chunks_exact_mut(TAPS).enumerate() {
            let filter = &weight[(o * c_in + c) * TAPS..][..TAPS];
            for (t, v) in dst.iter_mut().enumerate() {
                *v = filter[TAPS - 1 - t];
            }
        }
    });
    Ok(flipped)
}

/// The bias gradient: `db[o] = Σ_n Σ_p dY[n][o][p]`, from `grad` `[batch, c_out, plane]`.
pub fn bias_grad(grad: &[f32], c_out: usize, batch: usize, plane: usize) -> Result<Vec<f32>, KernelError> {
    if grad.len() != batch * c_out * plane {
        return Err(KernelError::Shape(format!(
            "bias gradient: {} values, expected {batch}x{c_out}x{plane}",
            grad.len()
        )));
    }
    // Each plane summed on its own (in parallel), then the planes of a channel in image order: the same sums
    // in the same order as one serial pass.
    let plane_sums: Vec<f64> = grad
        .par_chunks_exact(plane.max(1))
        .take(batch * c_out)
        .map(|values| values.iter().map(|&v| f64::from(v)).sum::<f64>())
        .collect();
    let mut out = vec![0f64; c_out];
    for (index, sum) in plane_sums.into_iter().enumerate() {
        out[index % c_out] += sum;
    }
    Ok(out.into_iter().map(|v| v as f32).collect())
}

/// `Σ` over the blocks `0..blocks` of what `block` accumulates into a `size`-value sum, the blocks in parallel:
/// `block(state, index)` adds block `index` into `state.0` (its second part is the block's scratch) and returns it.
fn summed_blocks(
    blocks: usize,
    size: usize,
    block: impl Fn((Vec<f32>, Vec<f32>), usize) -> (Vec<f32>, Vec<f32>) + Send + Sync,
) -> Vec<f32> {
    (0..blocks).into_par_iter().fold(|| (vec![0f32; size], Vec::new()), block).map(|(acc, _)| acc).reduce(
        || vec![0f32; size],
        |mut a, b| {
            a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
            a
        },
    )
}

/// Pixels and channels per tile of [`transpose_row`].
const TILE: usize = 16;

/// Writes image row `offset .. offset + width` of `channels` planes (of `plane` values each) into `dst`
/// channels-last: pixel `x`, channel `c` at `dst[x·ncols + c0 + c]`. Tiles of [`TILE`] channels x [`TILE`]
/// pixels, so that reads and writes both go along cache lines.
#[allow(clippy::too_many_arguments)]
fn transpose_row(
    planes: &[f32],
    channels: usize,
    plane: usize,
    offset: usize,
    width: usize,
    dst: &mut [f32],
    ncols: usize,
    c0: usize,
) {
    for cb in (0..channels).step_by(TILE) {
        let cn = TILE.min(channels - cb);
        for xb in (0..width).step_by(TILE) {
            let xn = TILE.min(width - xb);
            for c in cb..cb + cn {
                let src = &planes[c * plane + offset + xb..][..xn];
                for (x, &v) in src.iter().enumerate() {
                    dst[(xb + x) * ncols + c0 + c] = v;
                }
            }
        }
    }
}

/// The weight gradient `[c_out, c_in, 3, 3]` of a 3x3 convolution (stride 1, zero padding 1) whose input is the
/// channel concatenation of `inputs` and whose output gradient is `grad`.
///
/// # Shapes
/// `inputs` `[batch, c_i, height, width]` with `Σ c_i = c_in`, `grad` `[batch, c_out, height, width]` →
/// `[c_out, c_in, 3, 3]`
pub fn conv3x3_weight_grad(
    inputs: &[Planes<'_>],
    grad: &[f32],
    c_out: usize,
    batch: usize,
    height: usize,
    width: usize,
) -> Result<Vec<f32>, KernelError> {
    let c_in: usize = inputs.iter().map(|p| p.channels).sum();
    check_inputs(inputs, c_in, batch, height, width)?;
    let plane = height * width;
    if grad.len() != batch * c_out * plane || c_out == 0 || c_in == 0 {
        return Err(KernelError::Shape(format!(
            "weight gradient: output gradient has {} values, expected {batch}x{c_out}x{height}x{width} \
             ({c_in} input channels)",
            grad.len()
        )));
    }
    if plane == 0 || batch == 0 {
        return Ok(vec![0.0; c_out * c_in * TAPS]);
    }
    let padded_width = width + 2;
    let rows_per_block = (BLOCK_PIXELS / padded_width).clamp(1, height);
    let blocks_per_image = height.div_ceil(rows_per_block);
    let ncols = c_in.div_ceil(COL_ALIGN) * COL_ALIGN;
    let kp = c_out.div_ceil(MR) * MR;
    let tap_size = kp * ncols;
    let block = |(mut acc, mut xt): (Vec<f32>, Vec<f32>), index: usize| {
        let (image, y0) = (index / blocks_per_image, (index % blocks_per_image) * rows_per_block);
        let rows = rows_per_block.min(height - y0);
        let depth = rows * padded_width;
        // dY of the block with two zero columns per row: depth index (y - y0)·(width + 2) + x + 1.
        let mut a = PackedLhs::zeros(c_out, depth);
        for o in 0..c_out {
            let rows_of_o = &grad[(image * c_out + o) * plane + y0 * width..][..rows * width];
            for (r, row) in rows_of_o.chunks_exact(width).enumerate() {
                a.fill_row(o, r * padded_width + 1, row);
            }
        }
        // X channels-last over rows y0 - 1 ..= y0 + rows with a zero border, shifted by one pixel: input pixel
        // (y, x) is row 1 + (y - y0 + 1)·(width + 2) + x + 1, so tap (ky, kx) of depth index d reads row
        // d + ky·(width + 2) + kx.
        let xt_rows = (rows + 2) * padded_width + 2;
        xt.clear();
        xt.resize(xt_rows * ncols, 0.0);
        let mut c0 = 0;
        for p in inputs {
            let planes = &p.data[image * p.channels * plane..][..p.channels * plane];
            for r in 0..rows + 2 {
                let Some(y) = (y0 + r).checked_sub(1).filter(|&y| y < height) else { continue };
                let dst = &mut xt[(1 + r * padded_width + 1) * ncols..][..width * ncols];
                transpose_row(planes, p.channels, plane, y * width, width, dst, ncols, c0);
            }
            c0 += p.channels;
        }
        for (tap, c) in acc.chunks_exact_mut(tap_size).enumerate() {
            let shift = (tap / 3) * padded_width + tap % 3;
            gemm_accumulate(&a, &xt[shift * ncols..], ncols, ncols, c, ncols);
        }
        (acc, xt)
    };
    let sums = summed_blocks(batch * blocks_per_image, TAPS * tap_size, block);
    let mut out = crate::buffers::for_overwrite(c_out * c_in * TAPS);
    out.par_chunks_exact_mut(c_in * TAPS).enumerate().for_each(|(o, filters)| {
        for (c, filter) in filters.chunks_exact_mut(TAPS).enumerate() {
            for (tap, v) in filter.iter_mut().enumerate() {
                *v = sums[tap * tap_size + o * ncols + c];
            }
        }
    });
    Ok(out)
}

/// The weight gradient `[c_out, c_in]` of a 1x1 convolution (no padding): `dW[o][c] = Σ_n Σ_p dY[n][o][p] ·
/// X[n][c][p]`, in blocks of `BLOCK_PIXELS` (1024) pixels (each the output gradient packed and the input transposed
/// to channels-last, then one GEMM), the blocks in parallel.
///
/// # Shapes
/// `x` `[batch, c_in, plane]`, `grad` `[batch, c_out, plane]` → `[c_out, c_in]`
pub fn conv1x1_weight_grad(
    x: &[f32],
    grad: &[f32],
    (c_in, c_out): (usize, usize),
    batch: usize,
    plane: usize,
) -> Result<Vec<f32>, KernelError> {
    if x.len() != batch * c_in * plane || grad.len() != batch * c_out * plane || c_in == 0 || c_out == 0 {
        return Err(KernelError::Shape(format!(
            "1x1 weight gradient: input {} and output gradient {} values, expected {batch}x{c_in}x{plane} and \
             {batch}x{c_out}x{plane}",
            x.len(),
            grad.len()
        )));
    }
    if plane == 0 || batch == 0 {
        return Ok(vec![0.0; c_out * c_in]);
    }
    let blocks_per_image = plane.div_ceil(BLOCK_PIXELS);
    let ncols = c_in.div_ceil(COL_ALIGN) * COL_ALIGN;
    let size = c_out.div_ceil(MR) * MR * ncols;
    let block = |(mut acc, mut xt): (Vec<f32>, Vec<f32>), index: usize| {
        let (image, p0) = (index / blocks_per_image, (index % blocks_per_image) * BLOCK_PIXELS);
        let pixels = BLOCK_PIXELS.min(plane - p0);
        let mut a = PackedLhs::zeros(c_out, pixels);
        for o in 0..c_out {
            a.fill_row(o, 0, &grad[(image * c_out + o) * plane + p0..][..pixels]);
        }
        xt.clear();
        xt.resize(pixels * ncols, 0.0);
        transpose_row(&x[image * c_in * plane..][..c_in * plane], c_in, plane, p0, pixels, &mut xt, ncols, 0);
        gemm_accumulate(&a, &xt, ncols, ncols, &mut acc, ncols);
        (acc, xt)
    };
    let sums = summed_blocks(batch * blocks_per_image, size, block);
    Ok(sums.chunks_exact(ncols).take(c_out).flat_map(|row| &row[..c_in]).copied().collect())
}
