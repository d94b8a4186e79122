//! 3x3 convolution (stride 1, zero padding 1, bias) by Winograd's minimal filtering F(4x4, 3x3) (Lavin & Gray,
//! "Fast Algorithms for Convolutional Neural Networks", 2016), with interpolation points 0, ±1, ±2 and ∞.
//!
//! Each 4x4 output tile needs one 6x6 input tile: `Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A`. Over all tiles and
//! channels the element-wise product becomes 36 independent GEMMs `M_ξ = U_ξ · V_ξ` (`c_out x c_in` times
//! `c_in x tiles`), which need 36 multiplies per tile and channel pair instead of the direct method's 144: a
//! quarter of the arithmetic. The filter transform `U = G g Gᵀ` is done once, in f64, at construction.
//!
//! The input may be several NCHW tensors read as one channel concatenation, some of them resized as they are
//! read ([`crate::conv_input`]: the decoder's `cat([resize(x), skip, resize(prior)])` is never built), and the
//! bias and activation are applied in the output transform, which writes the tiles straight into the output.
//!
//! The transforms run with the widest SIMD the CPU has; on CPUs with AVX-512 the column-phase split of the input
//! rows and the interleave of the output tiles are done 16 tiles at a time in registers (module `avx512`).
//!
//! Work is split into chunks of up to 64 tiles (raster order) whose transformed input fits the L2 cache; a layer
//! with few chunks runs its input channels, 36 GEMMs and output channels in parallel inside each chunk instead, so
//! that small, deep layers use every thread too.

use rayon::prelude::*;

use crate::conv_input::{Input, InputPlanes, PlaneRows};
use crate::gemm::{COL_ALIGN, MR, PackedLhs, gemm};
use crate::{KernelError, grow};

/// Output tile side (F(4x4, 3x3)).
const TILE: usize = 4;
/// Input tile side: output tile + kernel - 1.
const ALPHA: usize = 6;
/// Transform elements per tile.
const XI: usize = ALPHA * ALPHA;

/// `G` (6x3): the filter transform.
const G: [[f64; 3]; ALPHA] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

/// The activation applied after the bias.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Activation {
    /// None.
    Identity,
    /// `max(x, slope·x)` for a slope in [0, 1].
    LeakyRelu(f32),
}

impl Activation {
    #[inline(always)]
    pub(crate) fn apply(self, x: f32) -> f32 {
        match self {
            Self::Identity => x,
            Self::LeakyRelu(slope) => {
                if x >= 0.0 {
                    x
                } else {
                    x * slope
                }
            }
        }
    }
}

/// One NCHW input tensor `[batch, channels, height, width]`, row-major, read as consecutive input channels.
#[derive(Clone, Copy, Debug)]
pub struct Planes<'a> {
    /// The values.
    pub data: &'a [f32],
    /// Its channel count.
    pub channels: usize,
}

