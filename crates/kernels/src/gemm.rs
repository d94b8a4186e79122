//! A register-blocked f32 GEMM, `C = A · B`, with the left operand packed once (weights) and the right operand a
//! plain row-major block of any width (C's rows are padded to a multiple of [`COL_ALIGN`]).
//!
//! The inner kernel computes a block of C in registers, with the SIMD width picked at run time by `pulp`
//! (AVX-512, AVX2/FMA or scalar): [`MR`] rows x 2 vectors with AVX-512 (16 accumulators of its 32 registers), 4
//! rows x 3 vectors with narrower vectors (12 of AVX2's 16; `strip_panels`). No
//! `unsafe`: loads and stores go through `bytemuck`'s unaligned reads, which compile to plain vector moves.

use pulp::{Simd, WithSimd};
use rayon::prelude::*;

use crate::grow;

/// Rows of C computed per register block (and the panel height of [`PackedLhs`]).
pub const MR: usize = 8;
/// The right operand's width and C's width must be multiples of this: two vectors of the widest SIMD (AVX-512).
pub const COL_ALIGN: usize = 32;

/// A left operand `rows x depth`, stored as panels of [`MR`] rows (zero-padded): for panel `p` and depth index `k`,
/// the [`MR`] values `A[p·MR + i][k]` are consecutive.
#[derive(Clone, Debug, PartialEq)]
pub struct PackedLhs {
    rows: usize,
    depth: usize,
    data: Vec<f32>,
}

impl PackedLhs {
    /// Packs `A[row][k] = value(row, k)`.
    pub fn from_fn(rows: usize, depth: usize, value: impl Fn(usize, usize) -> f32) -> Self {
        let panels = rows.div_ceil(MR);
        let mut data = vec![0f32; panels * depth * MR];
        for (p, panel) in data.chunks_exact_mut(depth * MR).enumerate() {
            for (k, column) in panel.chunks_exact_mut(MR).enumerate() {
                for (i, v) in column.iter_mut().enumerate() {
                    let row = p * MR + i;
                    if row < rows {
                        *v = value(row, k);
                    }
                }
            }
        }
        Self { rows, depth, data }
    }

    /// A zero `rows x depth` operand, to be filled with [`PackedLhs::fill_row`] or [`PackedLhs::set`].
    pub fn zeros(rows: usize, depth: usize) -> Self {
        Self { rows, depth, data: vec![0f32; rows.div_ceil(MR) * depth * MR] }
    }

    /// Sets `A[row][k0 + j] = values[j]`.
    ///
    /// # Panics
    /// If the row or the range is out of range (a programming error).
    pub fn fill_row(&mut self, row: usize, k0: usize, values: &[f32]) {
        assert!(row < self.rows && k0 + values.len() <= self.depth, "PackedLhs::fill_row out of range");
        let start = ((row / MR) * self.depth + k0) * MR + row % MR;
        for (dst, &v) in self.data[start..].iter_mut().step_by(MR).zip(values) {
            *dst = v;
        }
    }

    /// Sets `A[row][k]`.
    ///
    /// # Panics
    /// If `row` or `k` is out of range (a programming error).
    pub fn set(&mut self, row: usize, k: usize, value: f32) {
        assert!(row < self.rows && k < self.depth, "PackedLhs::set out of range");
        self.data[((row / MR) * self.depth + k) * MR + row % MR] = value;
    }

    /// The row panels, each [`MR`] rows (the last zero-padded) by `depth`: for depth index `k`, row `i` of the
    /// panel is at `k·MR + i`.
    pub fn panels_mut(&mut self) -> std::slice::ChunksExactMut<'_, f32> {
        self.data.chunks_exact_mut((self.depth * MR).max(1))
    }

    /// Rows of A (before padding).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Rows of C that [`gemm`] writes: `rows` rounded up to a multiple of [`MR`].
    pub fn padded_rows(&self) -> usize {
        self.rows.div_ceil(MR) * MR
    }

    /// The shared dimension.
    pub fn depth(&self) -> usize {
        self.depth
    }
}

/// `C = A · B`: `b` holds `A.depth()` rows of `ncols` values at row stride `ldb`; `c` receives
/// `A.padded_rows()` rows of `ncols` rounded up to [`COL_ALIGN`] values at row stride `ldc` (the padding rows and
/// columns get zeros).
///
/// # Panics
/// If a slice is too short for the strides (programming errors).
pub fn gemm(a: &PackedLhs, b: &[f32], ldb: usize, ncols: usize, c: &mut [f32], ldc: usize) {
    gemm_panels(a, 0..a.rows.div_ceil(MR), b, ldb, ncols, c, ldc);
}

