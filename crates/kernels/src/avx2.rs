//! AVX2 shuffles for F(4x4)'s Winograd transforms: splitting a row into its four column phases (column mod 4)
//! and interleaving them back, 8 quads (groups of four columns) at a time in registers, where the portable loops
//! move one float at a time. AVX2 has no two-source permute across its 128-bit halves, so a step is a 4x4
//! transpose inside each half (unpack and shuffle) with the halves paired by `permute2f128` before (split) or
//! after (interleave). Safe: the intrinsics are called through `pulp`'s [`V3`] token, which exists only on CPUs
//! that have AVX2 and FMA.

use core::arch::x86_64::__m256;

use pulp::x86::V3;

/// Quads per step: one vector per phase.
pub(crate) const QUADS: usize = 8;

/// Lanes 0..4 of both sources (`permute2f128`'s selector): `[a.low | b.low]`.
const LOW_HALVES: i32 = 0x20;
/// Lanes 4..8 of both sources: `[a.high | b.high]`.
const HIGH_HALVES: i32 = 0x31;
/// Elements 0 and 1 of each half of the first source, then of the second (`shuffle_ps`).
const FIRST_PAIRS: i32 = 0b01_00_01_00;
/// Elements 2 and 3 of each half of the first source, then of the second.
const SECOND_PAIRS: i32 = 0b11_10_11_10;

#[inline(always)]
fn vector(values: &[f32; QUADS]) -> __m256 {
    pulp::cast(*values)
}

#[inline(always)]
fn store(out: &mut [f32], v: __m256) {
    out[..QUADS].copy_from_slice(&pulp::cast::<__m256, [f32; QUADS]>(v));
}

/// Transposes the 4x4 blocks inside each 128-bit half: lane `4·h + j` of output `i` is lane `4·h + i` of input
/// `j`.
#[inline(always)]
fn transpose_halves(simd: V3, [a, b, c, d]: [__m256; 4]) -> [__m256; 4] {
    let avx = simd.avx;
    let (ab_low, ab_high) = (avx._mm256_unpacklo_ps(a, b), avx._mm256_unpackhi_ps(a, b));
    let (cd_low, cd_high) = (avx._mm256_unpacklo_ps(c, d), avx._mm256_unpackhi_ps(c, d));
    [
        avx._mm256_shuffle_ps::<FIRST_PAIRS>(ab_low, cd_low),
        avx._mm256_shuffle_ps::<SECOND_PAIRS>(ab_low, cd_low),
        avx._mm256_shuffle_ps::<FIRST_PAIRS>(ab_high, cd_high),
        avx._mm256_shuffle_ps::<SECOND_PAIRS>(ab_high, cd_high),
    ]
}

/// Splits the first `8·steps` quads of `row` by phase: `split[m·ld + q] = row[4·q + m]` (`ld ≥ np`). Returns
/// the quads done.
#[inline(always)]
pub(crate) fn split_quads(simd: V3, row: &[f32], split: &mut [f32], np: usize, ld: usize) -> usize {
    let avx = simd.avx;
    let steps = (row.len() / 4).min(np) / QUADS;
    let (vectors, _) = pulp::as_arrays::<QUADS, f32>(&row[..steps * 4 * QUADS]);
    for (step, block) in vectors.chunks_exact(4).enumerate() {
        // Vector k holds quads 2k and 2k + 1; pair them so that half h of vector j holds quad j + 4h.
        let (v0, v1, v2, v3) = (vector(&block[0]), vector(&block[1]), vector(&block[2]), vector(&block[3]));
        let quads = [
            avx._mm256_permute2f128_ps::<LOW_HALVES>(v0, v2),
            avx._mm256_permute2f128_ps::<HIGH_HALVES>(v0, v2),
            avx._mm256_permute2f128_ps::<LOW_HALVES>(v1, v3),
            avx._mm256_permute2f128_ps::<HIGH_HALVES>(v1, v3),
        ];
        for (m, phase) in transpose_halves(simd, quads).into_iter().enumerate() {
            store(&mut split[m * ld + step * QUADS..], phase);
        }
    }
    steps * QUADS
}

/// Interleaves the four phases' first quads into `out` (`out[4·q + m] = phases[m][q]`), 8 quads a step, as
/// many whole steps as `out` and the phases hold. Returns the quads done.
#[inline(always)]
pub(crate) fn interleave_quads(simd: V3, phases: [&[f32]; 4], out: &mut [f32]) -> usize {
    let steps = (out.len() / 4).min(phases[0].len()) / QUADS;
    let (blocks, _) = pulp::as_arrays_mut::<{ 4 * QUADS }, f32>(&mut out[..steps * 4 * QUADS]);
    let groups = phases.map(|p| pulp::as_arrays::<QUADS, f32>(&p[..(steps * QUADS).min(p.len())]).0);
    for (step, block) in blocks.iter_mut().enumerate() {
        interleave_step(simd, [&groups[0][step], &groups[1][step], &groups[2][step], &groups[3][step]], block);
    }
    steps * QUADS
}

/// 8 quads of the four phase vectors `phases` into 32 consecutive values of `out`.
#[inline(always)]
fn interleave_step(simd: V3, phases: [&[f32; QUADS]; 4], out: &mut [f32]) {
    let avx = simd.avx;
    // Half h of vector j is quad j + 4h.
    let [a, b, c, d] = transpose_halves(simd, phases.map(vector));
    store(&mut out[..QUADS], avx._mm256_permute2f128_ps::<LOW_HALVES>(a, b));
    store(&mut out[QUADS..], avx._mm256_permute2f128_ps::<LOW_HALVES>(c, d));
    store(&mut out[2 * QUADS..], avx._mm256_permute2f128_ps::<HIGH_HALVES>(a, b));
    store(&mut out[3 * QUADS..], avx._mm256_permute2f128_ps::<HIGH_HALVES>(c, d));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both against the plain loops, on lengths around the 8-quad step, with values that tell every position
    /// apart.
    #[test]
    fn split_and_interleave_match_the_plain_loops() {
        let Some(simd) = V3::try_new() else {
            eprintln!("SKIPPED split_and_interleave_match_the_plain_loops: this CPU has no AVX2");
            return;
        };
        for np in [8usize, 9, 16, 23, 40] {
            let ld = np + 3;
            let row: Vec<f32> = (0..4 * np).map(|i| i as f32 * 0.5 - 7.0).collect();
            let mut split = vec![f32::NAN; 4 * ld];
            let done = split_quads(simd, &row, &mut split, np, ld);
            assert_eq!(done, np / QUADS * QUADS);
            for q in 0..done {
                for m in 0..4 {
                    assert_eq!(split[m * ld + q], row[4 * q + m], "np {np}, quad {q}, phase {m}");
                }
            }
            let phases: [&[f32]; 4] = std::array::from_fn(|m| &split[m * ld..][..done]);
            for len in [4 * done, 4 * done + 3] {
                let mut out = vec![f32::NAN; len];
                assert_eq!(interleave_quads(simd, phases, &mut out), done, "np {np}, length {len}");
                assert_eq!(out[..4 * done], row[..4 * done], "np {np}, length {len}");
            }
        }
    }
}