/// Checks that `inputs` are `batch` images of `height x width` with `c_in` channels in all (the checks of
/// [`InputPlanes::new`]).
pub(crate) fn check_inputs(
    inputs: &[Planes<'_>],
    c_in: usize,
    batch: usize,
    height: usize,
    width: usize,
) -> Result<(), KernelError> {
    let inputs: Vec<Input> = inputs.iter().map(|&p| p.into()).collect();
    InputPlanes::new(&inputs, c_in, batch, height, width).map(drop)
}

/// A 3x3 convolution (stride 1, padding 1, with bias) with its filters transformed for F(4x4, 3x3).
#[derive(Clone, Debug, PartialEq)]
pub struct WinogradConv3x3 {
    c_in: usize,
    c_out: usize,
    /// `U_ξ` for the 36 transform elements, each `c_out x c_in`, packed for the GEMM.
    filters: Vec<PackedLhs>,
    bias: Vec<f32>,
}

/// Checks PyTorch's `weight` `[c_out, c_in, 3, 3]` and `bias` `[c_out]`, and transforms the filters for a Winograd
/// algorithm with filter transform `g_t` (`α x 3`): `U[o][c] = G g Gᵀ` (`α x α`, in f64), written straight into
/// the `α²` packed `c_out x c_in` operands, element `ξ = i·α + j`.
pub(crate) fn transformed_filters<const A: usize>(
    c_in: usize,
    c_out: usize,
    weight: &[f32],
    bias: &[f32],
    g_t: &[[f64; 3]; A],
) -> Result<Vec<PackedLhs>, KernelError> {
    if c_in == 0 || c_out == 0 {
        return Err(KernelError::Shape(format!("conv3x3 with {c_in} input and {c_out} output channels")));
    }
    if weight.len() != c_out * c_in * 9 || bias.len() != c_out {
        return Err(KernelError::Shape(format!(
            "conv3x3 {c_in} -> {c_out}: weight has {} values (expected {}), bias {} (expected {c_out})",
            weight.len(),
            c_out * c_in * 9,
            bias.len()
        )));
    }
    let mut filters = vec![PackedLhs::zeros(c_out, c_in); A * A];
    // One task per panel of MR output channels, writing that panel of every ξ's matrix (a training step
    // transforms every layer's filters again; serial, this was 4 % of a two-thread step).
    let mut per_xi: Vec<_> = filters.iter_mut().map(PackedLhs::panels_mut).collect();
    let panels: Vec<Vec<&mut [f32]>> =
        (0..c_out.div_ceil(MR)).map(|_| per_xi.iter_mut().filter_map(|xi| xi.next()).collect()).collect();
    panels.into_par_iter().enumerate().for_each(|(p, mut panel)| {
        let rows = (p * MR)..((p + 1) * MR).min(c_out);
        for (i, o) in rows.enumerate() {
            for (c, g) in weight[o * c_in * 9..][..c_in * 9].chunks_exact(9).enumerate() {
                // G g
                let gg: [[f64; 3]; A] = std::array::from_fn(|i| {
                    std::array::from_fn(|b| (0..3).map(|a| g_t[i][a] * f64::from(g[a * 3 + b])).sum())
                });
                for (xi, values) in panel.iter_mut().enumerate() {
                    let (i_row, j) = (xi / A, xi % A);
                    let u: f64 = (0..3).map(|b| gg[i_row][b] * g_t[j][b]).sum();
                    values[c * MR + i] = u as f32;
                }
            }
        }
    });
    Ok(filters)
}

impl WinogradConv3x3 {
    /// From PyTorch's layout: `weight` `[c_out, c_in, 3, 3]` and `bias` `[c_out]`.
    pub fn new(c_in: usize, c_out: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        let filters = transformed_filters(c_in, c_out, weight, bias, &G)?;
        Ok(Self { c_in, c_out, filters, bias: bias.to_vec() })
    }

    /// Input channels.
    pub fn c_in(&self) -> usize {
        self.c_in
    }

    /// Output channels.
    pub fn c_out(&self) -> usize {
        self.c_out
    }

    /// # Shapes
    /// `inputs` `[batch, c_i, height, width]` with `Σ c_i = c_in` → `[batch, c_out, height, width]`
    pub fn forward(
        &self,
        inputs: &[Planes<'_>],
        batch: usize,
        height: usize,
        width: usize,
        activation: Activation,
    ) -> Result<Vec<f32>, KernelError> {
        let inputs: Vec<Input> = inputs.iter().map(|&p| p.into()).collect();
        self.forward_inputs(&inputs, batch, height, width, activation)
    }

    /// [`WinogradConv3x3::forward`] on inputs of which some are resized as they are read.
    ///
    /// # Shapes
    /// `inputs` `[batch, c_i, h_i, w_i]` (`height x width` unless [`Input::Resized`]) with `Σ c_i = c_in` →
    /// `[batch, c_out, height, width]`
    pub fn forward_inputs(
        &self,
        inputs: &[Input<'_>],
        batch: usize,
        height: usize,
        width: usize,
        activation: Activation,
    ) -> Result<Vec<f32>, KernelError> {
        let inputs = InputPlanes::new(inputs, self.c_in, batch, height, width)?;
        let plane = height * width;
        let mut output = crate::buffers::zeroed(batch * self.c_out * plane);
        if plane == 0 {
            return Ok(output);
        }
        let grid = TileGrid::new(height, width, self.c_in);
        let per_image = grid.tiles().div_ceil(grid.chunk_tiles);
        let n_chunks = batch * per_image;
        // Few chunks (the small, deep layers): parallel inside each chunk instead.
        let inner = n_chunks < CHUNKS_PER_THREAD * rayon::current_num_threads();
        let pieces = output_pieces(&mut output, &grid, self.c_out, per_image);
        pieces.into_par_iter().enumerate().for_each_init(ChunkScratch::default, |scratch, (index, pieces)| {
            let image = index / per_image;
            let p0 = (index % per_image) * grid.chunk_tiles;
            let tiles = p0..(p0 + grid.chunk_tiles).min(grid.tiles());
            self.chunk(&inputs.image(image), &grid, tiles, activation, inner, scratch, pieces);
        });
        Ok(output)
    }

    /// Tiles `tiles` (raster order) of one image: input transform, 36 GEMMs, output transform with bias and
    /// activation, written into the chunk's output row `pieces` ([`output_pieces`]). `inner`: parallel over
    /// channels, ξ and output channels.
    #[allow(clippy::too_many_arguments)]
    fn chunk(
        &self,
        planes: &[PlaneRows<'_>],
        grid: &TileGrid,
        tiles: std::ops::Range<usize>,
        activation: Activation,
        inner: bool,
        scratch: &mut ChunkScratch,
        mut pieces: Vec<&mut [f32]>,
    ) {
        let ncols = grid.ncols;
        let segments = grid.segments(tiles);
        let kp = self.filters[0].padded_rows();
        // Every column a chunk uses is written before it is read, so the buffers are reused unzeroed (a shorter
        // last chunk leaves stale, finite values in columns nobody reads).
        grow(&mut scratch.v, self.c_in * XI * ncols);
        grow(&mut scratch.m, XI * kp * ncols);
        let (v, m) = (&mut scratch.v[..self.c_in * XI * ncols], &mut scratch.m[..XI * kp * ncols]);
        // V is [ξ][c_in][ncols] (each GEMM's right operand contiguous), except when the channels are transformed
        // in parallel: then [c_in][ξ][ncols], one disjoint block per channel.
        let (xi_stride, row_stride) = if inner { (ncols, XI * ncols) } else { (self.c_in * ncols, ncols) };
        if inner {
            v.par_chunks_mut(XI * ncols)
                .zip(planes.par_iter())
                .for_each_init(InputScratch::default, |buf, (vc, plane)| {
                    transform_channel(plane, grid, &segments, vc, xi_stride, buf)
                });
        } else {
            for (c, plane) in planes.iter().enumerate() {
                let vc = &mut v[c * ncols..];
                transform_channel(plane, grid, &segments, vc, xi_stride, &mut scratch.input);
            }
        }
        // M: [ξ][c_out padded][ncols]
        let v = &*v;
        let b_start = |xi: usize| if inner { xi * ncols } else { xi * self.c_in * ncols };
        let multiply = |(xi, (mx, u)): (usize, (&mut [f32], &PackedLhs))| {
            gemm(u, &v[b_start(xi)..], row_stride, ncols, mx, ncols);
        };
        if inner {
            m.par_chunks_mut(kp * ncols).zip(self.filters.par_iter()).enumerate().for_each(multiply);
        } else {
            m.chunks_mut(kp * ncols).zip(self.filters.iter()).enumerate().for_each(multiply);
        }
        let m = &*m;
        let transform_out = |(y, buf): &mut OutputScratch, (k, out): (usize, &mut [&mut [f32]])| {
            let m_k: [&[f32]; XI] = std::array::from_fn(|xi| &m[(xi * kp + k) * ncols..][..ncols]);
            grow(y, TILE * TILE * ncols);
            let y = &mut y[..TILE * TILE * ncols];
            output_channel(OutputChannel {
                m: &m_k,
                bias: self.bias[k],
                activation,
                y,
                buf,
                grid,
                segments: &segments,
                out,
            });
        };
        let per_channel = (pieces.len() / self.c_out).max(1);
        if inner {
            pieces.par_chunks_mut(per_channel).enumerate().for_each_init(Default::default, transform_out);
        } else {
            pieces.chunks_mut(per_channel).enumerate().for_each(|pair| transform_out(&mut scratch.output, pair));
        }
    }
}

/// Buffers reused across the chunks one thread computes.
#[derive(Default)]
struct ChunkScratch {
    /// Transformed input.
    v: Vec<f32>,
    /// GEMM output.
    m: Vec<f32>,
    /// The output transform's.
    output: OutputScratch,
    /// The input transform's.
    input: InputScratch,
}

/// One output channel's tiles and the output transform's rows.
type OutputScratch = (Vec<f32>, Vec<f32>);

/// Buffers of [`input_transform`].
#[derive(Default)]
struct InputScratch {
    /// The input rows, transformed and split.
    rows: Vec<f32>,
    /// Resized source rows ([`PlaneRows::read_rows`]).
    resized: Vec<f32>,
}

/// Chunks per thread below which a layer is parallelised inside its chunks.
const CHUNKS_PER_THREAD: usize = 4;
/// A chunk's transformed input (`c_in x 36 x ncols` floats) is kept at most about this size, so that it stays
/// in the L2 cache (2 MiB per core here) with the filters between the input transform and the GEMMs. 1.25 MiB
/// gives up5.convA (114 channels) and up4.convA (122) chunks of 64 tiles instead of 32 (2-3 % faster than 1 MiB;
/// BENCHMARKS.md).
const CHUNK_BYTES: usize = 5 << 18;
/// Most tiles per chunk.
const MAX_CHUNK_TILES: usize = 64;

/// How the output is cut into 4x4 tiles and the tiles into chunks.
struct TileGrid {
    height: usize,
    width: usize,
    tiles_y: usize,
    tiles_x: usize,
    /// Tiles per chunk (raster order, across tile rows).
    chunk_tiles: usize,
    /// GEMM columns per chunk: `chunk_tiles` rounded up to [`COL_ALIGN`].
    ncols: usize,
}

/// Part of one tile row inside a chunk.
struct Segment {
    ty: usize,
    tx0: usize,
    tx1: usize,
    /// The first tile's column in the chunk.
    col: usize,
}

impl TileGrid {
    fn new(height: usize, width: usize, c_in: usize) -> Self {
        let tiles_y = height.div_ceil(TILE);
        let tiles_x = width.div_ceil(TILE);
        let fit = CHUNK_BYTES / (c_in * XI * std::mem::size_of::<f32>());
        let ncols = (fit / COL_ALIGN * COL_ALIGN).clamp(COL_ALIGN, MAX_CHUNK_TILES);
        // Not more columns than tiles (rounded up).
        let ncols = ncols.min((tiles_y * tiles_x).div_ceil(COL_ALIGN) * COL_ALIGN);
        Self { height, width, tiles_y, tiles_x, chunk_tiles: ncols, ncols }
    }

    fn tiles(&self) -> usize {
        self.tiles_y * self.tiles_x
    }

    /// The tile-row pieces of the raster range `tiles`.
    fn segments(&self, tiles: std::ops::Range<usize>) -> Vec<Segment> {
        let mut out = Vec::new();
        let mut p = tiles.start;
        while p < tiles.end {
            let (ty, tx0) = (p / self.tiles_x, p % self.tiles_x);
            let tx1 = self.tiles_x.min(tx0 + tiles.end - p);
            out.push(Segment { ty, tx0, tx1, col: p - tiles.start });
            p += tx1 - tx0;
        }
        out
    }
}

/// `out[t] = f(a[t], b[t], c[t], d[t])` over `out`'s length, written so that it vectorises.
#[inline(always)]
fn map4(out: &mut [f32], a: &[f32], b: &[f32], c: &[f32], d: &[f32], f: impl Fn(f32, f32, f32, f32) -> f32) {
    let n = out.len();
    let (a, b, c, d) = (&a[..n], &b[..n], &c[..n], &d[..n]);
    for (o, (((&a, &b), &c), &d)) in out.iter_mut().zip(a.iter().zip(b).zip(c).zip(d)) {
        *o = f(a, b, c, d);
    }
}

/// `Bᵀ` applied along the 6 rows `r`: `out[i] = Σ_k Bᵀ[i][k]·r[k]` element-wise, the 6 output rows `len` long at
/// stride `out_stride`.
#[inline(always)]
fn input_rows(r: [&[f32]; ALPHA], out: &mut [f32], out_stride: usize, len: usize) {
    let [r0, r1, r2, r3, r4, r5] = r;
    for (i, o) in out.chunks_mut(out_stride).take(ALPHA).enumerate() {
        let o = &mut o[..len];
        match i {
            0 => map4(o, r0, r2, r4, r4, |a, c, e, _| 4.0 * a - 5.0 * c + e),
            1 => map4(o, r1, r2, r3, r4, |b, c, d, e| -4.0 * (b + c) + d + e),
            2 => map4(o, r1, r2, r3, r4, |b, c, d, e| 4.0 * (b - c) - d + e),
            3 => map4(o, r1, r2, r3, r4, |b, c, d, e| 2.0 * (d - b) - c + e),
            4 => map4(o, r1, r2, r3, r4, |b, c, d, e| 2.0 * (b - d) - c + e),
            _ => map4(o, r1, r3, r5, r5, |b, d, f, _| 4.0 * b - 5.0 * d + f),
        }
    }
}

/// `Aᵀ` applied along the 6 rows `m`: the 4 output rows `len` long at stride `out_stride`.
#[inline(always)]
fn output_rows(m: [&[f32]; ALPHA], out: &mut [f32], out_stride: usize, len: usize) {
    let [m0, m1, m2, m3, m4, m5] = m;
    let mut rows = out.chunks_mut(out_stride);
    let mut next = || rows.next().map(|o| &mut o[..len]);
    if let Some(o) = next() {
        // m0 + (m1 + m2) + (m3 + m4): one map of four terms plus m0.
        map4(o, m1, m2, m3, m4, |b, c, d, e| (b + c) + (d + e));
        o.iter_mut().zip(&m0[..len]).for_each(|(o, &a)| *o += a);
    }
    if let Some(o) = next() {
        map4(o, m1, m2, m3, m4, |b, c, d, e| (b - c) + 2.0 * (d - e));
    }
    if let Some(o) = next() {
        map4(o, m1, m2, m3, m4, |b, c, d, e| (b + c) + 4.0 * (d + e));
    }
    if let Some(o) = next() {
        map4(o, m1, m2, m3, m4, |b, c, d, e| (b - c) + 8.0 * (d - e));
        o.iter_mut().zip(&m5[..len]).for_each(|(o, &f)| *o += f);
    }
}

/// [`input_transform`] of one channel's `segments`, with the widest SIMD this CPU has (and AVX-512's in-register
/// phase split where it has that).
fn transform_channel(
    plane: &PlaneRows<'_>,
    grid: &TileGrid,
    segments: &[Segment],
    vc: &mut [f32],
    xi_stride: usize,
    scratch: &mut InputScratch,
) {
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    if let Some(simd) = pulp::x86::V4::try_new() {
        let op = ChannelInput { plane, grid, segments, vc, xi_stride, scratch };
        return pulp::Simd::vectorize(simd, WithSplit(op, V4Split(simd)));
    }
    pulp::Arch::new().dispatch(WithSplit(ChannelInput { plane, grid, segments, vc, xi_stride, scratch }, PlainSplit));
}

/// The arguments of [`input_transform`] for all segments of one channel.
struct ChannelInput<'a, 'p> {
    plane: &'a PlaneRows<'p>,
    grid: &'a TileGrid,
    segments: &'a [Segment],
    vc: &'a mut [f32],
    xi_stride: usize,
    scratch: &'a mut InputScratch,
}

impl<P: PhaseSplit> pulp::WithSimd for WithSplit<ChannelInput<'_, '_>, P> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let WithSplit(ChannelInput { plane, grid, segments, vc, xi_stride, scratch }, split) = self;
        for seg in segments {
            input_transform(split, plane, grid, seg, vc, xi_stride, scratch);
        }
    }
}

/// Splits a transformed input row (`4·np` values) by column phase: `split[m·np + q] = row[4·q + m]`.
trait PhaseSplit: Copy {
    fn split(self, row: &[f32], split: &mut [f32], np: usize);

    /// The inverse, for the output tiles: `out[4·q + m] = phases[m][q]` over `out`'s length (which may end
    /// inside the last quad).
    fn interleave(self, phases: [&[f32]; TILE], out: &mut [f32]);
}

/// The split one float at a time.
#[derive(Clone, Copy)]
struct PlainSplit;

impl PhaseSplit for PlainSplit {
    #[inline(always)]
    fn split(self, row: &[f32], split: &mut [f32], np: usize) {
        split_from(row, split, np, 0);
    }

    #[inline(always)]
    fn interleave(self, phases: [&[f32]; TILE], out: &mut [f32]) {
        interleave_from(phases, out, 0);
    }
}

/// The split 16 quads at a time in AVX-512 registers, the rest one float at a time.
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
#[derive(Clone, Copy)]
struct V4Split(pulp::x86::V4);

#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
impl PhaseSplit for V4Split {
    #[inline(always)]
    fn split(self, row: &[f32], split: &mut [f32], np: usize) {
        let done = crate::avx512::split_phases(self.0, row, split, np);
        split_from(row, split, np, done);
    }

    #[inline(always)]
    fn interleave(self, phases: [&[f32]; TILE], out: &mut [f32]) {
        use crate::avx512::{QUADS, interleave_phases};
        let steps = (out.len() / TILE).min(phases[0].len()) / QUADS;
        let (blocks, _) = pulp::as_arrays_mut::<{ TILE * QUADS }, f32>(&mut out[..steps * TILE * QUADS]);
        let groups = phases.map(|p| pulp::as_arrays::<QUADS, f32>(&p[..steps * QUADS]).0);
        for (step, block) in blocks.iter_mut().enumerate() {
            let step_phases = [&groups[0][step], &groups[1][step], &groups[2][step], &groups[3][step]];
            interleave_phases(self.0, step_phases, &mut block[..]);
        }
        interleave_from(phases, out, steps * QUADS);
    }
}

/// [`PhaseSplit::interleave`] from quad `first` on.
#[inline(always)]
fn interleave_from(phases: [&[f32]; TILE], out: &mut [f32], first: usize) {
    for (q, quad) in out[TILE * first..].chunks_mut(TILE).enumerate() {
        for (c, o) in quad.iter_mut().enumerate() {
            *o = phases[c][first + q];
        }
    }
}

/// [`PhaseSplit::split`] of quads `first..np`.
#[inline(always)]
fn split_from(row: &[f32], split: &mut [f32], np: usize, first: usize) {
    let (p0, rest) = split.split_at_mut(np);
    let (p1, rest) = rest.split_at_mut(np);
    let (p2, p3) = rest.split_at_mut(np);
    let dst = p0[first..].iter_mut().zip(&mut p1[first..]).zip(&mut p2[first..]).zip(&mut p3[first..np]);
    for ((((a, b), c), d), q) in dst.zip(row[TILE * first..].chunks_exact(TILE)) {
        (*a, *b, *c, *d) = (q[0], q[1], q[2], q[3]);
    }
}

/// `V = Bᵀ d B` for the tiles of one segment of one channel `plane`, into `vc`: transform element ξ of the
/// segment's tiles at `vc[ξ·xi_stride + seg.col..][..tiles]`.
///
/// The segment's 6 input rows are copied as contiguous runs (zero padding outside the image) and transformed
/// along the rows first, element-wise over the whole run; only then is each transformed row split by column
/// phase (column mod 4), in L1, so that the 6 columns of every tile become 6 contiguous vectors over the tiles
/// for the transform along the columns. Reading the plane in whole runs keeps its cache misses few and
/// sequential.
#[inline(always)]
fn input_transform(
    split: impl PhaseSplit,
    plane: &PlaneRows<'_>,
    grid: &TileGrid,
    seg: &Segment,
    vc: &mut [f32],
    xi_stride: usize,
    scratch: &mut InputScratch,
) {
    let (h, w) = (grid.height, grid.width);
    let tx = seg.tx1 - seg.tx0;
    let np = tx + 1; // phase length: one tile more for the overlap
    let run = TILE * np; // run index j is column 4·tx0 - 1 + j
    grow(&mut scratch.rows, 2 * ALPHA * run);
    let (rows, rows_t) = scratch.rows[..2 * ALPHA * run].split_at_mut(ALPHA * run);
    // The run's columns inside the image: j in j_lo..j_hi.
    let j_lo = usize::from(seg.tx0 == 0);
    let j_hi = (w + 1 - TILE * seg.tx0).min(run);
    // Input rows y = 4·ty + r - 1 inside the image: r in r_lo..r_hi (zero padding outside).
    let r_lo = usize::from(seg.ty == 0);
    let r_hi = (h + 1 - TILE * seg.ty).min(ALPHA);
    for (r, out) in rows.chunks_exact_mut(run).enumerate() {
        if (r_lo..r_hi).contains(&r) {
            out[..j_lo].fill(0.0);
            out[j_hi..].fill(0.0);
        } else {
            out.fill(0.0);
        }
    }
    let y0 = TILE * seg.ty + r_lo - 1;
    let columns = (TILE * seg.tx0 + j_lo - 1, j_hi - j_lo);
    plane.read_rows(y0..y0 + r_hi - r_lo, columns, &mut rows[r_lo * run + j_lo..], run, &mut scratch.resized);
    let r: [&[f32]; ALPHA] = std::array::from_fn(|k| &rows[k * run..(k + 1) * run]);
    input_rows(r, rows_t, run, run);
    // rows: [i][phase m][np] after the split.
    for (row_t, phases) in rows_t.chunks_exact(run).zip(rows.chunks_exact_mut(run)) {
        split.split(row_t, phases, np);
    }
    for (i, split) in rows.chunks_exact(run).enumerate() {
        // The tile's 6 columns: phases 0-3 of its own quad, then phases 0-1 of the next.
        let e = |m: usize, shift: usize| &split[m * np + shift..][..tx];
        let cols = [e(0, 0), e(1, 0), e(2, 0), e(3, 0), e(0, 1), e(1, 1)];
        input_rows(cols, &mut vc[i * ALPHA * xi_stride + seg.col..], xi_stride, tx);
    }
}

/// One output channel of a chunk: [`output_transform`] and [`scatter`].
struct OutputChannel<'a, 'o> {
    m: &'a [&'a [f32]; XI],
    bias: f32,
    activation: Activation,
    y: &'a mut [f32],
    buf: &'a mut Vec<f32>,
    grid: &'a TileGrid,
    segments: &'a [Segment],
    out: &'a mut [&'o mut [f32]],
}