/// [`gemm`] with A's row panels split across the threads of the current rayon pool (each task its own rows of
/// C, the same sums as [`gemm`]'s, so the result is identical): for the small layers that run one at a time.
///
/// # Panics
/// As [`gemm`].
pub fn gemm_parallel(a: &PackedLhs, b: &[f32], ldb: usize, ncols: usize, c: &mut [f32], ldc: usize) {
    let panels = a.rows.div_ceil(MR);
    let tasks = rayon::current_num_threads().clamp(1, panels.max(1));
    if tasks == 1 {
        return gemm(a, b, ldb, ncols, c, ldc);
    }
    let per_task = panels.div_ceil(tasks);
    c[..panels * MR * ldc].par_chunks_mut(per_task * MR * ldc).enumerate().for_each(|(task, c_task)| {
        let first = task * per_task;
        gemm_panels(a, first..(first + per_task).min(panels), b, ldb, ncols, c_task, ldc);
    });
}

/// `C += A · B`, with the operands as in [`gemm`] (the padding rows of C get nothing added).
///
/// # Panics
/// As [`gemm`].
pub fn gemm_accumulate(a: &PackedLhs, b: &[f32], ldb: usize, ncols: usize, c: &mut [f32], ldc: usize) {
    gemm_depth(a, 0..a.depth, true, b, ldb, ncols, c, ldc);
}

/// `C (+)= A[:, depth] · B` for the shared-dimension range `depth` of A only, `b` holding its `depth.len()` rows;
/// with `accumulate`, added to C. Operands as in [`gemm`].
///
/// # Panics
/// As [`gemm`], and if `depth` is out of A's range.
#[allow(clippy::too_many_arguments)]
pub fn gemm_depth(
    a: &PackedLhs,
    depth: std::ops::Range<usize>,
    accumulate: bool,
    b: &[f32],
    ldb: usize,
    ncols: usize,
    c: &mut [f32],
    ldc: usize,
) {
    gemm_blocks(a, 0..a.rows.div_ceil(MR), depth, accumulate, b, ldb, ncols, c, ldc, Options::default());
}

/// [`gemm`] for the row panels `panels` of A only (rows `panels.start·MR ..`): `c` receives
/// `panels.len()·MR` rows.
pub fn gemm_panels(
    a: &PackedLhs,
    panels: std::ops::Range<usize>,
    b: &[f32],
    ldb: usize,
    ncols: usize,
    c: &mut [f32],
    ldc: usize,
) {
    gemm_blocks(a, panels, 0..a.depth, false, b, ldb, ncols, c, ldc, Options::default());
}

/// What [`gemm_panels_then`] does to each value of C once its sum is complete: `v + bias[row]` (rows past the
/// bias's end unchanged), then clamped to `[lo, hi]` if set (NaN stays NaN, as with `f32::clamp`). Done while the
/// block of C is still in L1, instead of in a pass of its own. Crate-internal: the bounds must be ordered
/// (`f32::clamp` asserts it), which the crate's only user, ReLU6, guarantees.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Epilogue<'a> {
    /// Per row of A (absolute row index).
    pub(crate) bias: &'a [f32],
    /// Bounds of the clamp (ReLU6: 0 and 6), `lo <= hi`.
    pub(crate) clamp: Option<(f32, f32)>,
}

/// [`gemm_panels`] followed by `epilogue` on every value written.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm_panels_then(
    a: &PackedLhs,
    panels: std::ops::Range<usize>,
    b: &[f32],
    ldb: usize,
    ncols: usize,
    c: &mut [f32],
    ldc: usize,
    epilogue: Epilogue<'_>,
) {
    let options = Options { epilogue: Some(epilogue), wide: false };
    gemm_blocks(a, panels, 0..a.depth, false, b, ldb, ncols, c, ldc, options);
}

/// What a product does besides `C (+)= A · B`.
#[derive(Clone, Copy, Debug, Default)]
struct Options<'a> {
    /// Applied to C once its sums are complete.
    epilogue: Option<Epilogue<'a>>,
    /// With AVX-512, column strips of three vectors instead of two where C's width is a multiple of them
    /// (narrower vectors always use three).
    wide: bool,
}

