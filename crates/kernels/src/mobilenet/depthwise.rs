//! MobileNetV2's 3x3 depthwise convolution (padding 1, stride 1 or 2) with bias and ReLU6, one band of output
//! rows of every channel at a time, in explicit SIMD.
//!
//! Each input row of the band is copied once per channel into a zero-padded row (stride 1: `[0, row, 0]`), or
//! split into the even and odd columns of that padded row (stride 2, by AVX-512 two-source permutes where the
//! CPU has them), so that the three columns an output column reads are three contiguous runs and no column is a
//! special case. Each output vector then sums its nine taps in a register (three input rows of three columns,
//! in row order, by FMA), is clamped there and stored once. Rows narrower than one vector are computed one value
//! at a time, in the same order.

use pulp::{Simd, WithSimd};

use super::RELU6_MAX;
use crate::gemm::{lanes, load, store};
use crate::{KernelError, grow};

/// A 3x3 depthwise convolution (padding 1, stride 1 or 2) with bias and ReLU6.
#[derive(Clone, Debug, PartialEq)]
pub struct Depthwise {
    /// `[c][9]`.
    weight: Vec<f32>,
    bias: Vec<f32>,
    stride: usize,
}

impl Depthwise {
    /// From PyTorch's `[c, 1, 3, 3]` weight and `[c]` bias.
    pub fn new(channels: usize, stride: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        if channels == 0 || weight.len() != channels * 9 || bias.len() != channels || !(1..=2).contains(&stride) {
            return Err(KernelError::Shape(format!(
                "depthwise conv of {channels} channels, stride {stride}: weight {} values, bias {}",
                weight.len(),
                bias.len()
            )));
        }
        Ok(Self { weight: weight.to_vec(), bias: bias.to_vec(), stride })
    }

    /// Channels.
    pub(super) fn channels(&self) -> usize {
        self.bias.len()
    }

    /// The stride.
    pub(super) fn stride(&self) -> usize {
        self.stride
    }

    /// Output rows `rows` of every channel, from the channels' input rows `in_lo..in_lo + n_rows` (channel `c` at
    /// `input[c·ld..][..n_rows·w]`, the image `h x w`), into `out` (`[c][rows.len()][wo]`).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn band(
        &self,
        input: &[f32],
        ld: usize,
        (in_lo, n_rows): (usize, usize),
        (h, w): (usize, usize),
        rows: std::ops::Range<usize>,
        out: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        let op = Band { dw: self, input, ld, in_rows: (in_lo, n_rows), hw: (h, w), rows, out, scratch };
        pulp::Arch::new().dispatch(op);
    }
}

/// Output size of a 3x3, padding-1 convolution with `stride`.
pub(super) fn out_size(n: usize, stride: usize) -> usize {
    (n - 1) / stride + 1
}

/// [`Depthwise::band`]'s arguments.
struct Band<'a> {
    dw: &'a Depthwise,
    input: &'a [f32],
    ld: usize,
    in_rows: (usize, usize),
    hw: (usize, usize),
    rows: std::ops::Range<usize>,
    out: &'a mut [f32],
    scratch: &'a mut Vec<f32>,
}