/// [`OutputChannel`] with the widest SIMD this CPU has (and AVX-512's in-register interleave where it has that).
fn output_channel(op: OutputChannel<'_, '_>) {
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    if let Some(simd) = pulp::x86::V4::try_new() {
        return pulp::Simd::vectorize(simd, WithSplit(op, V4Split(simd)));
    }
    pulp::Arch::new().dispatch(WithSplit(op, PlainSplit));
}

/// An operation with the phase split it uses.
struct WithSplit<T, P>(T, P);

impl<P: PhaseSplit> pulp::WithSimd for WithSplit<OutputChannel<'_, '_>, P> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let WithSplit(OutputChannel { m, bias, activation, y, buf, grid, segments, out }, split) = self;
        output_transform(m, grid.ncols, bias, activation, y, buf);
        scatter(split, y, grid, segments, out);
    }
}

/// `Y = Aᵀ M A` plus bias and activation for one output channel (`m[ξ]` over a chunk's columns) into `y`
/// (`[4 rows][4 columns][ncols]`).
#[inline(always)]
fn output_transform(
    m: &[&[f32]; XI],
    ncols: usize,
    bias: f32,
    activation: Activation,
    y: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    // s: [r][j][ncols]
    grow(scratch, TILE * ALPHA * ncols);
    for j in 0..ALPHA {
        let inputs: [&[f32]; ALPHA] = std::array::from_fn(|i| m[i * ALPHA + j]);
        output_rows(inputs, &mut scratch[j * ncols..], ALPHA * ncols, ncols);
    }
    for r in 0..TILE {
        let block = &scratch[r * ALPHA * ncols..(r + 1) * ALPHA * ncols];
        let inputs: [&[f32]; ALPHA] = std::array::from_fn(|j| &block[j * ncols..(j + 1) * ncols]);
        output_rows(inputs, &mut y[r * TILE * ncols..], ncols, ncols);
    }
    y.iter_mut().for_each(|v| *v = activation.apply(*v + bias));
}