/// [`gemm`] with column strips of three vectors (48 columns, 24 accumulators) where C's width is a multiple of
/// 48 and the CPU has AVX-512: each row panel of A is then read once per 48 columns of B instead of per 32. For
/// products with a large, streamed left operand and few columns (F(2x2)'s filters, 1.7 MB per ξ for up0's
/// convA, against 96 columns): 0.89-1.02x the time there; on MobileNetV2's 1x1 convolutions it was slower
/// (BENCHMARKS.md). Without AVX-512 it is [`gemm`], which uses three-vector strips there anyway. The sums are the
/// same, in the same order, as [`gemm`]'s.
///
/// # Panics
/// As [`gemm`].
pub fn gemm_wide(a: &PackedLhs, b: &[f32], ldb: usize, ncols: usize, c: &mut [f32], ldc: usize) {
    let options = Options { epilogue: None, wide: true };
    gemm_blocks(a, 0..a.rows.div_ceil(MR), 0..a.depth, false, b, ldb, ncols, c, ldc, options);
}

/// Rows of B per block of the shared dimension.
const DEPTH_BLOCK: usize = 256;

/// `C (+)= A[panels, depth] · B` in blocks of [`DEPTH_BLOCK`] of the shared dimension, so that a block of B stays
/// in cache across all panels of A; `b` starts at row `depth.start`. An empty `depth` without `accumulate` still
/// writes C (zeros). The `epilogue` comes with the last block.
#[allow(clippy::too_many_arguments)]
fn gemm_blocks(
    a: &PackedLhs,
    panels: std::ops::Range<usize>,
    depth: std::ops::Range<usize>,
    accumulate: bool,
    b: &[f32],
    ldb: usize,
    ncols: usize,
    c: &mut [f32],
    ldc: usize,
    options: Options<'_>,
) {
    if depth.is_empty() {
        if !accumulate {
            gemm_block(a, panels, depth, false, b, ldb, ncols, c, ldc, options);
        }
        return;
    }
    for (i, k0) in depth.clone().step_by(DEPTH_BLOCK).enumerate() {
        let block = k0..(k0 + DEPTH_BLOCK).min(depth.end);
        let rows = &b[((k0 - depth.start) * ldb).min(b.len())..];
        let last = block.end == depth.end;
        let then = Options { epilogue: options.epilogue.filter(|_| last), ..options };
        gemm_block(a, panels.clone(), block, accumulate || i > 0, rows, ldb, ncols, c, ldc, then);
    }
}

/// `C (+)= A[panels, depth] · B`, `b` starting at row `depth.start`; with `accumulate`, added to C.
#[allow(clippy::too_many_arguments)]
fn gemm_block(
    a: &PackedLhs,
    panels: std::ops::Range<usize>,
    depth: std::ops::Range<usize>,
    accumulate: bool,
    b: &[f32],
    ldb: usize,
    ncols: usize,
    c: &mut [f32],
    ldc: usize,
    Options { epilogue, wide }: Options<'_>,
) {
    let (kd, a_depth) = (depth.len(), a.depth);
    let c_cols = ncols.div_ceil(COL_ALIGN) * COL_ALIGN;
    assert!(ldb >= ncols && ldc >= c_cols, "gemm: strides shorter than the rows");
    assert!(panels.end <= a.rows.div_ceil(MR) && depth.end <= a_depth, "gemm: panels out of range");
    if kd > 0 {
        assert!(b.len() >= (kd - 1) * ldb + ncols, "gemm: right operand too short");
    }
    assert!(c.len() >= (panels.len().max(1) * MR - 1) * ldc + c_cols, "gemm: output too short");
    pulp::Arch::new().dispatch(GemmOp { a, panels, depth, accumulate, b, ldb, ncols, c, ldc, epilogue, wide });
}

struct GemmOp<'a> {
    a: &'a PackedLhs,
    panels: std::ops::Range<usize>,
    depth: std::ops::Range<usize>,
    accumulate: bool,
    b: &'a [f32],
    ldb: usize,
    ncols: usize,
    c: &'a mut [f32],
    ldc: usize,
    epilogue: Option<Epilogue<'a>>,
    /// Strips of three vectors where C's width allows ([`gemm_wide`]).
    wide: bool,
}

/// The SIMD width (floats) of AVX-512, whose 32 registers hold a full [`MR`]-row register block.
const WIDE_LANES: usize = 16;