impl WithSimd for Band<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let Self { dw, input, ld, in_rows: (in_lo, n_rows), hw: (h, w), rows, out, scratch } = self;
        let s = dw.stride;
        let wo = out_size(w, s);
        let n_out = rows.len() * wo;
        // Each input row zero-padded: stride 1 `[0, row, 0]`; stride 2 that padded row's even columns (`wo + 1`:
        // 0 and the row's odd columns, then 0 where the row's length is odd) and its odd ones (`wo`: the row's
        // even columns). Output column x then reads `padded[x..x + 3]`, or `even[x], odd[x], even[x + 1]`.
        let row_len = if s == 1 { w + 2 } else { 2 * wo + 1 };
        // The input rows, then one row of zeros for the rows outside the image.
        let padded = scratch;
        grow(padded, (n_rows + 1) * row_len);
        let padded = &mut padded[..(n_rows + 1) * row_len];
        padded[n_rows * row_len..].fill(0.0);
        for (c, out_c) in out.chunks_exact_mut(n_out).enumerate().take(dw.channels()) {
            let plane = &input[c * ld..][..n_rows * w];
            for (row, dst) in plane.chunks_exact(w).zip(padded.chunks_exact_mut(row_len)) {
                if s == 1 {
                    dst[0] = 0.0;
                    dst[1..=w].copy_from_slice(row);
                    dst[w + 1] = 0.0;
                } else {
                    let (even, odd) = dst.split_at_mut(wo + 1);
                    even[0] = 0.0;
                    even[wo] = 0.0;
                    split_parity(row, (odd, &mut even[1..]));
                }
            }
            let padded = &*padded;
            let k: &[f32; 9] = dw.weight[c * 9..c * 9 + 9].try_into().unwrap_or(&[0.0; 9]);
            let kv: [S::f32s; 9] = std::array::from_fn(|i| simd.splat_f32s(k[i]));
            let taps = Taps { k, kv: &kv, bias: dw.bias[c] };
            for (r, out_row) in rows.clone().zip(out_c.chunks_exact_mut(wo)) {
                let rows: [&[f32]; 3] = std::array::from_fn(|ky| {
                    let y = (s * r + ky).checked_sub(1).filter(|&y| y < h).map_or(n_rows, |y| y - in_lo);
                    &padded[y * row_len..][..row_len]
                });
                if s == 1 {
                    row_stride1::<S>(simd, rows, taps, out_row);
                } else {
                    row_stride2::<S>(simd, rows.map(|row| row.split_at(wo + 1)), taps, out_row);
                }
            }
        }
    }
}

/// One channel's filter and bias, with the filter's values splatted for `S`.
#[derive(Clone, Copy)]
struct Taps<'a, V> {
    k: &'a [f32; 9],
    kv: &'a [V; 9],
    bias: f32,
}

/// `even[i] = row[2·i]` (`⌈w/2⌉` values), `odd[i] = row[2·i + 1]` (`⌊w/2⌋`); AVX-512 permutes where the CPU
/// has them.
#[inline(always)]
pub(super) fn split_parity(row: &[f32], (even, odd): (&mut [f32], &mut [f32])) {
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    if let Some(simd) = pulp::x86::V4::try_new() {
        done = pulp::Simd::vectorize(simd, SplitPairs { simd, row, even: &mut *even, odd: &mut *odd });
    }
    for ((e, o), pair) in even[done..].iter_mut().zip(odd[done..].iter_mut()).zip(row[2 * done..].chunks_exact(2)) {
        (*e, *o) = (pair[0], pair[1]);
    }
    if row.len() % 2 == 1 {
        even[row.len() / 2] = row[row.len() - 1];
    }
}

/// [`crate::avx512::split_pairs`]'s arguments, run with AVX-512 enabled.
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
struct SplitPairs<'a> {
    simd: pulp::x86::V4,
    row: &'a [f32],
    even: &'a mut [f32],
    odd: &'a mut [f32],
}

#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
impl WithSimd for SplitPairs<'_> {
    type Output = usize;

    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) -> usize {
        crate::avx512::split_pairs(self.simd, self.row, self.even, self.odd)
    }
}

/// ReLU6 as `f32::clamp` does it (NaN stays NaN).
#[inline(always)]
fn relu6_simd<S: Simd>(simd: S, v: S::f32s) -> S::f32s {
    let (lo, hi) = (simd.splat_f32s(0.0), simd.splat_f32s(RELU6_MAX));
    let v = simd.select_f32s(simd.less_than_f32s(v, lo), lo, v);
    simd.select_f32s(simd.less_than_f32s(hi, v), hi, v)
}

/// The first columns of the vectors that cover `0..wo`, `lanes` apart but for the last, which ends at `wo` and
/// may overlap the one before it (it writes the same values there). None when `wo < lanes`.
fn vector_starts(wo: usize, lanes: usize) -> impl Iterator<Item = usize> {
    let n = if wo < lanes { 0 } else { wo.div_ceil(lanes) };
    (0..n).map(move |i| (i * lanes).min(wo - lanes))
}

