//! 3x3 convolution (stride 1, zero padding 1, bias) by Winograd's minimal filtering F(4x4, 3x3) or F(6x6, 3x3)
//! (Lavin & Gray, "Fast Algorithms for Convolutional Neural Networks", 2016; module `tiling`).
//!
//! Each 4x4 output tile needs one 6x6 input tile: `Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A`. Over all tiles and
//! channels the element-wise product becomes 36 independent GEMMs `M_ξ = U_ξ · V_ξ` (`c_out x c_in` times
//! `c_in x tiles`), which need 36 multiplies per tile and channel pair instead of the direct method's 144: a
//! quarter of the arithmetic. F(6x6) takes 8x8 input tiles: 64 GEMMs, 64 multiplies per 36 outputs instead of
//! 324 (21 % fewer than F(4x4), and 21 % less transformed data), with larger transform coefficients (21/4, 32)
//! and so more rounding: 1.2x F(4x4)'s worst error on the random shapes of `tests/winograd.rs`, 1.5-2x in the
//! model's decoder (BENCHMARKS.md). The filter transform `U = G g Gᵀ` is done once, in f64, at construction.
//!
//! The input may be several NCHW tensors read as one channel concatenation, some of them resized as they are
//! read ([`crate::conv_input`]: the decoder's `cat([resize(x), skip, resize(prior)])` is never built), and the
//! bias and activation are applied in the output transform, which writes the tiles straight into the output.
//!
//! The transforms run with the widest SIMD the CPU has; on CPUs with AVX-512 the column-phase split of the input
//! rows and the interleave of the output tiles are done 16 tiles at a time in registers (module `avx512`).
//!
//! Work is split into chunks of up to 64 tiles (raster order) whose transformed input fits the L2 cache; a layer
//! with few chunks runs its input channels, GEMMs and output channels in parallel inside each chunk instead, so
//! that small, deep layers use every thread too.

mod tiling;

use rayon::prelude::*;

use crate::conv_input::{Input, InputPlanes, PlaneRows};
use crate::gemm::{COL_ALIGN, MR, PackedLhs, gemm};
use crate::{KernelError, grow};
use tiling::{F4, F6, MAX_ALPHA, MAX_TILE, MAX_XI, PHASE_ALIGN, PhaseSplit, Tiling};

/// The output tile side of a [`WinogradConv3x3`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WinogradTile {
    /// F(4x4, 3x3): 36 products per 16 outputs.
    F4x4,
    /// F(6x6, 3x3): 64 products per 36 outputs, with more rounding error than F(4x4) (1.2-2x in the tests).
    F6x6,
}

impl WinogradTile {
    /// Whether F(6x6)'s 21 % fewer products pay for its dearer transforms on this CPU, for the layers where they
    /// can (shallow ones on large maps): only where it has AVX-512, whose two-source permutes split rows by 6 in
    /// registers. With AVX2 alone the split by 6 moves one float at a time while F(4x4)'s runs in registers
    /// (`avx2`), and on an AMD EPYC (Zen 3) F(4x4) was 0-12 % faster on each layer of up3-up5 (BENCHMARKS.md).
    pub fn six_by_six_pays_off() -> bool {
        #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
        if pulp::x86::V4::try_new().is_some() {
            return true;
        }
        false
    }
}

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

/// A 3x3 convolution (stride 1, padding 1, with bias) with its filters transformed for F(4x4, 3x3) or
/// F(6x6, 3x3).
#[derive(Clone, Debug, PartialEq)]
pub struct WinogradConv3x3 {
    tile: WinogradTile,
    c_in: usize,
    c_out: usize,
    /// `U_ξ` for the 36 or 64 transform elements, each `c_out x c_in`, packed for the GEMM.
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
    /// F(4x4, 3x3) from PyTorch's layout: `weight` `[c_out, c_in, 3, 3]` and `bias` `[c_out]`.
    pub fn new(c_in: usize, c_out: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        Self::with_tile(WinogradTile::F4x4, c_in, c_out, weight, bias)
    }

    /// [`WinogradConv3x3::new`] with the tile size `tile`.
    pub fn with_tile(
        tile: WinogradTile,
        c_in: usize,
        c_out: usize,
        weight: &[f32],
        bias: &[f32],
    ) -> Result<Self, KernelError> {
        let filters = match tile {
            WinogradTile::F4x4 => transformed_filters(c_in, c_out, weight, bias, &tiling::G4)?,
            WinogradTile::F6x6 => transformed_filters(c_in, c_out, weight, bias, &tiling::G6)?,
        };
        Ok(Self { tile, c_in, c_out, filters, bias: bias.to_vec() })
    }