impl WithSimd for GemmOp<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let Self { a, panels, depth: k_range, accumulate, b, ldb, ncols, c, ldc, epilogue, wide } = self;
        let lanes = lanes::<S>();
        let c_cols = ncols.div_ceil(COL_ALIGN) * COL_ALIGN;
        // Strips of three vectors: with AVX-512 only where asked ([`gemm_wide`]: 24 accumulators of its 32
        // registers), without an epilogue and where C's width is a multiple of them; with narrower vectors
        // ([`strip_panels`]' 4-row blocks, 12 accumulators) always, the last strip one or two vectors wide.
        let narrow = lanes < WIDE_LANES;
        let three = narrow || (wide && epilogue.is_none() && c_cols.is_multiple_of(3 * lanes));
        let main_nv = if three { 3 } else { 2 };
        let main_cols = c_cols - c_cols % (main_nv * lanes);
        let depth = k_range.len();
        // Column strips outside, row panels inside: a strip of B (`depth x 2·lanes`, 32 KB for a 256-deep block
        // with AVX-512; 48 KB with three vectors; 24 KB for AVX2's three) stays in L1 while every panel of A
        // passes over it. A strided strip is copied into a contiguous one first: rows of B a multiple of 256
        // bytes apart map to a fraction of L1's sets, so the strip would not stay there (320 columns, an im2col
        // of the 15x20 maps: 75 instead of 150 GFLOP/s).
        // The last strip of a width that is not a multiple of the strip's is copied too, zero-padded.
        let pack = panels.len() > 1;
        // Taken out of the thread-local and put back, not borrowed in a closure: closures do not inherit the
        // SIMD target features of this function.
        let mut strip = STRIP.take();
        grow(&mut strip, depth * main_nv * lanes);
        let strips = (0..main_cols).step_by(main_nv * lanes).map(|j0| (j0, main_nv));
        let last = (main_cols < c_cols).then_some((main_cols, (c_cols - main_cols) / lanes));
        for (j0, nv) in strips.chain(last) {
            let nr = nv * lanes;
            let width = ncols.saturating_sub(j0).min(nr);
            let (b, ldb, jb) = if (pack && ldb != nr) || width < nr {
                let strip = &mut strip[..depth * nr];
                match nv {
                    1 => copy_strip::<S, 1>(b, ldb, j0, width, strip),
                    2 => copy_strip::<S, 2>(b, ldb, j0, width, strip),
                    _ => copy_strip::<S, 3>(b, ldb, j0, width, strip),
                }
                (&*strip, nr, 0)
            } else {
                (b, ldb, j0)
            };
            let c = (&mut *c, ldc, j0);
            let panels = panels.clone();
            // Two copies of each kernel, so that the one without an epilogue is exactly the plain product.
            match (epilogue.is_some(), nv) {
                (true, 1) => {
                    strip_panels::<S, true, 1>(simd, a, panels, &k_range, accumulate, (b, ldb, jb), c, epilogue)
                }
                (true, 2) => {
                    strip_panels::<S, true, 2>(simd, a, panels, &k_range, accumulate, (b, ldb, jb), c, epilogue)
                }
                (true, _) => {
                    strip_panels::<S, true, 3>(simd, a, panels, &k_range, accumulate, (b, ldb, jb), c, epilogue)
                }
                (false, 1) => strip_panels::<S, false, 1>(simd, a, panels, &k_range, accumulate, (b, ldb, jb), c, None),
                (false, 2) => strip_panels::<S, false, 2>(simd, a, panels, &k_range, accumulate, (b, ldb, jb), c, None),
                (false, _) => strip_panels::<S, false, 3>(simd, a, panels, &k_range, accumulate, (b, ldb, jb), c, None),
            }
        }
        STRIP.set(strip);
    }
}

/// Copies columns `j0..j0 + width` of B's `strip.len() / (NV·lanes)` rows into `strip`, rows of `NV` vectors,
/// zero-padded past `width`.
#[inline(always)]
fn copy_strip<S: Simd, const NV: usize>(b: &[f32], ldb: usize, j0: usize, width: usize, strip: &mut [f32]) {
    let lanes = lanes::<S>();
    let nr = NV * lanes;
    let rows = strip.chunks_exact_mut(nr).enumerate();
    if width == nr {
        // NV vector moves per row: `copy_from_slice` of a length not known here calls `memmove`, whose call
        // costs as much as these 64 to 192 bytes.
        for (k, dst) in rows {
            let src = &b[k * ldb + j0..k * ldb + j0 + nr];
            for v in 0..NV {
                store::<S>(&mut dst[v * lanes..(v + 1) * lanes], load::<S>(&src[v * lanes..(v + 1) * lanes]));
            }
        }
    } else {
        // With strips narrower than COL_ALIGN the last strips may lie wholly in C's padding: width 0, and B has
        // no column there to slice.
        for (k, dst) in rows {
            if width > 0 {
                dst[..width].copy_from_slice(&b[k * ldb + j0..k * ldb + j0 + width]);
            }
            dst[width..].fill(0.0);
        }
    }
}

