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
                    Some(Resize { src_height: h, src_width: w, rows: taps(h, height), cols: taps(w, width) })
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
                let cols = &resize.cols[first..first + len];
                grow(scratch, 2 * GROUP * len);
                for (g0, rows_out) in ys.clone().step_by(GROUP).zip(out.chunks_mut(GROUP * stride)) {
                    // Source rows resized along the row so far, by slot in scratch.
                    let mut cached = [usize::MAX; 2 * GROUP];
                    let mut slot_of = |s: usize, scratch: &mut [f32]| {
                        let slot = cached.iter().position(|&c| c == s || c == usize::MAX).unwrap_or(0);
                        if cached[slot] != s {
                            let a = &data[s * w..][..w];
                            for (o, &(c0, c1, lx)) in scratch[slot * len..][..len].iter_mut().zip(cols) {
                                let w0 = 1.0 - lx;
                                *o = w0 * a[c0] + lx * a[c1];
                            }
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
