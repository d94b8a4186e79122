//! The two tile sizes of [`super::WinogradConv3x3`]: F(4x4, 3x3) with interpolation points 0, ±1, ±2 and ∞, and
//! F(6x6, 3x3) with 0, ±1, ±2, ±½ and ∞ (Lavin & Gray 2016; the scaling of ncnn's `winograd64`, so that `Aᵀ`
//! has integer entries). Each has its filter transform `G`, its input transform `Bᵀ` and output transform `Aᵀ`
//! applied element-wise along rows of tiles, and its split of a row by column phase (column mod tile side).
//!
//! The transforms are checked against the 2-D correlation of one tile (scalar code) by this module's tests, the
//! splits against their definition, and the convolutions (every SIMD path) against a direct convolution in
//! `tests/winograd.rs`.

use pulp::Simd;

use super::Activation;
use crate::gemm::{lanes, load, store};
use crate::grow;

/// Largest output tile side (F(6x6)).
pub(super) const MAX_TILE: usize = 6;
/// Largest input tile side.
pub(super) const MAX_ALPHA: usize = MAX_TILE + 2;
/// Most transform elements per tile.
pub(super) const MAX_XI: usize = MAX_ALPHA * MAX_ALPHA;

/// One Winograd algorithm F(TILE x TILE, 3x3).
pub(super) trait Tiling: Copy + Send + Sync {
    /// Output tile side.
    const TILE: usize;
    /// Input tile side: `TILE + 2`.
    const ALPHA: usize = Self::TILE + 2;
    /// Transform elements per tile.
    const XI: usize = Self::ALPHA * Self::ALPHA;
    /// The portable phase split.
    type Plain: PhaseSplit;
    /// The phase split in AVX2 registers (the portable one where there is none).
    #[cfg(target_arch = "x86_64")]
    type V3: PhaseSplit;
    /// The phase split in AVX-512 registers.
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    type V4: PhaseSplit;

    fn plain() -> Self::Plain;

    #[cfg(target_arch = "x86_64")]
    fn v3(simd: pulp::x86::V3) -> Self::V3;

    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    fn v4(simd: pulp::x86::V4) -> Self::V4;

    /// `Bᵀ` along the first `ALPHA` rows `r` (the rest unused; each at least `len` long, longer ones may be read
    /// further): `out[i] = Σ_k Bᵀ[i][k]·r[k]` element-wise, the `ALPHA` output rows `len` long at stride
    /// `out_stride`.
    fn input_rows<S: Simd>(simd: S, r: [&[f32]; MAX_ALPHA], out: &mut [f32], out_stride: usize, len: usize);

    /// `Y = Aᵀ M A` plus bias and activation for one output channel (`m[ξ]` over a chunk's `ncols` columns, a
    /// multiple of the SIMD width) into `y` (`[TILE rows][TILE columns][ncols]`).
    fn output_transform<S: Simd>(
        simd: S,
        m: &[&[f32]; MAX_XI],
        ncols: usize,
        bias: f32,
        activation: Activation,
        y: &mut [f32],
        scratch: &mut Vec<f32>,
    );
}

/// F(4x4, 3x3).
#[derive(Clone, Copy, Debug)]
pub(super) struct F4;

/// F(6x6, 3x3).
#[derive(Clone, Copy, Debug)]
pub(super) struct F6;

/// F(4x4)'s `G` (6x3).
pub(super) const G4: [[f64; 3]; 6] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

/// F(6x6)'s `G` (8x3), the rows of the points ±½ scaled by 1/32 (and `Aᵀ`'s columns by 32).
pub(super) const G6: [[f64; 3]; 8] = [
    [1.0, 0.0, 0.0],
    [-2.0 / 9.0, -2.0 / 9.0, -2.0 / 9.0],
    [-2.0 / 9.0, 2.0 / 9.0, -2.0 / 9.0],
    [1.0 / 90.0, 1.0 / 45.0, 2.0 / 45.0],
    [1.0 / 90.0, -1.0 / 45.0, 2.0 / 45.0],
    [1.0 / 45.0, 1.0 / 90.0, 1.0 / 180.0],
    [1.0 / 45.0, -1.0 / 90.0, 1.0 / 180.0],
    [0.0, 0.0, 1.0],
];