thread_local! {
    /// The current strip of B, copied contiguous ([`GemmOp`]).
    static STRIP: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// `C[:, j0..j0 + NV·lanes] (+)= A[panels, k_range] · B_strip` for one strip of B (`b` with its row stride and the
/// strip's first column) and of C, then the `epilogue` (only with `THEN`).
///
/// With 16 floats a vector (AVX-512's 32 registers) a panel's [`MR`] rows are one register block of
/// `MR x NV` accumulators. With narrower vectors (AVX2's 16 registers) `MR x 2` accumulators plus the strip's
/// vectors and the broadcast do not fit: the compiler kept four accumulators on the stack, a store and a reload
/// per FMA (AMD EPYC, 29-38 GFLOP/s of one core's ~78). There the panel is computed as blocks of
/// [`NARROW_ROWS`] rows, each reading the strip again from L1, with strips of three vectors (BENCHMARKS.md).
/// Each value of C is the same sum in the same order either way.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn strip_panels<S: Simd, const THEN: bool, const NV: usize>(
    simd: S,
    a: &PackedLhs,
    panels: std::ops::Range<usize>,
    k_range: &std::ops::Range<usize>,
    accumulate: bool,
    b: (&[f32], usize, usize),
    c: (&mut [f32], usize, usize),
    epilogue: Option<Epilogue<'_>>,
) {
    // One-vector strips keep MR rows: 8 accumulators, as many as hide the FMA latency on two FMA units.
    if lanes::<S>() >= WIDE_LANES || NV == 1 {
        strip_rows::<S, THEN, NV, MR>(simd, a, panels, k_range, accumulate, b, c, epilogue)
    } else {
        strip_rows::<S, THEN, NV, NARROW_ROWS>(simd, a, panels, k_range, accumulate, b, c, epilogue)
    }
}

/// Rows of a register block with vectors narrower than AVX-512's ([`strip_panels`]): 4 x 3 accumulators, three
/// strip vectors and a broadcast, AVX2's 16 registers.
const NARROW_ROWS: usize = 4;

/// [`strip_panels`] with register blocks of `ROWS` rows (a divisor of [`MR`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn strip_rows<S: Simd, const THEN: bool, const NV: usize, const ROWS: usize>(
    simd: S,
    a: &PackedLhs,
    panels: std::ops::Range<usize>,
    k_range: &std::ops::Range<usize>,
    accumulate: bool,
    (b, ldb, jb): (&[f32], usize, usize),
    (c, ldc, j0): (&mut [f32], usize, usize),
    epilogue: Option<Epilogue<'_>>,
) {
    const { assert!(MR.is_multiple_of(ROWS)) };
    let lanes = lanes::<S>();
    let nr = NV * lanes;
    let depth = k_range.len();
    let size = (a.depth * MR).max(1);
    for (p, full_panel) in a.data.chunks_exact(size).skip(panels.start).take(panels.len()).enumerate() {
        let panel = &full_panel[k_range.start * MR..k_range.end * MR];
        for r0 in (0..MR).step_by(ROWS) {
            let c_block = &mut c[(p * MR + r0) * ldc..];
            let mut acc = [[simd.splat_f32s(0.0); NV]; ROWS];
            if accumulate {
                for (i, row_acc) in acc.iter_mut().enumerate() {
                    let row = &c_block[i * ldc + j0..i * ldc + j0 + nr];
                    for (v, acc) in row_acc.iter_mut().enumerate() {
                        *acc = load::<S>(&row[v * lanes..(v + 1) * lanes]);
                    }
                }
            }
            for k in 0..depth {
                let row = &b[k * ldb + jb..k * ldb + jb + nr];
                let mut bv = [simd.splat_f32s(0.0); NV];
                for (v, bv) in bv.iter_mut().enumerate() {
                    *bv = load::<S>(&row[v * lanes..(v + 1) * lanes]);
                }
                let col = &panel[k * MR + r0..k * MR + r0 + ROWS];
                for i in 0..ROWS {
                    let av = simd.splat_f32s(col[i]);
                    for v in 0..NV {
                        acc[i][v] = simd.mul_add_f32s(av, bv[v], acc[i][v]);
                    }
                }
            }
            for (i, row_acc) in acc.iter().enumerate() {
                let out = &mut c_block[i * ldc + j0..i * ldc + j0 + nr];
                for (v, &acc) in row_acc.iter().enumerate() {
                    store::<S>(&mut out[v * lanes..(v + 1) * lanes], acc);
                }
                let Some(Epilogue { bias, clamp }) = epilogue.filter(|_| THEN) else { continue };
                let Some(&b) = bias.get((panels.start + p) * MR + r0 + i) else { continue };
                match clamp {
                    Some((lo, hi)) => out.iter_mut().for_each(|v| *v = (*v + b).clamp(lo, hi)),
                    None => out.iter_mut().for_each(|v| *v += b),
                }
            }
        }
    }
}