/// One stride-1 output row from its three padded input rows (`w + 2` values each): bias, the nine taps in row
/// order (left, centre, right), ReLU6; whole vectors unless the row is narrower than one.
#[inline(always)]
fn row_stride1<S: Simd>(simd: S, rows: [&[f32]; 3], taps: Taps<'_, S::f32s>, out: &mut [f32]) {
    let (wo, lanes) = (out.len(), lanes::<S>());
    let Taps { k, kv, bias } = taps;
    for x in vector_starts(wo, lanes) {
        let mut acc = simd.splat_f32s(bias);
        for (ky, row) in rows.iter().enumerate() {
            let run = &row[x..x + lanes + 2];
            acc = simd.mul_add_f32s(kv[3 * ky], load::<S>(&run[..lanes]), acc);
            acc = simd.mul_add_f32s(kv[3 * ky + 1], load::<S>(&run[1..1 + lanes]), acc);
            acc = simd.mul_add_f32s(kv[3 * ky + 2], load::<S>(&run[2..2 + lanes]), acc);
        }
        store::<S>(&mut out[x..x + lanes], relu6_simd(simd, acc));
    }
    if wo < lanes {
        for (x, o) in out.iter_mut().enumerate() {
            let sum = rows.iter().enumerate().fold(bias, |acc, (ky, row)| {
                let acc = k[3 * ky].mul_add(row[x], acc);
                let acc = k[3 * ky + 1].mul_add(row[x + 1], acc);
                k[3 * ky + 2].mul_add(row[x + 2], acc)
            });
            *o = relu6(sum);
        }
    }
}

/// One stride-2 output row from its three padded input rows split into even (`wo + 1`) and odd (`wo`) columns:
/// output column `x` reads `even[x]`, `odd[x]` and `even[x + 1]`. Otherwise as [`row_stride1`].
#[inline(always)]
fn row_stride2<S: Simd>(simd: S, rows: [(&[f32], &[f32]); 3], taps: Taps<'_, S::f32s>, out: &mut [f32]) {
    let (wo, lanes) = (out.len(), lanes::<S>());
    let Taps { k, kv, bias } = taps;
    for x in vector_starts(wo, lanes) {
        let mut acc = simd.splat_f32s(bias);
        for (ky, (even, odd)) in rows.iter().enumerate() {
            let (even, odd) = (&even[x..x + lanes + 1], &odd[x..x + lanes]);
            acc = simd.mul_add_f32s(kv[3 * ky], load::<S>(&even[..lanes]), acc);
            acc = simd.mul_add_f32s(kv[3 * ky + 1], load::<S>(odd), acc);
            acc = simd.mul_add_f32s(kv[3 * ky + 2], load::<S>(&even[1..1 + lanes]), acc);
        }
        store::<S>(&mut out[x..x + lanes], relu6_simd(simd, acc));
    }
    if wo < lanes {
        for (x, o) in out.iter_mut().enumerate() {
            let sum = rows.iter().enumerate().fold(bias, |acc, (ky, (even, odd))| {
                let acc = k[3 * ky].mul_add(even[x], acc);
                let acc = k[3 * ky + 1].mul_add(odd[x], acc);
                k[3 * ky + 2].mul_add(even[x + 1], acc)
            });
            *o = relu6(sum);
        }
    }
}

