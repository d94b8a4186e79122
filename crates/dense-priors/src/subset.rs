//! The random subset of at most `max_priors` points (spec §2.4), seeded and reproducible.

use uwdepth_core::SparsePoint;
use uwdepth_core::rng::SplitMix64;

/// The reference's and the checkpoints' number of priors per frame.
pub const DEFAULT_MAX_PRIORS: usize = 200;

/// At most `max_priors` of `points`, chosen uniformly with `seed`, **in file order**.
///
/// Deviation from the reference, on purpose: the reference applies `np.random.permutation` (unseeded), which also
/// reorders frames with `K <= max_priors` and so changes S1 wherever two points tie. Here `K <= max_priors` keeps
/// every point in file order, and a larger set keeps the chosen points in file order, so the maps are a
/// deterministic function of the file, `max_priors` and `seed`.
pub fn select_priors(points: &[SparsePoint], max_priors: usize, seed: u64) -> Vec<SparsePoint> {
    if points.len() <= max_priors {
        return points.to_vec();
    }
    let mut idx = SplitMix64::new(seed).sample_indices(points.len(), max_priors);
    idx.sort_unstable();
    idx.into_iter().map(|i| points[i]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(n: usize) -> Vec<SparsePoint> {
        (0..n).map(|i| SparsePoint { row: i as f64, col: 0.0, depth_m: 1.0 }).collect()
    }

    #[test]
    fn small_sets_are_kept_in_order() {
        assert_eq!(select_priors(&pts(150), 200, 3), pts(150));
    }

    #[test]
    fn large_sets_give_a_seeded_ordered_subset() {
        let a = select_priors(&pts(410), 200, 1);
        assert_eq!(a.len(), 200);
        assert_eq!(a, select_priors(&pts(410), 200, 1));
        assert_ne!(a, select_priors(&pts(410), 200, 2));
        assert!(a.windows(2).all(|w| w[0].row < w[1].row));
    }
}
