//! AVX-512 shuffles for the Winograd transforms: splitting a row into its four or six column phases (column mod
//! the tile side of F(4x4) or F(6x6)) and interleaving them back into a row, 16 groups at a time in registers
//! (two-source permutes), where the portable loops move one float at a time; and the same split by two (column
//! parity) for the stride-2 depthwise convolution. Safe: the intrinsics are called
//! through `pulp`'s [`V4`] token, which exists only on CPUs that have AVX-512.

use core::arch::x86_64::{__m512, __m512i};

use pulp::x86::V4;

use crate::conv_input::ColumnTaps;

/// Quads (groups of four columns) per step: one vector per phase.
pub(crate) const QUADS: usize = 16;

/// `row[4·q + m]` for `q` in 0..8 from two vectors (32 values) into lanes 0..8, per phase `m` (lanes 8..16
/// unused).
const SPLIT: [[i32; QUADS]; 4] = {
    let mut idx = [[0; QUADS]; 4];
    let mut m = 0;
    while m < 4 {
        let mut q = 0;
        while q < 8 {
            idx[m][q] = (4 * q + m) as i32;
            q += 1;
        }
        m += 1;
    }
    idx
};

/// Lanes 0..4 (128-bit blocks 0 and 1) of the first source, then of the second: `_mm512_shuffle_f32x4`'s mask.
const LOW_HALVES: i32 = 0b01_00_01_00;

/// Interleaves two phase vectors, quads `offset..offset + 8`: `[a[offset], b[offset], a[offset + 1], …]`.
const fn pairs(offset: i32) -> [i32; QUADS] {
    let mut idx = [0; QUADS];
    let mut i = 0;
    while i < 8 {
        idx[2 * i] = offset + i as i32;
        idx[2 * i + 1] = QUADS as i32 + offset + i as i32;
        i += 1;
    }
    idx
}

/// Joins two pair vectors into quads: pairs `offset..offset + 4` of each, `[a₀ a₁ b₀ b₁]` per quad.
const fn quads(offset: i32) -> [i32; QUADS] {
    let mut idx = [0; QUADS];
    let mut q = 0;
    while q < 4 {
        let src = 2 * (offset + q as i32);
        idx[4 * q] = src;
        idx[4 * q + 1] = src + 1;
        idx[4 * q + 2] = QUADS as i32 + src;
        idx[4 * q + 3] = QUADS as i32 + src + 1;
        q += 1;
    }
    idx
}

const PAIRS_LOW: [i32; QUADS] = pairs(0);
const PAIRS_HIGH: [i32; QUADS] = pairs(8);
const QUADS_LOW: [i32; QUADS] = quads(0);
const QUADS_HIGH: [i32; QUADS] = quads(4);

#[inline(always)]
fn vector(values: &[f32; QUADS]) -> __m512 {
    pulp::cast(*values)
}

#[inline(always)]
fn indices(idx: [i32; QUADS]) -> __m512i {
    pulp::cast(idx)
}

#[inline(always)]
fn store(out: &mut [f32], v: __m512) {
    out[..QUADS].copy_from_slice(&pulp::cast::<__m512, [f32; QUADS]>(v));
}

/// Splits the first `16·steps` quads of `row` by phase: `split[m·ld + q] = row[4·q + m]` (`ld ≥ np`). Returns
/// the quads done.
#[inline(always)]
pub(crate) fn split_phases(simd: V4, row: &[f32], split: &mut [f32], np: usize, ld: usize) -> usize {
    let avx = simd.avx512f;
    // No closures in here: they would not inherit the function's AVX-512 target features.
    let idx = [indices(SPLIT[0]), indices(SPLIT[1]), indices(SPLIT[2]), indices(SPLIT[3])];
    let steps = (row.len() / 4).min(np) / QUADS;
    let (vectors, _) = pulp::as_arrays::<QUADS, f32>(&row[..steps * 4 * QUADS]);
    for (step, block) in vectors.chunks_exact(4).enumerate() {
        let (v0, v1, v2, v3) = (vector(&block[0]), vector(&block[1]), vector(&block[2]), vector(&block[3]));
        for (m, &id) in idx.iter().enumerate() {
            let low = avx._mm512_permutex2var_ps(v0, id, v1);
            let high = avx._mm512_permutex2var_ps(v2, id, v3);
            store(&mut split[m * ld + step * QUADS..], avx._mm512_shuffle_f32x4::<LOW_HALVES>(low, high));
        }
    }
    steps * QUADS
}

