//! MobileNetV2's 3x3 depthwise convolution (zero padding 1, stride 1 or 2, no bias: BatchNorm follows) for
//! training: the forward pass and both gradients, one channel plane per task.
//!
//! burn's generic backward runs a grouped convolution's weight gradient as one convolution per group (thousands of
//! small operations per step for MobileNetV2); here each is a few passes over the plane. Output pixel `(oy, ox)`
//! reads input `(s·oy + ky - 1, s·ox + kx - 1)` through tap `(ky, kx)`.

use rayon::prelude::*;

use crate::KernelError;

/// Taps of a 3x3 filter.
const TAPS: usize = 9;

/// A depthwise 3x3 convolution's geometry: `channels` planes of `height x width` per image, stride 1 or 2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DepthwiseShape {
    /// Images.
    pub batch: usize,
    /// Channels (= groups).
    pub channels: usize,
    /// Input rows.
    pub height: usize,
    /// Input columns.
    pub width: usize,
    /// 1 or 2.
    pub stride: usize,
}

impl DepthwiseShape {
    /// Output `(rows, columns)`: `(n - 1) / s + 1` for padding 1 and a 3x3 kernel.
    pub fn output(&self) -> (usize, usize) {
        (out_size(self.height, self.stride), out_size(self.width, self.stride))
    }

    fn check(&self, input: usize, weight: Option<usize>, output: usize) -> Result<(), KernelError> {
        let (ho, wo) = self.output();
        let planes = self.batch * self.channels;
        let ok = (1..=2).contains(&self.stride)
            && input == planes * self.height * self.width
            && output == planes * ho * wo
            && weight.is_none_or(|w| w == self.channels * TAPS);
        if ok {
            Ok(())
        } else {
            Err(KernelError::Shape(format!(
                "depthwise conv {self:?}: input {input} values, output {output}, weight {weight:?}"
            )))
        }
    }
}

fn out_size(n: usize, stride: usize) -> usize {
    if n == 0 { 0 } else { (n - 1) / stride + 1 }
}

/// The output columns `ox` whose input column `s·ox + kx - 1` is inside `0..width`.
fn columns(kx: usize, stride: usize, width: usize, wo: usize) -> std::ops::Range<usize> {
    let first = usize::from(kx == 0); // s·ox - 1 >= 0
    let end = if width < kx { 0 } else { (width - kx) / stride + 1 }; // s·ox + kx - 1 <= width - 1
    first..end.min(wo).max(first)
}

/// One tap's overlap with an output row: output columns `cols` read the input row `row` of the plane's
/// [`layout`] from index `start` on, contiguously.
struct Tap {
    /// `ky·3 + kx`.
    index: usize,
    row: usize,
    cols: std::ops::Range<usize>,
    start: usize,
}

impl DepthwiseShape {
    /// The taps of output row `oy` that fall inside the input.
    fn taps(&self, oy: usize) -> impl Iterator<Item = Tap> + '_ {
        let (_, wo) = self.output();
        let half = self.width.div_ceil(2);
        (0..TAPS).filter_map(move |index| {
            let (ky, kx) = (index / 3, index % 3);
            let row = (self.stride * oy + ky).checked_sub(1).filter(|&r| r < self.height)?;
            let cols = columns(kx, self.stride, self.width, wo);
            // Stride 1: column ox + kx - 1. Stride 2 (rows stored as [even columns | odd columns]): column 2·ox is
            // even[ox], 2·ox - 1 is odd[ox - 1], 2·ox + 1 is odd[ox].
            let start = match (self.stride, kx) {
                (1, _) => cols.start + kx - 1,
                (_, 0) => half + cols.start - 1,
                (_, 1) => cols.start,
                _ => half + cols.start,
            };
            (!cols.is_empty()).then_some(Tap { index, row, cols, start })
        })
    }
}

/// Rows of `src` (`width` wide) as `[even columns | odd columns]` in `dst`: the layout the taps read at stride 2.
fn deinterleave(src: &[f32], width: usize, dst: &mut Vec<f32>) {
    dst.clear();
    for row in src.chunks_exact(width) {
        dst.extend(row.iter().step_by(2));
        dst.extend(row.iter().skip(1).step_by(2));
    }
}

/// The inverse of [`deinterleave`].
fn interleave(src: &[f32], width: usize, dst: &mut [f32]) {
    let half = width.div_ceil(2);
    for (s, d) in src.chunks_exact(width).zip(dst.chunks_exact_mut(width)) {
        let (even, odd) = s.split_at(half);
        let mut pairs = d.chunks_exact_mut(2);
        for (pair, (&e, &o)) in (&mut pairs).zip(even.iter().zip(odd)) {
            pair[0] = e;
            pair[1] = o;
        }
        // An odd width ends on an even column.
        if let (Some(last), Some(&e)) = (pairs.into_remainder().first_mut(), even.last()) {
            *last = e;
        }
    }
}