/// Writes a chunk's output tiles of one channel (`y`: `[4 rows][4 columns][ncols]`) into its row pieces `out`
/// (per segment, the tile rows inside the image).
#[inline(always)]
fn scatter(split: impl PhaseSplit, y: &[f32], grid: &TileGrid, segments: &[Segment], out: &mut [&mut [f32]]) {
    let mut out = out.iter_mut();
    for seg in segments {
        for r in 0..TILE {
            if TILE * seg.ty + r >= grid.height {
                break;
            }
            let Some(out_row) = out.next() else { return };
            let at = |c: usize| &y[(r * TILE + c) * grid.ncols + seg.col..][..seg.tx1 - seg.tx0];
            split.interleave([at(0), at(1), at(2), at(3)], out_row);
        }
    }
}

/// Cuts `output` (`[batch][c_out][height][width]`) into the row pieces each chunk of [`TileGrid::chunk_tiles`]
/// tiles (raster order per image) writes: per chunk, ordered by output channel, then the chunk's segments, then
/// the tile rows inside the image, as [`scatter`] reads them.
fn output_pieces<'o>(
    output: &'o mut [f32],
    grid: &TileGrid,
    c_out: usize,
    per_image: usize,
) -> Vec<Vec<&'o mut [f32]>> {
    let (h, w) = (grid.height, grid.width);
    let batch = output.len() / (c_out * h * w);
    let mut pieces: Vec<Vec<&mut [f32]>> = (0..batch * per_image).map(|_| Vec::new()).collect();
    for (index, plane) in output.chunks_exact_mut(h * w).enumerate() {
        let image = index / c_out;
        for (y, row) in plane.chunks_exact_mut(w).enumerate() {
            // The row's tiles in raster order, cut where chunks end.
            let (mut p, end) = ((y / TILE) * grid.tiles_x, (y / TILE + 1) * grid.tiles_x);
            let mut row = row;
            while p < end && !row.is_empty() {
                let chunk = p / grid.chunk_tiles;
                let next = ((chunk + 1) * grid.chunk_tiles).min(end);
                let (piece, rest) = row.split_at_mut((TILE * (next - p)).min(row.len()));
                pieces[image * per_image + chunk].push(piece);
                (row, p) = (rest, next);
            }
        }
    }
    pieces
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both phase splits (the portable one and, on CPUs with AVX-512, the in-register one) against the
    /// definition, on lengths around the 16-quad step and on outputs that end inside a quad.
    #[test]
    fn phase_split_and_interleave_match_their_definition() {
        fn check(split: impl PhaseSplit) {
            for np in [1usize, 15, 16, 17, 40] {
                let row: Vec<f32> = (0..TILE * np).map(|i| i as f32 - 3.5).collect();
                let mut phases = vec![f32::NAN; TILE * np];
                split.split(&row, &mut phases, np);
                for (i, &v) in row.iter().enumerate() {
                    assert_eq!(phases[(i % TILE) * np + i / TILE], v, "np {np}, value {i}");
                }
                for len in [TILE * np, TILE * np - 1, TILE * np - 3] {
                    let mut out = vec![f32::NAN; len];
                    let p: [&[f32]; TILE] = std::array::from_fn(|m| &phases[m * np..(m + 1) * np]);
                    split.interleave(p, &mut out);
                    assert_eq!(out, row[..len], "np {np}, length {len}");
                }
            }
        }
        check(PlainSplit);
        #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
        if let Some(simd) = pulp::x86::V4::try_new() {
            check(V4Split(simd));
        }
    }
}