/// Interleaves 16 quads of the four phase vectors `phases` into 64 consecutive values of `out`:
/// `out[4·q + m] = phases[m][q]`.
#[inline(always)]
pub(crate) fn interleave_phases(simd: V4, phases: [&[f32; QUADS]; 4], out: &mut [f32]) {
    let avx = simd.avx512f;
    let (c0, c1, c2, c3) = (vector(phases[0]), vector(phases[1]), vector(phases[2]), vector(phases[3]));
    let (pl, ph, ql, qh) = (indices(PAIRS_LOW), indices(PAIRS_HIGH), indices(QUADS_LOW), indices(QUADS_HIGH));
    let (a_lo, a_hi) = (avx._mm512_permutex2var_ps(c0, pl, c1), avx._mm512_permutex2var_ps(c0, ph, c1));
    let (b_lo, b_hi) = (avx._mm512_permutex2var_ps(c2, pl, c3), avx._mm512_permutex2var_ps(c2, ph, c3));
    store(&mut out[..QUADS], avx._mm512_permutex2var_ps(a_lo, ql, b_lo));
    store(&mut out[QUADS..], avx._mm512_permutex2var_ps(a_lo, qh, b_lo));
    store(&mut out[2 * QUADS..], avx._mm512_permutex2var_ps(a_hi, ql, b_hi));
    store(&mut out[3 * QUADS..], avx._mm512_permutex2var_ps(a_hi, qh, b_hi));
}

/// Hexad (six-column group) phases: `split_hexads` and `interleave_hexads` handle 16 hexads (96 values) a step.
const HEX: usize = 6;

/// `row[6·q + m]` from the first two vectors of a 48-value half (values 0..32) into lane `q`, for the `q` in
/// 0..8 whose value lies there, per phase `m` (other lanes 0, unused).
const HEX_FIRST: [[i32; QUADS]; HEX] = {
    let mut idx = [[0; QUADS]; HEX];
    let mut m = 0;
    while m < HEX {
        let mut q = 0;
        while q < 8 && HEX * q + m < 2 * QUADS {
            idx[m][q] = (HEX * q + m) as i32;
            q += 1;
        }
        m += 1;
    }
    idx
};

/// Completes lanes 0..8 of phase `m` of a half: lane `q` keeps the first step's value if it came from values
/// 0..32, else takes value `6·q + m − 32` of the half's third vector (the second source).
const HEX_SECOND: [[i32; QUADS]; HEX] = {
    let mut idx = [[0; QUADS]; HEX];
    let mut m = 0;
    while m < HEX {
        let mut q = 0;
        while q < 8 {
            let i = HEX * q + m;
            idx[m][q] = if i < 2 * QUADS { q as i32 } else { (QUADS + i - 2 * QUADS) as i32 };
            q += 1;
        }
        m += 1;
    }
    idx
};

/// Splits the `np` hexads of `row` by phase: `split[m·ld + q] = row[6·q + m]`, 16 hexads a step in whole
/// vectors: `row` must hold `96·⌈np/16⌉` values (those past `6·np` are read, their phases written) and `ld` be at
/// least `np` rounded up to 16. Per step and phase: two two-source permutes per 48-value half, one shuffle to
/// join the halves.
///
/// # Panics
/// If `row` or `split` is shorter than that (a programming error).
#[inline(always)]
pub(crate) fn split_hexads(simd: V4, row: &[f32], split: &mut [f32], np: usize, ld: usize) {
    let avx = simd.avx512f;
    // Index and data vectors are plain casts (no instruction), so `map` and `from_fn` need no target features.
    let (first, second) = (HEX_FIRST.map(indices), HEX_SECOND.map(indices));
    let steps = np.div_ceil(QUADS);
    assert!(ld >= steps * QUADS, "split_hexads: phase stride {ld} below {np} hexads rounded up");
    let (vectors, _) = pulp::as_arrays::<QUADS, f32>(&row[..steps * HEX * QUADS]);
    for (step, block) in vectors.chunks_exact(HEX).enumerate() {
        let v: [__m512; HEX] = std::array::from_fn(|k| vector(&block[k]));
        for m in 0..HEX {
            let low = avx._mm512_permutex2var_ps(v[0], first[m], v[1]);
            let low = avx._mm512_permutex2var_ps(low, second[m], v[2]);
            let high = avx._mm512_permutex2var_ps(v[3], first[m], v[4]);
            let high = avx._mm512_permutex2var_ps(high, second[m], v[5]);
            store(&mut split[m * ld + step * QUADS..], avx._mm512_shuffle_f32x4::<LOW_HALVES>(low, high));
        }
    }
}