    /// The tile size.
    pub fn tile(&self) -> WinogradTile {
        self.tile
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
        Ok(match self.tile {
            WinogradTile::F4x4 => self.run::<F4>(&inputs, batch, height, width, activation),
            WinogradTile::F6x6 => self.run::<F6>(&inputs, batch, height, width, activation),
        })
    }

    /// [`WinogradConv3x3::forward_inputs`] with the tiling `W`, on checked inputs.
    fn run<W: Tiling>(
        &self,
        inputs: &InputPlanes<'_>,
        batch: usize,
        height: usize,
        width: usize,
        activation: Activation,
    ) -> Vec<f32> {
        let plane = height * width;
        let mut output = crate::buffers::for_overwrite(batch * self.c_out * plane);
        if plane == 0 {
            return output;
        }
        let grid = TileGrid::new::<W>(height, width, self.c_in);
        let per_image = grid.tiles().div_ceil(grid.chunk_tiles);
        let n_chunks = batch * per_image;
        // Few chunks (the small, deep layers): parallel inside each chunk instead.
        let inner = n_chunks < CHUNKS_PER_THREAD * rayon::current_num_threads();
        let pieces = output_pieces(&mut output, &grid, self.c_out, per_image);
        pieces.into_par_iter().enumerate().for_each_init(ChunkScratch::default, |scratch, (index, pieces)| {
            let image = index / per_image;
            let p0 = (index % per_image) * grid.chunk_tiles;
            let tiles = p0..(p0 + grid.chunk_tiles).min(grid.tiles());
            self.chunk::<W>(&inputs.image(image), &grid, tiles, activation, inner, scratch, pieces);
        });
        output
    }