/// `Σ a_i b_i` with eight partial sums, so that it vectorises.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut sums = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            sums[i] += x[i] * y[i];
        }
    }
    sums.iter().sum::<f32>() + tail
}

/// A plane in the layout the taps read: itself at stride 1, de-interleaved at stride 2.
fn layout<'a>(plane: &'a [f32], shape: DepthwiseShape, scratch: &'a mut Vec<f32>) -> &'a [f32] {
    if shape.stride == 1 {
        plane
    } else {
        deinterleave(plane, shape.width, scratch);
        scratch
    }
}

/// `y = conv(x, w)` for `x` `[N, C, H, W]` and `weight` `[C, 1, 3, 3]` → `[N, C, Ho, Wo]`.
pub fn depthwise_forward(x: &[f32], weight: &[f32], shape: DepthwiseShape) -> Result<Vec<f32>, KernelError> {
    let (ho, wo) = shape.output();
    let planes = shape.batch * shape.channels;
    shape.check(x.len(), Some(weight.len()), planes * ho * wo)?;
    let (h, w) = (shape.height, shape.width);
    let mut y = crate::buffers::zeroed(planes * ho * wo);
    if ho * wo == 0 {
        return Ok(y);
    }
    y.par_chunks_mut(ho * wo).enumerate().for_each_init(Vec::new, |scratch, (p, out)| {
        let src = layout(&x[p * h * w..][..h * w], shape, scratch);
        let k = &weight[(p % shape.channels) * TAPS..][..TAPS];
        for (oy, out_row) in out.chunks_exact_mut(wo).enumerate() {
            for tap in shape.taps(oy) {
                let (kv, n) = (k[tap.index], tap.cols.len());
                let row = &src[tap.row * w + tap.start..][..n];
                for (o, &v) in out_row[tap.cols].iter_mut().zip(row) {
                    *o += kv * v;
                }
            }
        }
    });
    Ok(y)
}

/// The input gradient `[N, C, H, W]` from the output gradient `grad` `[N, C, Ho, Wo]`.
pub fn depthwise_input_grad(grad: &[f32], weight: &[f32], shape: DepthwiseShape) -> Result<Vec<f32>, KernelError> {
    let (ho, wo) = shape.output();
    let (h, w) = (shape.height, shape.width);
    shape.check(shape.batch * shape.channels * h * w, Some(weight.len()), grad.len())?;
    let mut dx = crate::buffers::zeroed(shape.batch * shape.channels * h * w);
    if ho * wo == 0 {
        return Ok(dx);
    }
    dx.par_chunks_mut(h * w).enumerate().for_each_init(Vec::new, |scratch, (p, out)| {
        let g = &grad[p * ho * wo..][..ho * wo];
        let k = &weight[(p % shape.channels) * TAPS..][..TAPS];
        // At stride 2 the sums go to a de-interleaved plane first.
        let acc: &mut [f32] = if shape.stride == 1 {
            out
        } else {
            scratch.clear();
            scratch.resize(h * w, 0.0);
            scratch
        };
        for (oy, g_row) in g.chunks_exact(wo).enumerate() {
            for tap in shape.taps(oy) {
                let (kv, n) = (k[tap.index], tap.cols.len());
                let row = &mut acc[tap.row * w + tap.start..][..n];
                for (o, &v) in row.iter_mut().zip(&g_row[tap.cols]) {
                    *o += kv * v;
                }
            }
        }
        if shape.stride != 1 {
            interleave(scratch, w, out);
        }
    });
    Ok(dx)
}

/// The weight gradient `[C, 1, 3, 3]` from the input `x` `[N, C, H, W]` and the output gradient `grad`.
pub fn depthwise_weight_grad(x: &[f32], grad: &[f32], shape: DepthwiseShape) -> Result<Vec<f32>, KernelError> {
    let (ho, wo) = shape.output();
    let (h, w) = (shape.height, shape.width);
    shape.check(x.len(), None, grad.len())?;
    let mut dw = vec![0f32; shape.channels * TAPS];
    if ho * wo == 0 {
        return Ok(dw);
    }
    dw.par_chunks_mut(TAPS).enumerate().for_each_init(Vec::new, |scratch, (c, k)| {
        let mut acc = [0f64; TAPS];
        for n in 0..shape.batch {
            let p = n * shape.channels + c;
            let src = layout(&x[p * h * w..][..h * w], shape, scratch);
            let g = &grad[p * ho * wo..][..ho * wo];
            for (oy, g_row) in g.chunks_exact(wo).enumerate() {
                for tap in shape.taps(oy) {
                    let row = &src[tap.row * w + tap.start..][..tap.cols.len()];
                    acc[tap.index] += f64::from(dot(&g_row[tap.cols], row));
                }
            }
        }
        for (v, a) in k.iter_mut().zip(acc) {
            *v = a as f32;
        }
    });
    Ok(dw)
}