/// Output vector `k` (0..3) of a 48-value half of the hexad interleave, from the pair vectors of phases (0, 1)
/// and (2, 3) (`pairs`: `[a₀ b₀ a₁ b₁ …]`): lane `l` takes its value where it comes from those phases (0 from
/// phases 4 and 5, filled by [`HEX_JOIN_LAST`]).
const fn hex_join_first(k: usize) -> [i32; QUADS] {
    let mut idx = [0; QUADS];
    let mut l = 0;
    while l < QUADS {
        let i = QUADS * k + l;
        let (q, m) = (i / HEX, i % HEX);
        let lane = (2 * q + m % 2) as i32;
        idx[l] = match m / 2 {
            0 => lane,
            1 => QUADS as i32 + lane,
            _ => 0,
        };
        l += 1;
    }
    idx
}

/// Completes output vector `k` of a half: lanes from phases 0-3 as the first step placed them, those from
/// phases 4 and 5 from their pair vector.
const fn hex_join_last(k: usize) -> [i32; QUADS] {
    let mut idx = [0; QUADS];
    let mut l = 0;
    while l < QUADS {
        let i = QUADS * k + l;
        let (q, m) = (i / HEX, i % HEX);
        idx[l] = if m / 2 == 2 { (QUADS + 2 * q + m % 2) as i32 } else { l as i32 };
        l += 1;
    }
    idx
}

const HEX_JOIN_FIRST: [[i32; QUADS]; 3] = [hex_join_first(0), hex_join_first(1), hex_join_first(2)];
const HEX_JOIN_LAST: [[i32; QUADS]; 3] = [hex_join_last(0), hex_join_last(1), hex_join_last(2)];

/// Interleaves the six phases `phases` (each at least `out.len() / 6` rounded up long) into `out`:
/// `out[6·q + m] = phases[m][q]`, 16 hexads a step. The phases are paired first (`[a₀ b₀ a₁ b₁ …]`, low and
/// high eight hexads), then each output vector takes its values from three pair vectors in two permutes; the
/// last, partial step by masked loads and stores.
#[inline(always)]
pub(crate) fn interleave_hexads(simd: V4, phases: [&[f32]; HEX], out: &mut [f32]) {
    let len = out.len();
    for (step, out) in out.chunks_mut(HEX * QUADS).enumerate() {
        let q0 = step * QUADS;
        let n = out.len().div_ceil(HEX);
        let p: [__m512; HEX] =
            std::array::from_fn(|m| pulp::cast(pulp::Simd::partial_load_f32s(simd, &phases[m][q0..q0 + n])));
        interleave_hexad_step(simd, p, out);
    }
    debug_assert!(len == 0 || phases[0].len() >= len.div_ceil(HEX));
}