    /// Tiles `tiles` (raster order) of one image: input transform, one GEMM per ξ, output transform with bias
    /// and activation, written into the chunk's output row `pieces` ([`output_pieces`]). `inner`: parallel over
    /// channels, ξ and output channels.
    #[allow(clippy::too_many_arguments)]
    fn chunk<W: Tiling>(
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
        let xi_n = W::XI;
        grow(&mut scratch.v, self.c_in * xi_n * ncols);
        grow(&mut scratch.m, xi_n * kp * ncols);
        let (v, m) = (&mut scratch.v[..self.c_in * xi_n * ncols], &mut scratch.m[..xi_n * kp * ncols]);
        // V is [c_in][ξ][ncols]: one channel's transformed tiles are one contiguous block (the column pass of
        // the input transform writes its ξ rows a vector apart instead of `c_in` vectors apart: 3-9 % faster
        // on up4 and up5 than [ξ][c_in][ncols], BENCHMARKS.md), and channels transformed in parallel write
        // disjoint blocks. Each GEMM reads its right operand as rows `ξ·ncols` apart (copied into strips).
        let (xi_stride, row_stride) = (ncols, xi_n * ncols);
        if inner {
            v.par_chunks_mut(xi_n * ncols)
                .zip(planes.par_iter())
                .for_each_init(InputScratch::default, |buf, (vc, plane)| {
                    transform_channel::<W>(plane, grid, &segments, vc, xi_stride, buf)
                });
        } else {
            for (vc, plane) in v.chunks_exact_mut(xi_n * ncols).zip(planes) {
                transform_channel::<W>(plane, grid, &segments, vc, xi_stride, &mut scratch.input);
            }
        }
        // M: [ξ][c_out padded][ncols]
        let v = &*v;
        let b_start = |xi: usize| xi * ncols;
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
            let m_k: [&[f32]; MAX_XI] =
                std::array::from_fn(|xi| if xi < xi_n { &m[(xi * kp + k) * ncols..][..ncols] } else { &[] });
            grow(y, W::TILE * W::TILE * ncols);
            let y = &mut y[..W::TILE * W::TILE * ncols];
            output_channel::<W>(OutputChannel {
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
/// A chunk's transformed input (`c_in x ξ x ncols` floats) is kept at most about this size, so that it stays
/// in the L2 cache (2 MiB per core here) with the filters between the input transform and the GEMMs. 1.25 MiB
/// gives up5.convA (114 channels) and up4.convA (122) chunks of 64 tiles instead of 32 (2-3 % faster than 1 MiB;
/// BENCHMARKS.md).
const CHUNK_BYTES: usize = 5 << 18;
/// Most tiles per chunk.
const MAX_CHUNK_TILES: usize = 64;

/// How the output is cut into tiles and the tiles into chunks.
struct TileGrid {
    /// The output tile side.
    tile: usize,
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
    fn new<W: Tiling>(height: usize, width: usize, c_in: usize) -> Self {
        let tiles_y = height.div_ceil(W::TILE);
        let tiles_x = width.div_ceil(W::TILE);
        let fit = CHUNK_BYTES / (c_in * W::XI * std::mem::size_of::<f32>());
        let ncols = (fit / COL_ALIGN * COL_ALIGN).clamp(COL_ALIGN, MAX_CHUNK_TILES);
        // Not more columns than tiles (rounded up).
        let ncols = ncols.min((tiles_y * tiles_x).div_ceil(COL_ALIGN) * COL_ALIGN);
        Self { tile: W::TILE, height, width, tiles_y, tiles_x, chunk_tiles: ncols, ncols }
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

/// [`input_transform`] of one channel's `segments`, with the widest SIMD this CPU has (and AVX-512's in-register
/// phase split where it has that, AVX2's by 4 where it has that).
fn transform_channel<W: Tiling>(
    plane: &PlaneRows<'_>,
    grid: &TileGrid,
    segments: &[Segment],
    vc: &mut [f32],
    xi_stride: usize,
    scratch: &mut InputScratch,
) {
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    if let Some(simd) = pulp::x86::V4::try_new() {
        let op = ChannelInput::<W> { plane, grid, segments, vc, xi_stride, scratch, tiling: std::marker::PhantomData };
        return pulp::Simd::vectorize(simd, WithSplit(op, W::v4(simd)));
    }
    let op = ChannelInput::<W> { plane, grid, segments, vc, xi_stride, scratch, tiling: std::marker::PhantomData };
    #[cfg(target_arch = "x86_64")]
    if let Some(simd) = pulp::x86::V3::try_new() {
        return pulp::Simd::vectorize(simd, WithSplit(op, W::v3(simd)));
    }
    pulp::Arch::new().dispatch(WithSplit(op, W::plain()));
}

/// The arguments of [`input_transform`] for all segments of one channel.
struct ChannelInput<'a, 'p, W> {
    plane: &'a PlaneRows<'p>,
    grid: &'a TileGrid,
    segments: &'a [Segment],
    vc: &'a mut [f32],
    xi_stride: usize,
    scratch: &'a mut InputScratch,
    tiling: std::marker::PhantomData<W>,
}

impl<W: Tiling, P: PhaseSplit> pulp::WithSimd for WithSplit<ChannelInput<'_, '_, W>, P> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let WithSplit(ChannelInput { plane, grid, segments, vc, xi_stride, scratch, .. }, split) = self;
        for seg in segments {
            input_transform::<W, S>(simd, split, plane, grid, seg, vc, xi_stride, scratch);
        }
    }
}

/// `V = Bᵀ d B` for the tiles of one segment of one channel `plane`, into `vc`: transform element ξ of the
/// segment's tiles at `vc[ξ·xi_stride + seg.col..][..tiles]`.
///
/// The segment's α input rows (α = tile + 2) are copied as contiguous runs (zero padding outside the image) and
/// transformed along the rows first, element-wise over the whole run; only then is each transformed row split by
/// column phase (column mod tile), in L1, so that the α columns of every tile become α contiguous vectors over
/// the tiles for the transform along the columns. Reading the plane in whole runs keeps its cache misses few and
/// sequential.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn input_transform<W: Tiling, S: pulp::Simd>(
    simd: S,
    split: impl PhaseSplit,
    plane: &PlaneRows<'_>,
    grid: &TileGrid,
    seg: &Segment,
    vc: &mut [f32],
    xi_stride: usize,
    scratch: &mut InputScratch,
) {
    let (tile, alpha) = (W::TILE, W::ALPHA);
    let (h, w) = (grid.height, grid.width);
    let tx = seg.tx1 - seg.tx0;
    let np = tx + 1; // phase length: one tile more for the overlap
    let run = tile * np; // run index j is column tile·tx0 - 1 + j
    // Rows and phases padded to whole vectors of the splits (PHASE_ALIGN groups): the values past `run` (stale
    // but finite) are transformed and split along with the rest, and only feed lanes that are never stored.
    let ld = np.next_multiple_of(PHASE_ALIGN);
    let stride = tile * ld;
    grow(&mut scratch.rows, 2 * alpha * stride);
    let (rows, rows_t) = scratch.rows[..2 * alpha * stride].split_at_mut(alpha * stride);
    // The run's columns inside the image: j in j_lo..j_hi.
    let j_lo = usize::from(seg.tx0 == 0);
    let j_hi = (w + 1 - tile * seg.tx0).min(run);
    // Input rows y = tile·ty + r - 1 inside the image: r in r_lo..r_hi (zero padding outside).
    let r_lo = usize::from(seg.ty == 0);
    let r_hi = (h + 1 - tile * seg.ty).min(alpha);
    for (r, out) in rows.chunks_exact_mut(stride).enumerate() {
        if (r_lo..r_hi).contains(&r) {
            out[..j_lo].fill(0.0);
            out[j_hi..run].fill(0.0);
        } else {
            out[..run].fill(0.0);
        }
    }
    let y0 = tile * seg.ty + r_lo - 1;
    let columns = (tile * seg.tx0 + j_lo - 1, j_hi - j_lo);
    plane.read_rows(y0..y0 + r_hi - r_lo, columns, &mut rows[r_lo * stride + j_lo..], stride, &mut scratch.resized);
    let r: [&[f32]; MAX_ALPHA] =
        std::array::from_fn(|k| if k < alpha { &rows[k * stride..(k + 1) * stride] } else { &[] });
    W::input_rows(simd, r, rows_t, stride, stride);
    // rows: [i][phase m][ld] after the split.
    for (row_t, phases) in rows_t.chunks_exact(stride).zip(rows.chunks_mut(stride)) {
        split.split(row_t, phases, np, ld);
    }
    for i in 0..alpha {
        let split = &rows[i * stride..];
        // The tile's α columns: phases 0..tile of its own group, then phases 0 and 1 of the next.
        let cols: [&[f32]; MAX_ALPHA] = std::array::from_fn(|j| match j {
            j if j < tile => &split[j * ld..],
            j if j < alpha => &split[(j - tile) * ld + 1..],
            _ => &[],
        });
        W::input_rows(simd, cols, &mut vc[i * alpha * xi_stride + seg.col..], xi_stride, tx);
    }
}

/// One output channel of a chunk: [`Tiling::output_transform`] and [`scatter`].
struct OutputChannel<'a, 'o> {
    m: &'a [&'a [f32]; MAX_XI],
    bias: f32,
    activation: Activation,
    y: &'a mut [f32],
    buf: &'a mut Vec<f32>,
    grid: &'a TileGrid,
    segments: &'a [Segment],
    out: &'a mut [&'o mut [f32]],
}

/// [`OutputChannel`] with the widest SIMD this CPU has (and the in-register interleave of AVX-512, or AVX2's by 4,
/// where it has that).
fn output_channel<W: Tiling>(op: OutputChannel<'_, '_>) {
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    if let Some(simd) = pulp::x86::V4::try_new() {
        return pulp::Simd::vectorize(simd, WithSplit((op, std::marker::PhantomData::<W>), W::v4(simd)));
    }
    #[cfg(target_arch = "x86_64")]
    if let Some(simd) = pulp::x86::V3::try_new() {
        return pulp::Simd::vectorize(simd, WithSplit((op, std::marker::PhantomData::<W>), W::v3(simd)));
    }
    pulp::Arch::new().dispatch(WithSplit((op, std::marker::PhantomData::<W>), W::plain()));
}

/// An operation with the phase split it uses.
struct WithSplit<T, P>(T, P);

impl<W: Tiling, P: PhaseSplit> pulp::WithSimd for WithSplit<(OutputChannel<'_, '_>, std::marker::PhantomData<W>), P> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let WithSplit((OutputChannel { m, bias, activation, y, buf, grid, segments, out }, _), split) = self;
        W::output_transform(simd, m, grid.ncols, bias, activation, y, buf);
        scatter(split, y, grid, segments, out);
    }
}

