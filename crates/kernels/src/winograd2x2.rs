//! 3x3 convolution (stride 1, zero padding 1, bias) by Winograd's F(2x2, 3x3), for the deep layers on small maps
//! (the decoder's up0 and up1: 546-1090 channels at 15x20).
//!
//! Each 2x2 output tile needs one 4x4 input tile: `Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A`, so the convolution becomes
//! 16 GEMMs `M_ξ = U_ξ · V_ξ` (`c_out x c_in` times `c_in x tiles`): 16 multiplies per tile and channel pair
//! instead of the direct method's 36, 2.25x fewer. Its transformed filters are 16/9 of the weights, where
//! F(4x4, 3x3)'s ([`crate::WinogradConv3x3`]) are 4x: on these maps (20 tiles of 4x4) F(4x4)'s filters would
//! be 132 MB to stream for little arithmetic, and im2col + GEMM (used before) does all 36 (up0 and up1: 53-55 ms
//! with im2col, 45-47 ms with F(2x2) at one thread; BENCHMARKS.md).
//! The transforms' coefficients are 0, ±1 and ½ (in `G`), so its rounding is close to the direct method's.
//!
//! The input rows are split by column parity as they are read, so both transforms run element-wise over
//! contiguous runs of tiles. Work is split into chunks of whole tile rows of one image.

use rayon::prelude::*;

use crate::KernelError;
use crate::gemm::{COL_ALIGN, PackedLhs, gemm_wide};
use crate::winograd::{Activation, Planes, check_inputs, transformed_filters};

/// Output tile side (F(2x2, 3x3)).
const TILE: usize = 2;
/// Input tile side: output tile + kernel - 1.
const ALPHA: usize = 4;
/// Transform elements per tile.
const XI: usize = ALPHA * ALPHA;
/// Most tiles per chunk: the transformed input of a chunk is `16 x c_in x tiles` floats (9 MB for 1090
/// channels).
const MAX_CHUNK_TILES: usize = 128;

/// `G` (4x3): the filter transform.
const G: [[f64; 3]; ALPHA] = [[1.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.0]];

/// A 3x3 convolution (stride 1, padding 1, with bias) with its filters transformed for F(2x2, 3x3).
#[derive(Clone, Debug, PartialEq)]
pub struct Winograd2x2Conv3x3 {
    c_in: usize,
    c_out: usize,
    /// `U_ξ` for the 16 transform elements, each `c_out x c_in`, packed for the GEMM.
    filters: Vec<PackedLhs>,
    bias: Vec<f32>,
}

/// Tile rows `ty0..ty1` of one image.
#[derive(Clone, Copy, Debug)]
struct Chunk {
    ty0: usize,
    ty1: usize,
}

/// A layer's size in tiles.
#[derive(Clone, Copy, Debug)]
struct Grid {
    height: usize,
    width: usize,
    tiles_x: usize,
}