/// One step of [`interleave_hexads`]: up to 96 values of `out` from six phase vectors.
#[inline(always)]
fn interleave_hexad_step(simd: V4, p: [__m512; HEX], out: &mut [f32]) {
    let avx = simd.avx512f;
    let (pl, ph) = (indices(PAIRS_LOW), indices(PAIRS_HIGH));
    let low = [
        avx._mm512_permutex2var_ps(p[0], pl, p[1]),
        avx._mm512_permutex2var_ps(p[2], pl, p[3]),
        avx._mm512_permutex2var_ps(p[4], pl, p[5]),
    ];
    let high = [
        avx._mm512_permutex2var_ps(p[0], ph, p[1]),
        avx._mm512_permutex2var_ps(p[2], ph, p[3]),
        avx._mm512_permutex2var_ps(p[4], ph, p[5]),
    ];
    let first = [indices(HEX_JOIN_FIRST[0]), indices(HEX_JOIN_FIRST[1]), indices(HEX_JOIN_FIRST[2])];
    let last = [indices(HEX_JOIN_LAST[0]), indices(HEX_JOIN_LAST[1]), indices(HEX_JOIN_LAST[2])];
    for (half, pairs) in [low, high].into_iter().enumerate() {
        for k in 0..3 {
            let v = avx._mm512_permutex2var_ps(pairs[0], first[k], pairs[1]);
            let v = avx._mm512_permutex2var_ps(v, last[k], pairs[2]);
            let start = (3 * half + k) * QUADS;
            if start + QUADS <= out.len() {
                store(&mut out[start..], v);
            } else if start < out.len() {
                pulp::Simd::partial_store_f32s(simd, &mut out[start..], pulp::cast(v));
            }
        }
    }
}

/// Resizes one source row along the row, 16 output columns at a time: `out[j] = (1 − lx)·a[c0] + lx·a[c1]`
/// with the taps of column `first + j`. Each block's taps are gathered from a window of 32 source values by
/// two-source permutes; a block whose taps do not fit one window (downsampling) ends the vectorised part.
/// Returns the columns done (a multiple of 16); the caller does the rest. The products and the sum are the
/// scalar loop's, unfused, so the values are identical.
#[inline(always)]
pub(crate) fn resize_row(simd: V4, a: &[f32], taps: &ColumnTaps, first: usize, out: &mut [f32]) -> usize {
    let avx = simd.avx512f;
    const WINDOW: usize = 2 * QUADS;
    if a.len() < WINDOW {
        return 0;
    }
    let mut done = 0;
    for (block, dst) in out.chunks_exact_mut(QUADS).enumerate() {
        let k = first + block * QUADS;
        let (Some(c0), Some(c1), Some(w0), Some(lx)) = (
            taps.c0.get(k..k + QUADS),
            taps.c1.get(k..k + QUADS),
            taps.w0.get(k..k + QUADS),
            taps.lx.get(k..k + QUADS),
        ) else {
            break;
        };
        // The taps are ordered (`ColumnTaps`): the block's lie in `c0[0] ..= c1[15]`. The window starts at the
        // first, or earlier near the row's end.
        let (Ok(lowest), Ok(last)) = (usize::try_from(c0[0]), usize::try_from(c1[QUADS - 1])) else {
            break;
        };
        let base = lowest.min(a.len() - WINDOW);
        if last >= base + WINDOW {
            break;
        }
        let (Ok(lo), Ok(hi)) = (
            <&[f32; QUADS]>::try_from(&a[base..base + QUADS]),
            <&[f32; QUADS]>::try_from(&a[base + QUADS..base + WINDOW]),
        ) else {
            break;
        };
        let (Ok(c0), Ok(c1), Ok(w0), Ok(lx)) = (
            <[i32; QUADS]>::try_from(c0),
            <[i32; QUADS]>::try_from(c1),
            <&[f32; QUADS]>::try_from(w0),
            <&[f32; QUADS]>::try_from(lx),
        ) else {
            break;
        };
        // `base` < `a.len()`, which the taps (i32) bound.
        let offset = avx._mm512_set1_epi32(base as i32);
        let (lo, hi) = (vector(lo), vector(hi));
        let g0 = avx._mm512_permutex2var_ps(lo, avx._mm512_sub_epi32(indices(c0), offset), hi);
        let g1 = avx._mm512_permutex2var_ps(lo, avx._mm512_sub_epi32(indices(c1), offset), hi);
        let v = avx._mm512_add_ps(avx._mm512_mul_ps(vector(w0), g0), avx._mm512_mul_ps(vector(lx), g1));
        store(dst, v);
        done += QUADS;
    }
    done
}

