//! MobileNetV2's blocks on the CPU (BatchNorm already folded into the convolutions): the inverted residual
//! `[1x1 expand + ReLU6] → 3x3 depthwise + ReLU6 → 1x1 project [+ input]` and the stride-2 3x3 stem.
//!
//! A block runs band by band over output rows, each band fused end to end: the expanded activations exist only
//! for the band's rows (plus the depthwise halo) and stay in cache, and the bias, ReLU6 and residual are applied
//! where the values are produced. Bands run in parallel; each writes its own rows of every output channel.

use rayon::prelude::*;

use crate::{KernelError, grow};

use crate::gemm::{COL_ALIGN, Epilogue, MR, PackedLhs, gemm_panels_then};

mod depthwise;
pub use depthwise::Depthwise;
use depthwise::out_size;

/// ReLU6's upper bound.
const RELU6_MAX: f32 = 6.0;
/// A band's expanded activations are kept at most about this size (L2-resident).
const BAND_BYTES: usize = 1 << 20;
/// Bands per thread aimed at, for small layers.
const BANDS_PER_THREAD: usize = 2;

/// A 1x1 convolution with bias, optionally followed by ReLU6.
#[derive(Clone, Debug, PartialEq)]
pub struct Pointwise {
    weight: PackedLhs,
    bias: Vec<f32>,
    relu6: bool,
}

impl Pointwise {
    /// From PyTorch's `[c_out, c_in, 1, 1]` weight and `[c_out]` bias.
    pub fn new(c_in: usize, c_out: usize, weight: &[f32], bias: &[f32], relu6: bool) -> Result<Self, KernelError> {
        if c_in == 0 || c_out == 0 || weight.len() != c_in * c_out || bias.len() != c_out {
            return Err(KernelError::Shape(format!(
                "1x1 conv {c_in} -> {c_out}: weight {} values, bias {}",
                weight.len(),
                bias.len()
            )));
        }
        Ok(Self { weight: PackedLhs::from_fn(c_out, c_in, |o, c| weight[o * c_in + c]), bias: bias.to_vec(), relu6 })
    }

    pub(crate) fn c_in(&self) -> usize {
        self.weight.depth()
    }

    pub(crate) fn c_out(&self) -> usize {
        self.weight.rows()
    }

    /// The bias, `[c_out]`.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }

    /// `out[o][p] = act(W·x[:, p] + b)` for `n` pixels of `x` (`[c_in][n]`, rows `ld` apart), into `out`
    /// (`[c_out][n_padded]` with `n_padded = n` rounded up to [`COL_ALIGN`]).
    fn apply(&self, x: &[f32], ld: usize, n: usize, out: &mut Vec<f32>) -> usize {
        self.apply_panels(0..self.c_out().div_ceil(MR), x, ld, n, out)
    }

    /// [`apply`](Self::apply) for the output rows of the weight's row panels `panels` only.
    fn apply_panels(
        &self,
        panels: std::ops::Range<usize>,
        x: &[f32],
        ld: usize,
        n: usize,
        out: &mut Vec<f32>,
    ) -> usize {
        let np = n.div_ceil(COL_ALIGN) * COL_ALIGN;
        grow(out, panels.len() * MR * np);
        let epilogue = Epilogue { bias: &self.bias, clamp: self.relu6.then_some((0.0, RELU6_MAX)) };
        gemm_panels_then(&self.weight, panels, x, ld, n, out, np, epilogue);
        np
    }
}

/// The even and odd columns of `row` as contiguous vectors, in `scratch`: `even[x] = row[2x]` (`ceil(w/2)`
/// values) and `odd[x] = row[2x + 1]` (`floor(w/2)`).
fn split_parity<'s>(row: &[f32], scratch: &'s mut Vec<f32>) -> (&'s [f32], &'s [f32]) {
    let w = row.len();
    grow(scratch, w);
    let (even, odd) = scratch[..w].split_at_mut(w.div_ceil(2));
    depthwise::split_parity(row, (&mut *even, &mut *odd));
    (&*even, &*odd)
}