/// `v` clamped to `[0, 6]`.
#[inline(always)]
fn relu6(v: f32) -> f32 {
    v.clamp(0.0, RELU6_MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_cover_every_column_once_or_with_an_overlap() {
        for lanes in [8, 16] {
            for wo in 0..70 {
                let starts: Vec<usize> = vector_starts(wo, lanes).collect();
                if wo < lanes {
                    assert!(starts.is_empty(), "{wo}");
                    continue;
                }
                let mut covered = vec![0; wo];
                for &x in &starts {
                    covered[x..x + lanes].iter_mut().for_each(|c| *c += 1);
                }
                assert!(covered.iter().all(|&c| c >= 1), "{wo} {lanes}: {starts:?}");
                assert_eq!(starts.len(), wo.div_ceil(lanes), "{wo} {lanes}");
            }
        }
    }

    /// The plain 3x3 depthwise convolution with bias and ReLU6 of one `h x w` channel, in f64.
    fn plain(x: &[f32], (h, w): (usize, usize), k: &[f32], bias: f32, s: usize) -> Vec<f64> {
        let (ho, wo) = (out_size(h, s), out_size(w, s));
        let mut out = Vec::with_capacity(ho * wo);
        for r in 0..ho {
            for c in 0..wo {
                let mut acc = f64::from(bias);
                for ky in 0..3 {
                    for kx in 0..3 {
                        let (y, xx) = ((s * r + ky).checked_sub(1), (s * c + kx).checked_sub(1));
                        if let (Some(y), Some(xx)) = (y, xx)
                            && y < h
                            && xx < w
                        {
                            acc += f64::from(k[3 * ky + kx]) * f64::from(x[y * w + xx]);
                        }
                    }
                }
                out.push(acc.clamp(0.0, f64::from(RELU6_MAX)));
            }
        }
        out
    }

    /// A band of every SIMD width this CPU has (not only the widest, which the kernels pick) against the plain
    /// convolution: two channels, bands that start and end inside the image, both strides, widths around 8 and
    /// 16 columns.
    #[test]
    fn every_simd_width_matches_the_plain_convolution() {
        let mut seed = 5u64;
        let mut value = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) * 8.0 - 3.0
        };
        let widths = [1usize, 5, 8, 9, 15, 16, 17, 18, 31, 33, 40, 50];
        for (stride, &w, h) in [1usize, 2].into_iter().flat_map(|s| widths.iter().map(move |w| (s, w, 7))) {
            let channels = 2;
            let x: Vec<f32> = (0..channels * h * w).map(|_| value()).collect();
            let k: Vec<f32> = (0..channels * 9).map(|_| value() / 4.0).collect();
            let bias = [0.5, -0.25];
            let dw = Depthwise::new(channels, stride, &k, &bias).unwrap();
            let (ho, wo) = (out_size(h, stride), out_size(w, stride));
            let rows = 1..ho - 1;
            let in_lo = stride * rows.start - 1;
            let in_hi = (stride * (rows.end - 1) + 2).min(h);
            let want: Vec<Vec<f64>> = (0..channels)
                .map(|c| plain(&x[c * h * w..][..h * w], (h, w), &k[c * 9..][..9], bias[c], stride))
                .collect();
            let run = |simd: &dyn Fn(Band<'_>)| {
                let mut out = vec![f32::NAN; channels * rows.len() * wo];
                let mut scratch = Vec::new();
                let input = &x[in_lo * w..];
                let op = Band {
                    dw: &dw,
                    input,
                    ld: h * w,
                    in_rows: (in_lo, in_hi - in_lo),
                    hw: (h, w),
                    rows: rows.clone(),
                    out: &mut out,
                    scratch: &mut scratch,
                };
                simd(op);
                out
            };
            let mut results = vec![("dispatched", run(&|op| pulp::Arch::new().dispatch(op)))];
            results.push(("scalar", run(&|op| pulp::Simd::vectorize(pulp::Scalar::new(), op))));
            #[cfg(target_arch = "x86_64")]
            if let Some(simd) = pulp::x86::V3::try_new() {
                results.push(("AVX2", run(&|op| pulp::Simd::vectorize(simd, op))));
            }
            #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
            if let Some(simd) = pulp::x86::V4::try_new() {
                results.push(("AVX-512", run(&|op| pulp::Simd::vectorize(simd, op))));
            }
            for (name, got) in results {
                for (c, want) in want.iter().enumerate() {
                    let want = &want[rows.start * wo..rows.end * wo];
                    let got = &got[c * rows.len() * wo..][..rows.len() * wo];
                    for (i, (&g, &r)) in got.iter().zip(want).enumerate() {
                        assert!(
                            (f64::from(g) - r).abs() <= 1e-5 * (1.0 + r.abs()),
                            "{name} s{stride} w{w} [{c}][{i}]: {g} vs {r}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_parity_split_matches_its_definition() {
        for w in [1usize, 2, 7, 32, 33, 64, 65, 100] {
            let row: Vec<f32> = (0..w).map(|i| i as f32 * 0.5).collect();
            let mut split = vec![f32::NAN; w];
            let (even, odd) = split.split_at_mut(w.div_ceil(2));
            split_parity(&row, (&mut *even, &mut *odd));
            let want: Vec<f32> = row.iter().step_by(2).chain(row.iter().skip(1).step_by(2)).copied().collect();
            assert_eq!(split, want, "{w}");
        }
    }
}
