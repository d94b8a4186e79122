//! Inverted dropout masks, drawn by every thread: each value keeps with probability `keep` and is then scaled by
//! `1 / keep`. burn's `random_like(Bernoulli)` draws one value at a time on the calling thread; the mViT's
//! dropout in a training step (about 6 million values at batch 2) took 3 % of a two-thread step that way.
//!
//! Value `i` of a mask is a function of `(seed, i)` alone (SplitMix64's finaliser of `seed + i·γ`), so a mask
//! does not depend on the number of threads.

use rayon::prelude::*;

/// SplitMix64's increment (the golden ratio in 64 bits).
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;
/// The top bits of a hash that make the uniform draw: an f32 in [0, 1) has 24 bits of mantissa.
const UNIFORM_BITS: u32 = 24;
/// Values per parallel task.
const CHUNK: usize = 1 << 14;

/// SplitMix64's output function.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `len` values, each `1 / keep` with probability `keep` and 0 otherwise, from `seed`.
///
/// # Panics
/// If `keep` is not in (0, 1] (a programming error: the caller checks the dropout probability).
pub fn dropout_mask(len: usize, keep: f64, seed: u64) -> Vec<f32> {
    assert!(keep > 0.0 && keep <= 1.0, "dropout_mask: keep probability {keep} not in (0, 1]");
    // A value keeps when its uniform draw u·2²⁴ is below keep·2²⁴.
    let threshold = (keep * f64::from(1u32 << UNIFORM_BITS)).round() as u64;
    let scale = (1.0 / keep) as f32;
    let mut mask = Vec::with_capacity(len);
    mask.par_extend((0..len).into_par_iter().with_min_len(CHUNK).map(|i| {
        let draw = mix(seed.wrapping_add((i as u64).wrapping_mul(GAMMA))) >> (64 - UNIFORM_BITS);
        if draw < threshold { scale } else { 0.0 }
    }));
    mask
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kept_fraction_is_keep_and_the_kept_values_are_scaled() {
        let (len, keep) = (1_000_000, 0.9);
        let mask = dropout_mask(len, keep, 7);
        let kept = mask.iter().filter(|&&v| v != 0.0).count() as f64 / len as f64;
        // Binomial standard deviation sqrt(0.09 / 1e6) = 3e-4: 5 sigma.
        assert!((kept - keep).abs() < 1.5e-3, "kept fraction {kept}");
        assert!(mask.iter().all(|&v| v == 0.0 || (v - (1.0 / 0.9) as f32).abs() < 1e-7));
        // The mean is 1 in expectation (inverted dropout keeps the activations' scale).
        let mean = mask.iter().map(|&v| f64::from(v)).sum::<f64>() / len as f64;
        assert!((mean - 1.0).abs() < 2e-3, "mean {mean}");
    }

    #[test]
    fn a_mask_depends_on_the_seed_and_not_on_the_threads() {
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
        let a = one.install(|| dropout_mask(100_000, 0.5, 42));
        let b = three.install(|| dropout_mask(100_000, 0.5, 42));
        assert_eq!(a, b);
        let c = dropout_mask(100_000, 0.5, 43);
        let same = a.iter().zip(&c).filter(|(x, y)| x == y).count();
        // Independent masks agree in about half the places.
        assert!((40_000..60_000).contains(&same), "{same} of 100 000 equal");
        assert!(dropout_mask(1000, 1.0, 1).iter().all(|&v| v == 1.0));
        assert!(dropout_mask(0, 0.5, 1).is_empty());
    }
}