/// `InvertedResidual` with folded BatchNorm.
#[derive(Clone, Debug, PartialEq)]
pub struct InvertedResidual {
    /// 1x1 expansion with ReLU6 (absent for expansion 1).
    pub expand: Option<Pointwise>,
    /// 3x3 depthwise with ReLU6.
    pub depthwise: Depthwise,
    /// 1x1 projection, no activation.
    pub project: Pointwise,
}

/// Per-thread buffers of a band.
#[derive(Default)]
struct BandScratch {
    hidden: Vec<f32>,
    dw: Vec<f32>,
    out: Vec<f32>,
    /// The depthwise convolution's padded input rows.
    taps: Vec<f32>,
}

impl InvertedResidual {
    /// Checks that the parts fit together (`c_in → hidden → c_out`).
    pub fn new(expand: Option<Pointwise>, depthwise: Depthwise, project: Pointwise) -> Result<Self, KernelError> {
        let hidden = depthwise.channels();
        let fits = expand.as_ref().is_none_or(|e| e.c_out() == hidden) && project.c_in() == hidden;
        if !fits || project.relu6 {
            return Err(KernelError::Shape("inverted residual parts do not fit together".into()));
        }
        Ok(Self { expand, depthwise, project })
    }

    /// Input channels.
    pub fn c_in(&self) -> usize {
        self.expand.as_ref().map_or(self.depthwise.channels(), Pointwise::c_in)
    }

    /// Output channels.
    pub fn c_out(&self) -> usize {
        self.project.c_out()
    }

    /// The depthwise stride.
    pub fn stride(&self) -> usize {
        self.depthwise.stride()
    }

    /// The residual is added when the stride is 1 and the channels match (torchvision's rule).
    fn residual(&self) -> bool {
        self.depthwise.stride() == 1 && self.c_in() == self.c_out()
    }

    /// # Shapes
    /// `[batch, c_in, h, w]` → `[batch, c_out, ceil(h/s), ceil(w/s)]`
    pub fn forward(&self, x: &[f32], batch: usize, h: usize, w: usize) -> Result<Vec<f32>, KernelError> {
        let c_in = self.c_in();
        if x.len() != batch * c_in * h * w || h == 0 || w == 0 {
            return Err(KernelError::Shape(format!(
                "inverted residual input has {} values, expected {batch}x{c_in}x{h}x{w}",
                x.len()
            )));
        }
        let s = self.depthwise.stride();
        let (ho, wo) = (out_size(h, s), out_size(w, s));
        let hidden = self.depthwise.channels();
        let row_bytes = hidden * w * s * std::mem::size_of::<f32>();
        let fit = (BAND_BYTES / row_bytes.max(1)).max(1);
        let want = BANDS_PER_THREAD * rayon::current_num_threads();
        let band_rows = fit.min(ho.div_ceil(want.div_ceil(batch).max(1))).clamp(1, ho);
        let bands_per_image = ho.div_ceil(band_rows);
        let c_out = self.c_out();
        let mut output = crate::buffers::for_overwrite(batch * c_out * ho * wo);
        // For each (image, band): its rows of every output channel.
        let mut bands: Vec<Vec<&mut [f32]>> = (0..batch * bands_per_image).map(|_| Vec::new()).collect();
        for (index, plane) in output.chunks_mut(ho * wo).enumerate() {
            let image = index / c_out;
            for (band, rows) in plane.chunks_mut(band_rows * wo).enumerate() {
                bands[image * bands_per_image + band].push(rows);
            }
        }
        bands.into_par_iter().enumerate().for_each_init(BandScratch::default, |scratch, (task, out_bands)| {
            let image = task / bands_per_image;
            let r0 = (task % bands_per_image) * band_rows;
            let rows = r0..(r0 + band_rows).min(ho);
            let xi = &x[image * c_in * h * w..(image + 1) * c_in * h * w];
            self.band(xi, (h, w), rows, out_bands, scratch);
        });
        Ok(output)
    }