impl Winograd2x2Conv3x3 {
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
        check_inputs(inputs, self.c_in, batch, height, width)?;
        let plane = height * width;
        let mut output = crate::buffers::for_overwrite(batch * self.c_out * plane);
        if plane == 0 {
            return Ok(output);
        }
        let grid = Grid { height, width, tiles_x: width.div_ceil(TILE) };
        let tiles_y = height.div_ceil(TILE);
        let rows_per_chunk = (MAX_CHUNK_TILES / grid.tiles_x).clamp(1, tiles_y);
        for (image, out_image) in output.chunks_exact_mut(self.c_out * plane).enumerate() {
            let sources: Vec<&[f32]> = inputs
                .iter()
                .flat_map(|p| (0..p.channels).map(move |c| &p.data[(image * p.channels + c) * plane..][..plane]))
                .collect();
            for ty0 in (0..tiles_y).step_by(rows_per_chunk) {
                let chunk = Chunk { ty0, ty1: (ty0 + rows_per_chunk).min(tiles_y) };
                self.chunk(&sources, grid, chunk, activation, out_image);
            }
        }
        Ok(output)
    }

    /// Input transform, 16 GEMMs and output transform of one chunk, into the image's output `out`
    /// (`[c_out][height][width]`).
    fn chunk(&self, sources: &[&[f32]], grid: Grid, chunk: Chunk, activation: Activation, out: &mut [f32]) {
        let tiles = (chunk.ty1 - chunk.ty0) * grid.tiles_x;
        let ncols = tiles.div_ceil(COL_ALIGN) * COL_ALIGN;
        // V: [c_in][ξ][ncols], one block per channel (transformed in parallel). Its padding columns may hold
        // stale values: they only feed padding columns of M, which nobody reads.
        let mut v = crate::buffers::for_overwrite(self.c_in * XI * ncols);
        v.par_chunks_mut(XI * ncols).zip(sources.par_iter()).for_each(|(vc, src)| {
            input_transform(src, grid, chunk, vc, ncols);
        });
        // M: [ξ][c_out padded][ncols]
        let kp = self.filters[0].padded_rows();
        let mut m = crate::buffers::for_overwrite(XI * kp * ncols);
        m.par_chunks_mut(kp * ncols).zip(self.filters.par_iter()).enumerate().for_each(|(xi, (mx, u))| {
            gemm_wide(u, &v[xi * ncols..], XI * ncols, ncols, mx, ncols);
        });
        let plane = grid.height * grid.width;
        let rows = (TILE * chunk.ty0)..grid.height.min(TILE * chunk.ty1);
        out.par_chunks_mut(plane).zip(&self.bias).enumerate().for_each(|(k, (out_plane, &bias))| {
            let m_k: [&[f32]; XI] = std::array::from_fn(|xi| &m[(xi * kp + k) * ncols..][..tiles]);
            let out_rows = &mut out_plane[rows.start * grid.width..rows.end * grid.width];
            output_transform(&m_k, grid, bias, activation, out_rows);
        });
        crate::buffers::recycle(v);
        crate::buffers::recycle(m);
    }
}

/// `V = Bᵀ d B` of one channel `src` (`height x width`) for the chunk's tiles, into `vc` (`[ξ][ncols]`, tile
/// `(ty, tx)` at column `(ty - ty0)·tiles_x + tx`).
///
/// Input tile `(ty, tx)` covers rows `2ty - 1 ..= 2ty + 2` and columns `2tx - 1 ..= 2tx + 2` (zero outside the
/// image). Each input row is read split by column parity: `even[q]` = column `2q - 1`, `odd[q]` = column `2q`,
/// for `q` in `0..=tiles_x`, so that tile `tx`'s four columns are `even[tx], odd[tx], even[tx+1], odd[tx+1]`.
fn input_transform(src: &[f32], grid: Grid, chunk: Chunk, vc: &mut [f32], ncols: usize) {
    let (h, w, tx_n) = (grid.height, grid.width, grid.tiles_x);
    let np = tx_n + 1;
    // rows[k] = [even; odd] of input row 2ty - 1 + k.
    let mut rows = vec![0f32; ALPHA * 2 * np];
    let mut t = vec![0f32; ALPHA * 2 * np];
    for ty in chunk.ty0..chunk.ty1 {
        for (k, row) in rows.chunks_exact_mut(2 * np).enumerate() {
            let (even, odd) = row.split_at_mut(np);
            even.fill(0.0);
            odd.fill(0.0);
            let Some(y) = (TILE * ty + k).checked_sub(1).filter(|&y| y < h) else { continue };
            let s = &src[y * w..(y + 1) * w];
            // even[q] = s[2q - 1] for q ≥ 1; odd[q] = s[2q].
            for (e, &x) in even[1..].iter_mut().zip(s.iter().skip(1).step_by(2)) {
                *e = x;
            }
            for (o, &x) in odd.iter_mut().zip(s.iter().step_by(2)) {
                *o = x;
            }
        }
        // Along the columns of the tile (rows of d): Bᵀ = [1 0 -1 0; 0 1 1 0; 0 -1 1 0; 0 1 0 -1], element-wise
        // over both phases.
        let r: [&[f32]; ALPHA] = std::array::from_fn(|k| &rows[k * 2 * np..(k + 1) * 2 * np]);
        for (i, ti) in t.chunks_exact_mut(2 * np).enumerate() {
            let (a, b) = match i {
                0 => (r[0], r[2]),
                1 | 2 => (r[1], r[2]),
                _ => (r[1], r[3]),
            };
            for ((o, &a), &b) in ti.iter_mut().zip(a).zip(b) {
                *o = match i {
                    0 | 3 => a - b,
                    1 => a + b,
                    _ => b - a,
                };
            }
        }
        // Along the rows: the same Bᵀ on (even[tx], odd[tx], even[tx+1], odd[tx+1]).
        let col = (ty - chunk.ty0) * tx_n;
        for (i, ti) in t.chunks_exact(2 * np).enumerate() {
            let (even, odd) = ti.split_at(np);
            let (e0, o0, e1, o1) = (&even[..tx_n], &odd[..tx_n], &even[1..], &odd[1..]);
            let elem = |j: usize| (i * ALPHA + j) * ncols + col;
            zip2(&mut vc[elem(0)..][..tx_n], e0, e1, |a, b| a - b);
            zip2(&mut vc[elem(1)..][..tx_n], o0, e1, |a, b| a + b);
            zip2(&mut vc[elem(2)..][..tx_n], e1, o0, |a, b| a - b);
            zip2(&mut vc[elem(3)..][..tx_n], o0, o1, |a, b| a - b);
        }
    }
}

