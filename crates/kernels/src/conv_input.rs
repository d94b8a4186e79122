//! The inputs of a 3x3 convolution as its kernels read them: several NCHW tensors taken as one channel
//! concatenation, each either at the convolution's size or at a smaller size and resized on the fly (bilinear,
//! `align_corners=True`, the same arithmetic as [`crate::resize_bilinear_aligned`]), so that neither the
//! decoder's `cat([resize(x), skip, resize(prior)])` nor the resized tensors are ever built.

use std::ops::Range;

use crate::resize::{Tap, taps};
use crate::winograd::Planes;
use crate::{KernelError, grow};
/// One input tensor of a convolution.
#[derive(Clone, Copy, Debug)]
pub enum Input<'a> {
    /// Planes at the convolution's size.
    Full(Planes<'a>),
    /// Planes of `height x width`, resized to the convolution's size as their rows are read (planes already at
    /// that size are read as they are).
    Resized {
        /// The values at their own size.
        planes: Planes<'a>,
        /// Their height.
        height: usize,
        /// Their width.
        width: usize,
    },
}

impl<'a> From<Planes<'a>> for Input<'a> {
    fn from(planes: Planes<'a>) -> Self {
        Self::Full(planes)
    }
}

impl<'a> Input<'a> {
    fn planes(&self) -> Planes<'a> {
        match *self {
            Self::Full(p) | Self::Resized { planes: p, .. } => p,
        }
    }

    /// Its size before resizing.
    fn source_size(&self, height: usize, width: usize) -> (usize, usize) {
        match *self {
            Self::Full(_) => (height, width),
            Self::Resized { height, width, .. } => (height, width),
        }
    }
}

/// The bilinear taps from a source size to the convolution's size.
#[derive(Debug)]
pub(crate) struct Resize {
    src_height: usize,
    src_width: usize,
    /// Per output row: the two source rows and the second's weight.
    rows: Vec<Tap>,
    /// Per output column likewise.
    cols: Vec<Tap>,
    /// The column taps as separate arrays, for the vectorised row resize.
    col_taps: ColumnTaps,
}

/// Column taps as separate arrays: per output column, the two source columns and the weights `1 − lx` and `lx`
/// (the same f32 values the scalar resize computes). Both source columns never decrease along the row and
/// `c0 ≤ c1` (so a block's taps lie between its first `c0` and its last `c1`).
#[derive(Debug, Default)]
pub(crate) struct ColumnTaps {
    pub(crate) c0: Vec<i32>,
    pub(crate) c1: Vec<i32>,
    pub(crate) w0: Vec<f32>,
    pub(crate) lx: Vec<f32>,
}

impl ColumnTaps {
    /// Empty (the scalar path then does every column) when a source column does not fit an `i32` or the taps
    /// are not ordered as described.
    fn new(cols: &[Tap]) -> Self {
        let index = |c: usize| i32::try_from(c).ok();
        let ordered = cols.iter().all(|t| t.0 <= t.1) && cols.windows(2).all(|p| p[0].0 <= p[1].0 && p[0].1 <= p[1].1);
        let c0: Option<Vec<i32>> = cols.iter().map(|t| index(t.0)).collect();
        let c1: Option<Vec<i32>> = cols.iter().map(|t| index(t.1)).collect();
        match (c0.filter(|_| ordered), c1) {
            (Some(c0), Some(c1)) => {
                Self { c0, c1, w0: cols.iter().map(|t| 1.0 - t.2).collect(), lx: cols.iter().map(|t| t.2).collect() }
            }
            _ => Self::default(),
        }
    }
}

/// `out[j] = (1 − lx)·a[c0] + lx·a[c1]` for the taps of columns `first + j` (one source row resized along the
/// row): AVX-512 where the CPU has it for the leading columns it can do ([`crate::avx512::resize_row`]), the
/// rest one value at a time; the same products and sum either way.
fn resize_row(a: &[f32], cols: &[Tap], taps: &ColumnTaps, first: usize, out: &mut [f32]) {
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    if taps.c0.len() >= first + out.len()
        && let Some(simd) = pulp::x86::V4::try_new()
    {
        done = pulp::Simd::vectorize(simd, RowResize { simd, a, taps, first, out: &mut *out });
    }
    for (o, &(c0, c1, lx)) in out[done..].iter_mut().zip(&cols[first + done..]) {
        let w0 = 1.0 - lx;
        *o = w0 * a[c0] + lx * a[c1];
    }
}

/// [`crate::avx512::resize_row`]'s arguments, run with AVX-512 enabled.
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
struct RowResize<'a> {
    simd: pulp::x86::V4,
    a: &'a [f32],
    taps: &'a ColumnTaps,
    first: usize,
    out: &'a mut [f32],
}

#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
impl pulp::WithSimd for RowResize<'_> {
    type Output = usize;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> usize {
        crate::avx512::resize_row(self.simd, self.a, self.taps, self.first, self.out)
    }
}