    /// Output rows `rows` of one image `x` (`[c_in][h][w]`).
    fn band(
        &self,
        x: &[f32],
        (h, w): (usize, usize),
        rows: std::ops::Range<usize>,
        mut out_bands: Vec<&mut [f32]>,
        scratch: &mut BandScratch,
    ) {
        let s = self.depthwise.stride();
        let wo = out_size(w, s);
        // Input rows the depthwise needs: s·r - 1 ..= s·(r_last) + 1, clipped.
        let in_lo = (s * rows.start).saturating_sub(1);
        let in_hi = (s * (rows.end - 1) + 2).min(h);
        let n_in = (in_hi - in_lo) * w;
        let hidden_c = self.depthwise.channels();
        let BandScratch { hidden, dw, out, taps } = scratch;
        // Hidden activations of the band's input rows: `[hidden][n_in]` at row stride `ld_hidden`.
        let (hidden_values, ld_hidden): (&[f32], usize) = match &self.expand {
            Some(e) => {
                let np = e.apply(&x[in_lo * w..], h * w, n_in, hidden);
                (&hidden[..], np)
            }
            None => (&x[in_lo * w..], h * w),
        };
        let n_out = rows.len() * wo;
        dw.resize(hidden_c * n_out, 0.0);
        self.depthwise.band(hidden_values, ld_hidden, (in_lo, in_hi - in_lo), (h, w), rows.clone(), dw, taps);
        let np = self.project.apply(dw, n_out, n_out, out);
        let residual = self.residual();
        for (o, band) in out_bands.iter_mut().enumerate() {
            let values = &out[o * np..o * np + n_out];
            band.copy_from_slice(values);
            if residual {
                let skip = &x[o * h * w + rows.start * w..][..n_out];
                band.iter_mut().zip(skip).for_each(|(v, &r)| *v += r);
            }
        }
    }
}

/// The stem: a 3x3 stride-2 convolution (padding 1) with bias and ReLU6, by im2col and the GEMM.
#[derive(Clone, Debug, PartialEq)]
pub struct Stem {
    conv: Pointwise,
}

impl Stem {
    /// From PyTorch's `[c_out, c_in, 3, 3]` weight and `[c_out]` bias.
    pub fn new(c_in: usize, c_out: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        Ok(Self { conv: Pointwise::new(c_in * 9, c_out, weight, bias, true)? })
    }