/// Index vectors of round `b` (1, 2, 4, 8) of a 16x16 transpose by blocks: lane `j` of the first output of a
/// pair `(r_i, r_{i+b})` is `r_i[j]` if `j & b == 0`, else `r_{i+b}[j - b]`; of the second, `r_i[j + b]` or
/// `r_{i+b}[j]`.
const fn transpose_round(b: usize) -> [[i32; QUADS]; 2] {
    let mut idx = [[0; QUADS]; 2];
    let mut j = 0;
    while j < QUADS {
        if j & b == 0 {
            idx[0][j] = j as i32;
            idx[1][j] = (j + b) as i32;
        } else {
            idx[0][j] = (QUADS + j - b) as i32;
            idx[1][j] = (QUADS + j) as i32;
        }
        j += 1;
    }
    idx
}

const TRANSPOSE_ROUNDS: [[[i32; QUADS]; 2]; 4] =
    [transpose_round(1), transpose_round(2), transpose_round(4), transpose_round(8)];

/// Splits 16 consecutive groups of 16 values by position in the group: `out[k·ld + q] = src[16·q + k]` for
/// `q, k` in `0..16` (a 16x16 transpose in registers, four rounds of 16 two-source permutes).
///
/// # Panics
/// If `src` has fewer than 256 values or `out` is shorter than `15·ld + 16` (programming errors).
#[inline(always)]
pub(crate) fn split_sixteen(simd: V4, src: &[f32], out: &mut [f32], ld: usize) {
    let avx = simd.avx512f;
    let (groups, _) = pulp::as_arrays::<QUADS, f32>(&src[..QUADS * QUADS]);
    let mut r: [__m512; QUADS] = std::array::from_fn(|q| vector(&groups[q]));
    for (round, idx) in TRANSPOSE_ROUNDS.iter().enumerate() {
        let b = 1 << round;
        let (lo, hi) = (indices(idx[0]), indices(idx[1]));
        for i in 0..QUADS {
            if i & b == 0 {
                let (x, y) = (r[i], r[i + b]);
                r[i] = avx._mm512_permutex2var_ps(x, lo, y);
                r[i + b] = avx._mm512_permutex2var_ps(x, hi, y);
            }
        }
    }
    for (k, v) in r.into_iter().enumerate() {
        store(&mut out[k * ld..], v);
    }
}

/// Lane `i` takes value `2·i + parity` of two concatenated vectors.
const fn parity_lanes(parity: i32) -> [i32; QUADS] {
    let mut idx = [0; QUADS];
    let mut i = 0;
    while i < QUADS {
        idx[i] = 2 * i as i32 + parity;
        i += 1;
    }
    idx
}