/// `out[t] = f(a[t], b[t], c[t], d[t])` over `out`'s length, written so that it vectorises.
#[inline(always)]
fn map4(out: &mut [f32], a: &[f32], b: &[f32], c: &[f32], d: &[f32], f: impl Fn(f32, f32, f32, f32) -> f32) {
    let n = out.len();
    let (a, b, c, d) = (&a[..n], &b[..n], &c[..n], &d[..n]);
    for (o, (((&a, &b), &c), &d)) in out.iter_mut().zip(a.iter().zip(b).zip(c).zip(d)) {
        *o = f(a, b, c, d);
    }
}

impl Tiling for F4 {
    const TILE: usize = 4;
    type Plain = PlainSplit<4>;
    #[cfg(target_arch = "x86_64")]
    type V3 = V3Quads;
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    type V4 = V4Quads;

    fn plain() -> Self::Plain {
        PlainSplit
    }

    #[cfg(target_arch = "x86_64")]
    fn v3(simd: pulp::x86::V3) -> Self::V3 {
        V3Quads(simd)
    }

    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    fn v4(simd: pulp::x86::V4) -> Self::V4 {
        V4Quads(simd)
    }

    #[inline(always)]
    fn input_rows<S: Simd>(_simd: S, r: [&[f32]; MAX_ALPHA], out: &mut [f32], out_stride: usize, len: usize) {
        let [r0, r1, r2, r3, r4, r5, ..] = r;
        for (i, o) in out.chunks_mut(out_stride).take(Self::ALPHA).enumerate() {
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

    #[inline(always)]
    fn output_transform<S: Simd>(
        _simd: S,
        m: &[&[f32]; MAX_XI],
        ncols: usize,
        bias: f32,
        activation: Activation,
        y: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        const ALPHA: usize = F4::ALPHA;
        // s: [r][j][ncols]
        grow(scratch, F4::TILE * ALPHA * ncols);
        for j in 0..ALPHA {
            let inputs: [&[f32]; ALPHA] = std::array::from_fn(|i| m[i * ALPHA + j]);
            f4_output_rows(inputs, &mut scratch[j * ncols..], ALPHA * ncols, ncols);
        }
        for r in 0..F4::TILE {
            let block = &scratch[r * ALPHA * ncols..(r + 1) * ALPHA * ncols];
            let inputs: [&[f32]; ALPHA] = std::array::from_fn(|j| &block[j * ncols..(j + 1) * ncols]);
            f4_output_rows(inputs, &mut y[r * F4::TILE * ncols..], ncols, ncols);
        }
        y.iter_mut().for_each(|v| *v = activation.apply(*v + bias));
    }
}

/// F(4x4)'s `Aᵀ` along the 6 rows `m`: the 4 output rows `len` long at stride `out_stride`.
#[inline(always)]
fn f4_output_rows(m: [&[f32]; 6], out: &mut [f32], out_stride: usize, len: usize) {
    {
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
}

impl Tiling for F6 {
    const TILE: usize = 6;
    type Plain = PlainSplit<6>;
    /// No AVX2 split by 6: eight-lane vectors hold a hexad and a third, and gathering each phase from the six
    /// vectors of 8 hexads takes about as many shuffles as the plain loop moves floats.
    #[cfg(target_arch = "x86_64")]
    type V3 = PlainSplit<6>;
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    type V4 = V4Hexads;

    fn plain() -> Self::Plain {
        PlainSplit
    }

    #[cfg(target_arch = "x86_64")]
    fn v3(_simd: pulp::x86::V3) -> Self::V3 {
        PlainSplit
    }

    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    fn v4(simd: pulp::x86::V4) -> Self::V4 {
        V4Hexads(simd)
    }

    /// [`bt8`] over vectors of the SIMD width.
    #[inline(always)]
    fn input_rows<S: Simd>(simd: S, r: [&[f32]; MAX_ALPHA], out: &mut [f32], out_stride: usize, len: usize) {
        let lanes = lanes::<S>();
        let [r0, r1, r2, r3, r4, r5, r6, r7] = r;
        let full = len / lanes * lanes;
        for t in (0..full).step_by(lanes) {
            let at = |row: &[f32]| load::<S>(&row[t..t + lanes]);
            let v = bt8(simd, [at(r0), at(r1), at(r2), at(r3), at(r4), at(r5), at(r6), at(r7)]);
            for (i, v) in v.into_iter().enumerate() {
                store::<S>(&mut out[i * out_stride + t..][..lanes], v);
            }
        }
        if full < len {
            // The partial vector: whole loads where the inputs reach (their lanes past `len` only feed lanes that
            // are not stored), masked stores (the same arithmetic on the lanes kept).
            let at = |row: &[f32]| match row.get(full..full + lanes) {
                Some(values) => load::<S>(values),
                None => simd.partial_load_f32s(&row[full..len]),
            };
            let v = bt8(simd, [at(r0), at(r1), at(r2), at(r3), at(r4), at(r5), at(r6), at(r7)]);
            for (i, v) in v.into_iter().enumerate() {
                simd.partial_store_f32s(&mut out[i * out_stride + full..][..len - full], v);
            }
        }
    }

    /// [`at8`] along the columns of M into a block of registers (spilled to L1), then along its rows, per
    /// vector of columns.
    #[inline(always)]
    fn output_transform<S: Simd>(
        simd: S,
        m: &[&[f32]; MAX_XI],
        ncols: usize,
        bias: f32,
        activation: Activation,
        y: &mut [f32],
        _scratch: &mut Vec<f32>,
    ) {
        const ALPHA: usize = F6::ALPHA;
        let lanes = lanes::<S>();
        for t in (0..ncols / lanes * lanes).step_by(lanes) {
            // s[r][j]: Aᵀ applied along i to column j of the tile.
            let mut s = [[simd.splat_f32s(0.0); ALPHA]; F6::TILE];
            for j in 0..ALPHA {
                let at = |i: usize| load::<S>(&m[i * ALPHA + j][t..t + lanes]);
                let o = at8(simd, [at(0), at(1), at(2), at(3), at(4), at(5), at(6), at(7)]);
                for (row, o) in s.iter_mut().zip(o) {
                    row[j] = o;
                }
            }
            for (r, row) in s.into_iter().enumerate() {
                for (c, o) in at8(simd, row).into_iter().enumerate() {
                    store::<S>(&mut y[(r * F6::TILE + c) * ncols + t..][..lanes], o);
                }
            }
        }
        y.iter_mut().for_each(|v| *v = activation.apply(*v + bias));
    }
}

/// F(6x6)'s `Bᵀ` on 8 vectors, rows 1-6 in pairs `x ± y` (ncnn's factoring). Its rows:
/// `[1 0 −21/4 0 21/4 0 −1 0]`, `[0 ±1 1 ∓17/4 −17/4 ±1 1 0]`, `[0 ±½ ¼ ∓5/2 −5/4 ±2 1 0]`,
/// `[0 ±2 4 ∓5/2 −5 ±½ 1 0]` and `[0 −1 0 21/4 0 −21/4 0 1]`.
#[inline(always)]
fn bt8<S: Simd>(s: S, r: [S::f32s; 8]) -> [S::f32s; 8] {
    let [r0, r1, r2, r3, r4, r5, r6, r7] = r;
    let k = |c: f32| s.splat_f32s(c);
    let (add, sub, mul) = (|a, b| s.add_f32s(a, b), |a, b| s.sub_f32s(a, b), |a, b| s.mul_f32s(a, b));
    let o0 = add(sub(r0, r6), mul(k(5.25), sub(r4, r2)));
    let o7 = add(sub(r7, r1), mul(k(5.25), sub(r3, r5)));
    let x1 = sub(add(r2, r6), mul(k(4.25), r4));
    let y1 = sub(add(r1, r5), mul(k(4.25), r3));
    let x3 = sub(add(r6, mul(k(0.25), r2)), mul(k(1.25), r4));
    let y3 = add(sub(mul(k(0.5), r1), mul(k(2.5), r3)), mul(k(2.0), r5));
    let x5 = add(r6, mul(k(4.0), sub(r2, mul(k(1.25), r4))));
    let y5 = add(sub(mul(k(2.0), r1), mul(k(2.5), r3)), mul(k(0.5), r5));
    [o0, add(x1, y1), sub(x1, y1), add(x3, y3), sub(x3, y3), add(x5, y5), sub(x5, y5), o7]
}

/// F(6x6)'s `Aᵀ` on 8 vectors. Its rows: `[1 1 1 1 1 32 32 0]`, `[0 1 −1 2 −2 16 −16 0]`,
/// `[0 1 1 4 4 8 8 0]`, `[0 1 −1 8 −8 4 −4 0]`, `[0 1 1 16 16 2 2 0]`, `[0 1 −1 32 −32 1 −1 1]`.
#[inline(always)]
fn at8<S: Simd>(s: S, m: [S::f32s; 8]) -> [S::f32s; 6] {
    let [m0, m1, m2, m3, m4, m5, m6, m7] = m;
    let k = |c: f32| s.splat_f32s(c);
    let (add, sub, mul) = (|a, b| s.add_f32s(a, b), |a, b| s.sub_f32s(a, b), |a, b| s.mul_f32s(a, b));
    let (s12, d12, s34, d34, s56, d56) = (add(m1, m2), sub(m1, m2), add(m3, m4), sub(m3, m4), add(m5, m6), sub(m5, m6));
    [
        add(add(m0, add(s12, s34)), mul(k(32.0), s56)),
        add(add(d12, mul(k(2.0), d34)), mul(k(16.0), d56)),
        add(add(s12, mul(k(4.0), s34)), mul(k(8.0), s56)),
        add(add(d12, mul(k(8.0), d34)), mul(k(4.0), d56)),
        add(add(s12, mul(k(16.0), s34)), mul(k(2.0), s56)),
        add(add(m7, add(d12, mul(k(32.0), d34))), d56),
    ]
}

/// Groups per step of the phase splits (16, one AVX-512 vector per phase), to which the rows and phases of the
/// input transform are padded.
pub(super) const PHASE_ALIGN: usize = 16;

/// Splits a transformed input row (`T·np` values) by column phase, and interleaves the output tiles back.
pub(super) trait PhaseSplit: Copy {
    /// `split[m·ld + q] = row[T·q + m]` for `q < np`. `row` holds `T·np` values rounded up to
    /// [`PHASE_ALIGN`] groups, and `ld` is at least `np` rounded up to [`PHASE_ALIGN`]: a split may move whole
    /// vectors, writing phase values past `np` from the values past `T·np`.
    fn split(self, row: &[f32], split: &mut [f32], np: usize, ld: usize);

    /// The inverse, for the output tiles: `out[T·q + m] = phases[m][q]` over `out`'s length (which may end
    /// inside the last group), `phases` beyond the first `T` unused.
    fn interleave(self, phases: [&[f32]; MAX_TILE], out: &mut [f32]);
}

/// The split of `T` phases one float at a time.
#[derive(Clone, Copy)]
pub(super) struct PlainSplit<const T: usize>;

impl<const T: usize> PhaseSplit for PlainSplit<T> {
    #[inline(always)]
    fn split(self, row: &[f32], split: &mut [f32], np: usize, ld: usize) {
        split_from::<T>(row, split, np, ld, 0);
    }

    #[inline(always)]
    fn interleave(self, phases: [&[f32]; MAX_TILE], out: &mut [f32]) {
        interleave_from::<T>(phases, out, 0);
    }
}

/// The split by 4, 8 quads at a time in AVX2 registers, the rest one float at a time.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(super) struct V3Quads(pulp::x86::V3);

#[cfg(target_arch = "x86_64")]
impl PhaseSplit for V3Quads {
    #[inline(always)]
    fn split(self, row: &[f32], split: &mut [f32], np: usize, ld: usize) {
        let done = crate::avx2::split_quads(self.0, row, split, np, ld);
        split_from::<4>(row, split, np, ld, done);
    }

    #[inline(always)]
    fn interleave(self, phases: [&[f32]; MAX_TILE], out: &mut [f32]) {
        let done = crate::avx2::interleave_quads(self.0, [phases[0], phases[1], phases[2], phases[3]], out);
        interleave_from::<4>(phases, out, done);
    }
}

/// The split by 4, 16 quads at a time in AVX-512 registers, the rest one float at a time.
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
#[derive(Clone, Copy)]
pub(super) struct V4Quads(pulp::x86::V4);

#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
impl PhaseSplit for V4Quads {
    #[inline(always)]
    fn split(self, row: &[f32], split: &mut [f32], np: usize, ld: usize) {
        let done = crate::avx512::split_phases(self.0, row, split, np, ld);
        split_from::<4>(row, split, np, ld, done);
    }

    #[inline(always)]
    fn interleave(self, phases: [&[f32]; MAX_TILE], out: &mut [f32]) {
        use crate::avx512::{QUADS, interleave_phases};
        const T: usize = 4;
        let steps = (out.len() / T).min(phases[0].len()) / QUADS;
        let (blocks, _) = pulp::as_arrays_mut::<{ T * QUADS }, f32>(&mut out[..steps * T * QUADS]);
        let groups = phases.map(|p| pulp::as_arrays::<QUADS, f32>(&p[..(steps * QUADS).min(p.len())]).0);
        for (step, block) in blocks.iter_mut().enumerate() {
            let step_phases = [&groups[0][step], &groups[1][step], &groups[2][step], &groups[3][step]];
            interleave_phases(self.0, step_phases, &mut block[..]);
        }
        interleave_from::<T>(phases, out, steps * QUADS);
    }
}

/// The split by 6, 16 hexads at a time in AVX-512 registers (the output's last, partial group by masked moves).
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
#[derive(Clone, Copy)]
pub(super) struct V4Hexads(pulp::x86::V4);

#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
impl PhaseSplit for V4Hexads {
    #[inline(always)]
    fn split(self, row: &[f32], split: &mut [f32], np: usize, ld: usize) {
        crate::avx512::split_hexads(self.0, row, split, np, ld);
    }

    #[inline(always)]
    fn interleave(self, phases: [&[f32]; MAX_TILE], out: &mut [f32]) {
        crate::avx512::interleave_hexads(self.0, phases, out);
    }
}

/// [`PhaseSplit::interleave`] from group `first` on.
#[inline(always)]
fn interleave_from<const T: usize>(phases: [&[f32]; MAX_TILE], out: &mut [f32], first: usize) {
    for (q, group) in out[T * first..].chunks_mut(T).enumerate() {
        for (c, o) in group.iter_mut().enumerate() {
            *o = phases[c][first + q];
        }
    }
}

/// [`PhaseSplit::split`] of groups `first..np`.
#[inline(always)]
fn split_from<const T: usize>(row: &[f32], split: &mut [f32], np: usize, ld: usize, first: usize) {
    for (q, group) in row[T * first..T * np].chunks_exact(T).enumerate() {
        for (m, &v) in group.iter().enumerate() {
            split[m * ld + first + q] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both phase splits of each tiling (the portable one and, on CPUs with AVX-512, the in-register one)
    /// against the definition, on lengths around the 16-group step and on outputs that end inside a group.
    #[test]
    fn phase_split_and_interleave_match_their_definition() {
        fn check<const T: usize>(split: impl PhaseSplit) {
            for np in [1usize, 15, 16, 17, 40] {
                let ld = np.next_multiple_of(PHASE_ALIGN);
                let mut row: Vec<f32> = (0..T * np).map(|i| i as f32 - 3.5).collect();
                row.resize(T * ld, 0.0);
                let mut phases = vec![f32::NAN; T * ld];
                split.split(&row, &mut phases, np, ld);
                let row = &row[..T * np];
                for (i, &v) in row.iter().enumerate() {
                    assert_eq!(phases[(i % T) * ld + i / T], v, "T {T}, np {np}, value {i}");
                }
                for len in [T * np, T * np - 1, T * np - T + 1] {
                    let mut out = vec![f32::NAN; len];
                    let p: [&[f32]; MAX_TILE] =
                        std::array::from_fn(|m| if m < T { &phases[m * ld..m * ld + np] } else { &[] });
                    split.interleave(p, &mut out);
                    assert_eq!(out, row[..len], "T {T}, np {np}, length {len}");
                }
            }
        }
        check::<4>(F4::plain());
        check::<6>(F6::plain());
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = pulp::x86::V3::try_new() {
            check::<4>(F4::v3(simd));
            check::<6>(F6::v3(simd));
        }
        #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
        if let Some(simd) = pulp::x86::V4::try_new() {
            check::<4>(F4::v4(simd));
            check::<6>(F6::v4(simd));
        }
    }

    /// `Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A` is the 2-D correlation of each of 32 tiles `d` with the filter `g` (within
    /// f32 rounding), for both tilings' transforms as implemented, on every SIMD width this CPU has: the tiles
    /// side by side as the kernels lay them out, the transforms over 29 of them (a partial last vector).
    #[test]
    fn transforms_compute_the_correlation_of_each_tile() {
        const TILES: usize = 32;
        const USED: usize = 29;
        fn check<W: Tiling, const A: usize, S: Simd>(simd: S, g_t: &[[f64; 3]; A]) {
            let alpha = W::ALPHA;
            // d[r][c][t]: row r, column c of tile t.
            let at = |r: usize, c: usize| (r * alpha + c) * TILES;
            let d: Vec<f32> = (0..alpha * alpha * TILES).map(|i| ((i * 7 + i / 5) % 13) as f32 - 6.0).collect();
            let g: [f64; 9] = [2.0, -3.0, 5.0, 1.0, 0.5, -2.0, 4.0, -1.0, 3.0];
            let rows = |src: &[f32], pick: &dyn Fn(usize) -> usize| -> Vec<Vec<f32>> {
                (0..MAX_ALPHA).map(|k| if k < alpha { src[pick(k)..][..TILES].to_vec() } else { vec![] }).collect()
            };
            // Bᵀ along the tile's rows (for each column c), then along its columns (for each transformed row i).
            let mut rows_t = vec![f32::NAN; alpha * alpha * TILES];
            for c in 0..alpha {
                let r = rows(&d, &|k| at(k, c));
                let r: [&[f32]; MAX_ALPHA] = std::array::from_fn(|k| r[k].as_slice());
                let mut out = vec![f32::NAN; alpha * TILES];
                W::input_rows(simd, r, &mut out, TILES, USED);
                for i in 0..alpha {
                    rows_t[at(i, c)..][..TILES].copy_from_slice(&out[i * TILES..][..TILES]);
                }
            }
            let mut v = vec![f32::NAN; alpha * alpha * TILES];
            for i in 0..alpha {
                let cols = rows(&rows_t, &|j| at(i, j));
                let cols: [&[f32]; MAX_ALPHA] = std::array::from_fn(|k| cols[k].as_slice());
                W::input_rows(simd, cols, &mut v[at(i, 0)..], TILES, USED);
            }
            // U = G g Gᵀ, M = U ⊙ V, element ξ = i·α + j.
            let m: Vec<f32> = (0..alpha * alpha * TILES)
                .map(|e| {
                    let xi = e / TILES;
                    let (i, j) = (xi / alpha, xi % alpha);
                    let u: f64 = (0..9).map(|k| g_t[i][k / 3] * g[k] * g_t[j][k % 3]).sum();
                    (u * f64::from(v[e])) as f32
                })
                .collect();
            let m: [&[f32]; MAX_XI] =
                std::array::from_fn(|xi| if xi < alpha * alpha { &m[xi * TILES..][..TILES] } else { &[] });
            let mut y = vec![f32::NAN; W::TILE * W::TILE * TILES];
            W::output_transform(simd, &m, TILES, 0.0, super::super::Activation::Identity, &mut y, &mut Vec::new());
            for (e, &y) in y.iter().enumerate().filter(|(e, _)| e % TILES < USED) {
                let (rc, t) = (e / TILES, e % TILES);
                let (r, c) = (rc / W::TILE, rc % W::TILE);
                let want: f64 = (0..9).map(|k| f64::from(d[at(r + k / 3, c + k % 3) + t]) * g[k]).sum();
                let tile = W::TILE;
                assert!((f64::from(y) - want).abs() < 1e-3, "F({tile}), tile {t}: output ({r}, {c}): {y} vs {want}");
            }
        }
        check::<F4, 6, _>(pulp::Scalar::new(), &G4);
        check::<F6, 8, _>(pulp::Scalar::new(), &G6);
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = pulp::x86::V3::try_new() {
            check::<F4, 6, _>(simd, &G4);
            check::<F6, 8, _>(simd, &G6);
        }
        #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
        if let Some(simd) = pulp::x86::V4::try_new() {
            check::<F4, 6, _>(simd, &G4);
            check::<F6, 8, _>(simd, &G6);
        }
    }
}