/// `out[t] = f(a[t], b[t])` over `out`'s length.
#[inline(always)]
fn zip2(out: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) {
    for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
        *o = f(a, b);
    }
}

/// `Y = Aᵀ M A` plus bias and activation for one output channel (`m[ξ]` over the chunk's tiles), written into
/// the chunk's output rows `out` (`width` values each; the last may be a single row of a tile).
fn output_transform(m: &[&[f32]; XI], grid: Grid, bias: f32, activation: Activation, out: &mut [f32]) {
    let (w, tx_n) = (grid.width, grid.tiles_x);
    let tiles = m[0].len();
    // Aᵀ = [1 1 1 0; 0 1 -1 -1], first along i: s[a][j] over the tiles.
    let mut s = vec![0f32; TILE * ALPHA * tiles];
    for j in 0..ALPHA {
        let (m0, m1, m2, m3) = (m[j], m[ALPHA + j], m[2 * ALPHA + j], m[3 * ALPHA + j]);
        let (s0, s1) = s.split_at_mut(ALPHA * tiles);
        for (t, o) in s0[j * tiles..][..tiles].iter_mut().enumerate() {
            *o = m0[t] + m1[t] + m2[t];
        }
        for (t, o) in s1[j * tiles..][..tiles].iter_mut().enumerate() {
            *o = m1[t] - m2[t] - m3[t];
        }
    }
    // Then along j, with bias and activation, into the tile's two output rows (even and odd columns).
    for (tile_row, rows) in out.chunks_mut(TILE * w).enumerate() {
        let t0 = tile_row * tx_n;
        for (a, row) in rows.chunks_mut(w).enumerate() {
            let sa = |j: usize| &s[(a * ALPHA + j) * tiles + t0..][..tx_n];
            let (s0, s1, s2, s3) = (sa(0), sa(1), sa(2), sa(3));
            for (tx, pair) in row.chunks_mut(TILE).enumerate() {
                let y0 = s0[tx] + s1[tx] + s2[tx];
                let y1 = s1[tx] - s2[tx] - s3[tx];
                pair[0] = activation.apply(y0 + bias);
                if let Some(v) = pair.get_mut(1) {
                    *v = activation.apply(y1 + bias);
                }
            }
        }
    }
}