/// The even and odd columns of `row`, 32 values a step (two two-source permutes): `even[i] = row[2·i]`,
/// `odd[i] = row[2·i + 1]` for `i` below the returned count, a multiple of 16 (the rest is the caller's).
#[inline(always)]
pub(crate) fn split_pairs(simd: V4, row: &[f32], even: &mut [f32], odd: &mut [f32]) -> usize {
    let avx = simd.avx512f;
    let (lo, hi) = (indices(parity_lanes(0)), indices(parity_lanes(1)));
    let steps = (row.len() / (2 * QUADS)).min(even.len() / QUADS).min(odd.len() / QUADS);
    let (vectors, _) = pulp::as_arrays::<QUADS, f32>(&row[..steps * 2 * QUADS]);
    for (step, pair) in vectors.chunks_exact(2).enumerate() {
        let (v0, v1) = (vector(&pair[0]), vector(&pair[1]));
        store(&mut even[step * QUADS..], avx._mm512_permutex2var_ps(v0, lo, v1));
        store(&mut odd[step * QUADS..], avx._mm512_permutex2var_ps(v0, hi, v1));
    }
    steps * QUADS
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_pairs_matches_the_plain_loop() {
        let Some(simd) = V4::try_new() else {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        };
        for (len, out_len) in [(0usize, 0usize), (31, 16), (32, 16), (33, 17), (64, 40), (100, 40), (97, 49)] {
            let row: Vec<f32> = (0..len).map(|i| i as f32).collect();
            let (mut even, mut odd) = (vec![-1.0; out_len], vec![-1.0; out_len]);
            let done = split_pairs(simd, &row, &mut even, &mut odd);
            assert_eq!(done, (len / 32).min(out_len / 16) * 16, "{len} {out_len}");
            for i in 0..out_len {
                let (e, o) = if i < done { ((2 * i) as f32, (2 * i + 1) as f32) } else { (-1.0, -1.0) };
                assert_eq!((even[i], odd[i]), (e, o), "{len} {out_len} [{i}]");
            }
        }
    }

    #[test]
    fn split_and_interleave_match_the_plain_loops() {
        let Some(simd) = V4::try_new() else {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        };
        for quads_n in [0usize, 15, 16, 17, 33, 48] {
            let row: Vec<f32> = (0..4 * quads_n + 3).map(|i| i as f32 * 0.5 - 7.0).collect();
            let np = quads_n + 1;
            let mut split = vec![f32::NAN; 4 * np];
            let done = split_phases(simd, &row, &mut split, np, np);
            assert_eq!(done, quads_n / QUADS * QUADS);
            for m in 0..4 {
                for q in 0..done {
                    assert_eq!(split[m * np + q], row[4 * q + m], "{quads_n} quads, phase {m}, quad {q}");
                }
            }
        }
        let phases: [[f32; QUADS]; 4] = std::array::from_fn(|m| std::array::from_fn(|q| (100 * m + q) as f32));
        let mut out = vec![f32::NAN; 4 * QUADS + 1];
        interleave_phases(simd, [&phases[0], &phases[1], &phases[2], &phases[3]], &mut out);
        for q in 0..QUADS {
            for m in 0..4 {
                assert_eq!(out[4 * q + m], phases[m][q]);
            }
        }
        assert!(out[4 * QUADS].is_nan());
    }

    #[test]
    fn hexad_split_and_interleave_match_the_plain_loops() {
        let Some(simd) = V4::try_new() else {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        };
        for np in [1usize, 5, 15, 16, 17, 33, 48] {
            let padded = np.div_ceil(QUADS) * QUADS;
            let mut row: Vec<f32> = (0..HEX * np).map(|i| i as f32 * 0.5 - 7.0).collect();
            row.resize(HEX * padded, f32::NAN);
            let ld = padded + 3;
            let mut split = vec![f32::NAN; HEX * ld];
            split_hexads(simd, &row, &mut split, np, ld);
            for m in 0..HEX {
                for q in 0..np {
                    assert_eq!(split[m * ld + q], row[HEX * q + m], "{np} hexads, phase {m}, hexad {q}");
                }
                assert!(split[m * ld + padded..(m + 1) * ld].iter().all(|v| v.is_nan()), "wrote past phase {m}");
            }
            let row = &row[..HEX * np];
            for len in [HEX * np, HEX * np - 1, HEX * np - 5] {
                let mut out = vec![f32::NAN; len + 2];
                let phases: [&[f32]; HEX] = std::array::from_fn(|m| &split[m * ld..m * ld + np]);
                interleave_hexads(simd, phases, &mut out[..len]);
                assert_eq!(out[..len], row[..len], "{np} hexads, length {len}");
                assert!(out[len..].iter().all(|v| v.is_nan()), "{np} hexads, length {len}: wrote past the end");
            }
        }
    }

    #[test]
    fn split_sixteen_is_the_transpose() {
        let Some(simd) = V4::try_new() else {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        };
        let src: Vec<f32> = (0..256).map(|i| i as f32).collect();
        let ld = 21;
        let mut out = vec![f32::NAN; 15 * ld + 16 + 3];
        split_sixteen(simd, &src, &mut out, ld);
        for k in 0..16 {
            for q in 0..16 {
                assert_eq!(out[k * ld + q], src[16 * q + k], "k {k} q {q}");
            }
            if k < 15 {
                assert!(out[k * ld + 16..(k + 1) * ld].iter().all(|v| v.is_nan()), "row {k} wrote past 16");
            }
        }
    }
}