/// Floats per vector of `S`.
#[inline(always)]
pub(crate) fn lanes<S: Simd>() -> usize {
    std::mem::size_of::<S::f32s>() / std::mem::size_of::<f32>()
}

/// One vector from `lanes` unaligned values.
#[inline(always)]
pub(crate) fn load<S: Simd>(values: &[f32]) -> S::f32s {
    bytemuck::pod_read_unaligned(bytemuck::cast_slice(values))
}

/// One vector into `lanes` values.
#[inline(always)]
pub(crate) fn store<S: Simd>(out: &mut [f32], v: S::f32s) {
    bytemuck::cast_slice_mut::<f32, u8>(out).copy_from_slice(bytemuck::bytes_of(&v));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    #[test]
    fn matches_the_plain_product_on_odd_shapes() {
        let mut seed = 3;
        // Widths that are not a multiple of the strip (1, 20, 45, 300) are zero-padded to COL_ALIGN in C.
        let shapes = [
            (1, 1, 32, 0),
            (7, 5, 32, 3),
            (13, 114, 64, 0),
            (46, 3, 96, 17),
            (9, 600, 32, 1),
            (1, 4, 1, 0),
            (17, 9, 20, 0),
            (8, 300, 45, 2),
            (24, 40, 300, 0),
            // Widths that are multiples of 48 (three-vector strips on AVX-512), one deeper than a block.
            (13, 300, 96, 0),
            (9, 70, 80, 3),
            (17, 9, 288, 0),
        ];
        for &(rows, depth, ncols, ldb_extra) in &shapes {
            let a: Vec<f32> = (0..rows * depth).map(|_| lcg(&mut seed)).collect();
            let ldb = ncols + ldb_extra;
            let b: Vec<f32> = (0..depth * ldb).map(|_| lcg(&mut seed)).collect();
            let packed = PackedLhs::from_fn(rows, depth, |r, k| a[r * depth + k]);
            let c_cols = ncols.div_ceil(COL_ALIGN) * COL_ALIGN;
            let ldc = c_cols + 5;
            let mut c = vec![f32::NAN; packed.padded_rows() * ldc];
            gemm(&packed, &b, ldb, ncols, &mut c, ldc);
            // The three-vector strips give the same sums in the same order.
            let mut c_wide = vec![f32::NAN; packed.padded_rows() * ldc];
            gemm_wide(&packed, &b, ldb, ncols, &mut c_wide, ldc);
            assert!(c.iter().zip(&c_wide).all(|(x, y)| x.to_bits() == y.to_bits()), "gemm_wide {rows}x{depth}x{ncols}");
            for r in 0..packed.padded_rows() {
                for j in 0..c_cols {
                    let want: f64 = if r < rows && j < ncols {
                        (0..depth).map(|k| f64::from(a[r * depth + k]) * f64::from(b[k * ldb + j])).sum()
                    } else {
                        0.0
                    };
                    let got = f64::from(c[r * ldc + j]);
                    assert!((got - want).abs() <= 1e-5 * (1.0 + want.abs()), "{rows}x{depth}x{ncols} [{r},{j}]");
                }
            }
        }
    }

    /// `A · B` (one depth block) on the given SIMD level, in C padded to COL_ALIGN.
    fn product_on<S: pulp::Simd>(
        simd: S,
        rows: usize,
        depth: usize,
        ncols: usize,
        seed: &mut u64,
    ) -> (Vec<f32>, Vec<f64>) {
        let a: Vec<f32> = (0..rows * depth).map(|_| lcg(seed)).collect();
        let b: Vec<f32> = (0..depth * ncols).map(|_| lcg(seed)).collect();
        let packed = PackedLhs::from_fn(rows, depth, |r, k| a[r * depth + k]);
        let ldc = ncols.div_ceil(COL_ALIGN) * COL_ALIGN;
        let mut c = vec![f32::NAN; packed.padded_rows() * ldc];
        let panels = 0..rows.div_ceil(MR);
        let op = GemmOp {
            a: &packed,
            panels,
            depth: 0..depth,
            accumulate: false,
            b: &b,
            ldb: ncols,
            ncols,
            c: &mut c,
            ldc,
            epilogue: None,
            wide: false,
        };
        simd.vectorize(op);
        let want = (0..packed.padded_rows() * ldc)
            .map(|i| {
                let (r, j) = (i / ldc, i % ldc);
                if r < rows && j < ncols {
                    (0..depth).map(|k| f64::from(a[r * depth + k]) * f64::from(b[k * ncols + j])).sum()
                } else {
                    0.0
                }
            })
            .collect();
        (c, want)
    }

    /// Every SIMD level the machine has, not only the widest, which `Arch` picks: AVX2's 16-column strips are
    /// narrower than COL_ALIGN, so that the last strip of a narrow product lies wholly in C's padding, which an
    /// AVX-512 machine never runs otherwise.
    #[test]
    fn every_simd_level_matches_the_plain_product() {
        let mut seed = 11;
        let check = |level: &str, (c, want): (Vec<f32>, Vec<f64>)| {
            for (i, (&got, &want)) in c.iter().zip(&want).enumerate() {
                assert!((f64::from(got) - want).abs() <= 1e-5 * (1.0 + want.abs()), "{level}: element {i}");
            }
        };
        // Widths whose last AVX2 strip (three vectors, 24 columns) is one or two vectors (20, 45, 300), none (96).
        for (rows, depth, ncols) in [(7, 5, 1), (13, 114, 20), (17, 9, 45), (3, 40, 300), (9, 70, 96), (16, 3, 64)] {
            let mut s = seed;
            check("scalar", product_on(pulp::Scalar::new(), rows, depth, ncols, &mut s));
            #[cfg(target_arch = "x86_64")]
            if let Some(v3) = pulp::x86::V3::try_new() {
                let mut s = seed;
                check("AVX2", product_on(v3, rows, depth, ncols, &mut s));
            }
            #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
            if let Some(v4) = pulp::x86::V4::try_new() {
                let mut s = seed;
                check("AVX-512", product_on(v4, rows, depth, ncols, &mut s));
            }
            seed = s;
        }
    }

    /// `C0 + A[panels] · B`, then `+ bias[row]` and a clamp to [-0.5, 0.5], on the given SIMD level, beside the
    /// same in f64 (C's padding rows and columns included).
    fn fused_on<S: pulp::Simd>(
        simd: S,
        (rows, depth, ncols): (usize, usize, usize),
        panels: std::ops::Range<usize>,
        seed: &mut u64,
    ) -> (Vec<f32>, Vec<f64>) {
        let a: Vec<f32> = (0..rows * depth).map(|_| lcg(seed)).collect();
        let b: Vec<f32> = (0..depth * ncols).map(|_| lcg(seed)).collect();
        // Shorter than the padded rows: the rows past its end get no bias.
        let bias: Vec<f32> = (0..rows).map(|_| lcg(seed)).collect();
        let packed = PackedLhs::from_fn(rows, depth, |r, k| a[r * depth + k]);
        let ldc = ncols.div_ceil(COL_ALIGN) * COL_ALIGN;
        let c0: Vec<f32> = (0..panels.len() * MR * ldc).map(|_| lcg(seed)).collect();
        let mut c = c0.clone();
        let epilogue = Some(Epilogue { bias: &bias, clamp: Some((-0.5, 0.5)) });
        let (b_ref, panels_ref) = (&b, panels.clone());
        let op = GemmOp {
            a: &packed,
            panels,
            depth: 0..depth,
            accumulate: true,
            b: b_ref,
            ldb: ncols,
            ncols,
            c: &mut c,
            ldc,
            epilogue,
            wide: false,
        };
        simd.vectorize(op);
        let want = (0..c0.len())
            .map(|i| {
                let (r, j) = (panels_ref.start * MR + i / ldc, i % ldc);
                let sum = if r < rows && j < ncols {
                    (0..depth).map(|k| f64::from(a[r * depth + k]) * f64::from(b[k * ncols + j])).sum()
                } else {
                    0.0
                };
                let v = f64::from(c0[i]) + sum;
                match bias.get(r) {
                    Some(&bias) => (v + f64::from(bias)).clamp(-0.5, 0.5),
                    None => v,
                }
            })
            .collect();
        (c, want)
    }

    /// The accumulating product with the bias-and-clamp epilogue on every SIMD level the machine has: AVX2's
    /// 4-row blocks index C and the bias by block, and its one- and three-vector strips take the epilogue too.
    #[test]
    fn every_simd_level_accumulates_and_applies_the_epilogue() {
        let mut seed = 13;
        let check = |level: &str, shape, (c, want): (Vec<f32>, Vec<f64>)| {
            for (i, (&got, &want)) in c.iter().zip(&want).enumerate() {
                assert!((f64::from(got) - want).abs() <= 1e-5 * (1.0 + want.abs()), "{level} {shape:?}: element {i}");
            }
        };
        let cases = [
            ((7, 5, 1), 0..1),
            ((13, 114, 20), 1..2),
            ((17, 9, 45), 0..3),
            ((30, 40, 300), 1..4),
            ((16, 70, 96), 0..2),
        ];
        for (shape, panels) in cases {
            let mut s = seed;
            check("scalar", shape, fused_on(pulp::Scalar::new(), shape, panels.clone(), &mut s));
            #[cfg(target_arch = "x86_64")]
            if let Some(v3) = pulp::x86::V3::try_new() {
                let mut s = seed;
                check("AVX2", shape, fused_on(v3, shape, panels.clone(), &mut s));
            }
            #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
            if let Some(v4) = pulp::x86::V4::try_new() {
                let mut s = seed;
                check("AVX-512", shape, fused_on(v4, shape, panels.clone(), &mut s));
            }
            seed = s;
        }
    }

    #[test]
    fn the_parallel_product_equals_the_serial_one_on_any_pool() {
        let mut seed = 5;
        // Panel counts below, at and above the thread counts; rows off the panel height; one panel.
        for (rows, depth, ncols) in [(1, 3, 20), (7, 5, 33), (17, 48, 300), (144, 48, 300), (41, 260, 64)] {
            let a: Vec<f32> = (0..rows * depth).map(|_| lcg(&mut seed)).collect();
            let b: Vec<f32> = (0..depth * ncols).map(|_| lcg(&mut seed)).collect();
            let packed = PackedLhs::from_fn(rows, depth, |r, k| a[r * depth + k]);
            let ldc = ncols.div_ceil(COL_ALIGN) * COL_ALIGN + 3;
            let mut want = vec![f32::NAN; packed.padded_rows() * ldc];
            gemm(&packed, &b, ncols, ncols, &mut want, ldc);
            for threads in [1, 2, 3, 4] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut got = vec![f32::NAN; packed.padded_rows() * ldc];
                pool.install(|| gemm_parallel(&packed, &b, ncols, ncols, &mut got, ldc));
                // Row ends past the padded width are left as they were (NaN) by both.
                let same = got.iter().zip(&want).all(|(g, w)| g.to_bits() == w.to_bits());
                assert!(same, "{rows}x{depth}x{ncols} on {threads} threads");
            }
        }
    }

    #[test]
    fn the_epilogue_equals_a_bias_and_clamp_pass_after_the_product() {
        let mut seed = 9;
        // Depth over one block (the epilogue comes with the last), panels not starting at 0, a bias shorter
        // than the padded rows, and a NaN that must stay NaN through the clamp.
        for (rows, depth, ncols, panels, clamp) in
            [(13, 300, 45, 1..2, Some((0.0, 6.0))), (20, 7, 64, 0..3, None), (9, 40, 20, 0..2, Some((-0.5, 0.5)))]
        {
            let mut a: Vec<f32> = (0..rows * depth).map(|_| 4.0 * lcg(&mut seed)).collect();
            a[depth] = f32::NAN;
            let b: Vec<f32> = (0..depth * ncols).map(|_| lcg(&mut seed)).collect();
            let bias: Vec<f32> = (0..rows).map(|_| lcg(&mut seed)).collect();
            let packed = PackedLhs::from_fn(rows, depth, |r, k| a[r * depth + k]);
            let ldc = ncols.div_ceil(COL_ALIGN) * COL_ALIGN;
            let n = panels.len() * MR * ldc;
            let mut want = vec![0.0; n];
            gemm_panels(&packed, panels.clone(), &b, ncols, ncols, &mut want, ldc);
            for (i, row) in want.chunks_exact_mut(ldc).enumerate() {
                let Some(&bias) = bias.get(panels.start * MR + i) else { continue };
                for v in row {
                    *v = match clamp {
                        Some((lo, hi)) => (*v + bias).clamp(lo, hi),
                        None => *v + bias,
                    };
                }
            }
            let mut got = vec![0.0; n];
            let epilogue = Epilogue { bias: &bias, clamp };
            gemm_panels_then(&packed, panels.clone(), &b, ncols, ncols, &mut got, ldc, epilogue);
            let same = got.iter().zip(&want).all(|(g, w)| g.to_bits() == w.to_bits());
            assert!(same, "{rows}x{depth}x{ncols}, panels {panels:?}");
            assert_eq!(got.iter().filter(|v| v.is_nan()).count(), usize::from(panels.start == 0) * ldc);
        }
    }

    #[test]
    #[should_panic(expected = "output too short")]
    fn an_output_without_room_for_the_padded_width_is_refused() {
        let packed = PackedLhs::from_fn(1, 1, |_, _| 1.0);
        // 20 columns are written as 32: 8 padded rows of 32 need 256 values.
        let mut c = vec![0.0; 7 * 32 + 20];
        gemm(&packed, &[0.0; 20], 20, 20, &mut c, 32);
    }
}