    /// # Shapes
    /// `[batch, c_in, h, w]` → `[batch, c_out, ceil(h/2), ceil(w/2)]`
    pub fn forward(&self, x: &[f32], batch: usize, h: usize, w: usize) -> Result<Vec<f32>, KernelError> {
        let c_in = self.conv.c_in() / 9;
        if x.len() != batch * c_in * h * w || h == 0 || w == 0 {
            return Err(KernelError::Shape(format!(
                "stem input has {} values, expected {batch}x{c_in}x{h}x{w}",
                x.len()
            )));
        }
        let (ho, wo) = (out_size(h, 2), out_size(w, 2));
        let c_out = self.conv.c_out();
        let band_rows = 8usize.min(ho);
        let bands_per_image = ho.div_ceil(band_rows);
        let mut output = crate::buffers::for_overwrite(batch * c_out * ho * wo);
        let mut bands: Vec<Vec<&mut [f32]>> = (0..batch * bands_per_image).map(|_| Vec::new()).collect();
        for (index, plane) in output.chunks_mut(ho * wo).enumerate() {
            for (band, rows) in plane.chunks_mut(band_rows * wo).enumerate() {
                bands[(index / c_out) * bands_per_image + band].push(rows);
            }
        }
        bands.into_par_iter().enumerate().for_each_init(
            || (Vec::new(), Vec::new(), Vec::new()),
            |(cols, out, split), (task, mut out_bands)| {
                let image = task / bands_per_image;
                let r0 = (task % bands_per_image) * band_rows;
                let rows = r0..(r0 + band_rows).min(ho);
                let n = rows.len() * wo;
                // im2col: row (c, ky, kx), column (r, x) = input (c, 2r + ky - 1, 2x + kx - 1), zero outside.
                // Column 2x + kx - 1 is odd[x - 1], even[x] and odd[x] of the input row's parity split.
                cols.clear();
                cols.resize(c_in * 9 * n, 0.0);
                for c in 0..c_in {
                    let plane = &x[(image * c_in + c) * h * w..][..h * w];
                    for (i, r) in rows.clone().enumerate() {
                        for ky in 0..3 {
                            let Some(y) = (2 * r + ky).checked_sub(1).filter(|&y| y < h) else { continue };
                            let (even, odd) = split_parity(&plane[y * w..(y + 1) * w], split);
                            let at = |kx: usize| (c * 9 + ky * 3 + kx) * n + i * wo;
                            let left = (wo - 1).min(odd.len());
                            cols[at(0) + 1..][..left].copy_from_slice(&odd[..left]);
                            cols[at(1)..][..wo].copy_from_slice(even);
                            cols[at(2)..][..odd.len()].copy_from_slice(odd);
                        }
                    }
                }
                let np = self.conv.apply(cols, n, n, out);
                for (o, band) in out_bands.iter_mut().enumerate() {
                    band.copy_from_slice(&out[o * np..o * np + n]);
                }
            },
        );
        Ok(output)
    }
}

/// A standalone 1x1 convolution over whole images (`features.18`, the decoder's bottleneck, im2col products).
impl Pointwise {
    /// One image: `x` is `[c_in][n]` at row stride `ld` (columns past the image's pixels, if any, are padding);
    /// `out_image` (`[c_out][pixels]`) receives `post(W·x + b)` (ReLU6 first if set) for its first `pixels`
    /// columns. Panels of output channels run in parallel: each task's rows are contiguous.
    pub(crate) fn forward_image(
        &self,
        x: &[f32],
        ld: usize,
        n: usize,
        out_image: &mut [f32],
        post: impl Fn(f32) -> f32 + Sync,
    ) {
        let pixels = out_image.len() / self.c_out();
        let panels = self.c_out().div_ceil(MR);
        let per_task = panels.div_ceil(BANDS_PER_THREAD * rayon::current_num_threads()).max(1);
        out_image.par_chunks_mut(per_task * MR * pixels).enumerate().for_each_init(Vec::new, |out, (task, dst)| {
            let p0 = task * per_task;
            let range = p0..(p0 + per_task).min(panels);
            let np = self.apply_panels(range, x, ld, n, out);
            for (row, d) in dst.chunks_exact_mut(pixels).enumerate() {
                d.iter_mut().zip(&out[row * np..row * np + pixels]).for_each(|(d, &v)| *d = post(v));
            }
        });
    }

    /// # Shapes
    /// `[batch, c_in, pixels]` → `[batch, c_out, pixels]`
    pub fn forward(&self, x: &[f32], batch: usize, pixels: usize) -> Result<Vec<f32>, KernelError> {
        let (c_in, c_out) = (self.c_in(), self.c_out());
        if x.len() != batch * c_in * pixels || pixels == 0 {
            return Err(KernelError::Shape(format!(
                "1x1 conv input has {} values, expected {batch}x{c_in}x{pixels}",
                x.len()
            )));
        }
        let mut output = crate::buffers::for_overwrite(batch * c_out * pixels);
        output.par_chunks_mut(c_out * pixels).zip(x.par_chunks(c_in * pixels)).for_each(|(out_image, xi)| {
            self.forward_image(xi, pixels, pixels, out_image, |v| v);
        });
        Ok(output)
    }
}