/// Every channel plane of every image of a convolution's inputs, with the taps of the resized ones.
#[derive(Debug)]
pub(crate) struct InputPlanes<'a> {
    inputs: Vec<(Planes<'a>, Option<Resize>)>,
    /// The convolution's size.
    height: usize,
    width: usize,
}

/// One channel plane of one image, read a row at a time.
#[derive(Clone, Copy, Debug)]
pub(crate) enum PlaneRows<'a> {
    /// `height x width` values.
    Full { data: &'a [f32], width: usize },
    /// Source values, resized by `resize`.
    Resized { data: &'a [f32], resize: &'a Resize },
}

impl<'a> InputPlanes<'a> {
    /// Checks that `inputs` are `batch` images with `c_in` channels in all, `height x width` unless resized
    /// (and then not empty).
    pub(crate) fn new(
        inputs: &[Input<'a>],
        c_in: usize,
        batch: usize,
        height: usize,
        width: usize,
    ) -> Result<Self, KernelError> {
        let channels: usize = inputs.iter().map(|p| p.planes().channels).sum();
        if channels != c_in {
            return Err(KernelError::Shape(format!("conv3x3 expects {c_in} input channels, got {channels}")));
        }
        let mut out = Vec::with_capacity(inputs.len());
        for input in inputs {
            let p = input.planes();
            let (h, w) = input.source_size(height, width);
            if p.data.len() != batch * p.channels * h * w {
                return Err(KernelError::Shape(format!(
                    "conv3x3 input of {} channels has {} values, expected {batch}x{}x{h}x{w}",
                    p.channels,
                    p.data.len(),
                    p.channels
                )));
            }
            let resize = match *input {
                Input::Resized { .. } if (h, w) != (height, width) => {
                    if h * w == 0 && height * width > 0 {
                        return Err(KernelError::Shape(format!("conv3x3 cannot resize {h}x{w} to {height}x{width}")));
                    }
                    let cols = taps(w, width);
                    let col_taps = ColumnTaps::new(&cols);
                    Some(Resize { src_height: h, src_width: w, rows: taps(h, height), cols, col_taps })
                }
                _ => None,
            };
            out.push((p, resize));
        }
        Ok(Self { inputs: out, height, width })
    }

    /// The `c_in` planes of `image`, in channel order.
    pub(crate) fn image(&self, image: usize) -> Vec<PlaneRows<'_>> {
        let full = self.height * self.width;
        self.inputs
            .iter()
            .flat_map(|(p, resize)| {
                let size = resize.as_ref().map_or(full, |r| r.src_height * r.src_width);
                (0..p.channels).map(move |c| {
                    let data = &p.data[(image * p.channels + c) * size..][..size];
                    match resize {
                        Some(resize) => PlaneRows::Resized { data, resize },
                        None => PlaneRows::Full { data, width: self.width },
                    }
                })
            })
            .collect()
    }
}

impl PlaneRows<'_> {
    /// Writes rows `ys`, columns `first..first + len`, into `out` at row stride `stride`.
    ///
    /// A resized plane's source rows are resized along the row once for all the rows that share them (about
    /// 4 source rows for 6 rows when upsampling by 2), then blended: the same products and sums, in the same
    /// order, as [`crate::resize_bilinear_aligned`].
    pub(crate) fn read_rows(
        &self,
        ys: Range<usize>,
        (first, len): (usize, usize),
        out: &mut [f32],
        stride: usize,
        scratch: &mut Vec<f32>,
    ) {
        match *self {
            Self::Full { data, width } => {
                for (y, row) in ys.zip(out.chunks_mut(stride)) {
                    row[..len].copy_from_slice(&data[y * width + first..][..len]);
                }
            }
            Self::Resized { data, resize } => {
                let w = resize.src_width;
                grow(scratch, 2 * GROUP * len);
                for (g0, rows_out) in ys.clone().step_by(GROUP).zip(out.chunks_mut(GROUP * stride)) {
                    // Source rows resized along the row so far, by slot in scratch.
                    let mut cached = [usize::MAX; 2 * GROUP];
                    let mut slot_of = |s: usize, scratch: &mut [f32]| {
                        let slot = cached.iter().position(|&c| c == s || c == usize::MAX).unwrap_or(0);
                        if cached[slot] != s {
                            let a = &data[s * w..][..w];
                            resize_row(a, &resize.cols, &resize.col_taps, first, &mut scratch[slot * len..][..len]);
                            cached[slot] = s;
                        }
                        slot
                    };
                    for (y, row) in (g0..ys.end.min(g0 + GROUP)).zip(rows_out.chunks_mut(stride)) {
                        let (r0, r1, ly) = resize.rows[y];
                        let (s0, s1) = (slot_of(r0, scratch), slot_of(r1, scratch));
                        let (ha, hb) = (&scratch[s0 * len..][..len], &scratch[s1 * len..][..len]);
                        let h0 = 1.0 - ly;
                        for ((o, &a), &b) in row[..len].iter_mut().zip(ha).zip(hb) {
                            *o = h0 * a + ly * b;
                        }
                    }
                }
            }
        }
    }
}

/// Rows blended from one set of resized source rows.
const GROUP: usize = 6;
