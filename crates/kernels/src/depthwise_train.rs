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

/// One tap's overlap with an output row: output columns `cols` read input row `row` from column `start` on, one
/// column in `stride`.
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
        (0..TAPS).filter_map(move |index| {
            let (ky, kx) = (index / 3, index % 3);
            let row = (self.stride * oy + ky).checked_sub(1).filter(|&r| r < self.height)?;
            let cols = columns(kx, self.stride, self.width, wo);
            (!cols.is_empty()).then(|| Tap { index, row, start: self.stride * cols.start + kx - 1, cols })
        })
    }
}

/// `y = conv(x, w)` for `x` `[N, C, H, W]` and `weight` `[C, 1, 3, 3]` → `[N, C, Ho, Wo]`.
pub fn depthwise_forward(x: &[f32], weight: &[f32], shape: DepthwiseShape) -> Result<Vec<f32>, KernelError> {
    let (ho, wo) = shape.output();
    let planes = shape.batch * shape.channels;
    shape.check(x.len(), Some(weight.len()), planes * ho * wo)?;
    let (h, w, s) = (shape.height, shape.width, shape.stride);
    let mut y = vec![0f32; planes * ho * wo];
    if ho * wo == 0 {
        return Ok(y);
    }
    y.par_chunks_mut(ho * wo).enumerate().for_each(|(p, out)| {
        let (src, k) = (&x[p * h * w..][..h * w], &weight[(p % shape.channels) * TAPS..][..TAPS]);
        for (oy, out_row) in out.chunks_exact_mut(wo).enumerate() {
            for tap in shape.taps(oy) {
                let (kv, row) = (k[tap.index], &src[tap.row * w..][..w]);
                for (o, &v) in out_row[tap.cols].iter_mut().zip(row[tap.start..].iter().step_by(s)) {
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
    let (h, w, s) = (shape.height, shape.width, shape.stride);
    shape.check(shape.batch * shape.channels * h * w, Some(weight.len()), grad.len())?;
    let mut dx = vec![0f32; shape.batch * shape.channels * h * w];
    if ho * wo == 0 {
        return Ok(dx);
    }
    dx.par_chunks_mut(h * w).enumerate().for_each(|(p, out)| {
        let (g, k) = (&grad[p * ho * wo..][..ho * wo], &weight[(p % shape.channels) * TAPS..][..TAPS]);
        for (oy, g_row) in g.chunks_exact(wo).enumerate() {
            for tap in shape.taps(oy) {
                let (kv, row) = (k[tap.index], &mut out[tap.row * w..][..w]);
                for (o, &v) in row[tap.start..].iter_mut().step_by(s).zip(&g_row[tap.cols]) {
                    *o += kv * v;
                }
            }
        }
    });
    Ok(dx)
}

/// The weight gradient `[C, 1, 3, 3]` from the input `x` `[N, C, H, W]` and the output gradient `grad`.
pub fn depthwise_weight_grad(x: &[f32], grad: &[f32], shape: DepthwiseShape) -> Result<Vec<f32>, KernelError> {
    let (ho, wo) = shape.output();
    let (h, w, s) = (shape.height, shape.width, shape.stride);
    shape.check(x.len(), None, grad.len())?;
    let mut dw = vec![0f32; shape.channels * TAPS];
    if ho * wo == 0 {
        return Ok(dw);
    }
    dw.par_chunks_mut(TAPS).enumerate().for_each(|(c, k)| {
        let mut acc = [0f64; TAPS];
        for n in 0..shape.batch {
            let p = n * shape.channels + c;
            let (src, g) = (&x[p * h * w..][..h * w], &grad[p * ho * wo..][..ho * wo]);
            for (oy, g_row) in g.chunks_exact(wo).enumerate() {
                for tap in shape.taps(oy) {
                    let row = &src[tap.row * w..][..w];
                    let dot: f32 =
                        g_row[tap.cols].iter().zip(row[tap.start..].iter().step_by(s)).map(|(a, b)| a * b).sum();
                    acc[tap.index] += f64::from(dot);
                }
            }
        }
        for (v, a) in k.iter_mut().zip(acc) {
            *v = a as f32;
        }
    });
    Ok(dw)
}