/// Writes a chunk's output tiles of one channel (`y`: `[tile rows][tile columns][ncols]`) into its row pieces
/// `out` (per segment, the tile rows inside the image).
#[inline(always)]
fn scatter(split: impl PhaseSplit, y: &[f32], grid: &TileGrid, segments: &[Segment], out: &mut [&mut [f32]]) {
    let tile = grid.tile;
    let mut out = out.iter_mut();
    for seg in segments {
        for r in 0..tile {
            if tile * seg.ty + r >= grid.height {
                break;
            }
            let Some(out_row) = out.next() else { return };
            let phases: [&[f32]; MAX_TILE] = std::array::from_fn(|c| {
                if c < tile { &y[(r * tile + c) * grid.ncols + seg.col..][..seg.tx1 - seg.tx0] } else { &[] }
            });
            split.interleave(phases, out_row);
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
            let (mut p, end) = ((y / grid.tile) * grid.tiles_x, (y / grid.tile + 1) * grid.tiles_x);
            let mut row = row;
            while p < end && !row.is_empty() {
                let chunk = p / grid.chunk_tiles;
                let next = ((chunk + 1) * grid.chunk_tiles).min(end);
                let (piece, rest) = row.split_at_mut((grid.tile * (next - p)).min(row.len()));
                pieces[image * per_image + chunk].push(piece);
                (row, p) = (rest, next);
            }
        }
    }
    pieces
}
