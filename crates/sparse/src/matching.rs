//! Brute-force L2 matching with cross-check (OpenCV's `BFMatcher(NORM_L2, crossCheck=True)`): a pair `(i, j)`
//! is kept when `j` is the nearest descriptor of `b` to `a[i]` and `i` the nearest of `a` to `b[j]`. There is no
//! ratio test (spec §6). Ties go to the lower index.

use rayon::prelude::*;

use crate::sift::DESCRIPTOR_LEN;

/// Squared L2 distance of two descriptors (8 lanes, so that it vectorises; the sum order is fixed).
fn distance2(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    for (ca, cb) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            let d = ca[k] - cb[k];
            lanes[k] += d * d;
        }
    }
    lanes.iter().sum()
}

/// The nearest row of `set` to `query`: `(index, squared distance)`.
fn nearest(query: &[f32], set: &[f32]) -> Option<(usize, f32)> {
    let mut best: Option<(usize, f32)> = None;
    for (j, candidate) in set.chunks_exact(DESCRIPTOR_LEN).enumerate() {
        let d = distance2(query, candidate);
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((j, d));
        }
    }
    best
}

/// Mutual nearest neighbours between descriptor blocks `a` and `b` (rows of 128), in the order of `a`:
/// `(index in a, index in b, L2 distance)`.
pub fn mutual_matches(a: &[f32], b: &[f32]) -> Vec<(usize, usize, f32)> {
    let forward: Vec<Option<(usize, f32)>> = a.par_chunks_exact(DESCRIPTOR_LEN).map(|q| nearest(q, b)).collect();
    let backward: Vec<Option<(usize, f32)>> = b.par_chunks_exact(DESCRIPTOR_LEN).map(|q| nearest(q, a)).collect();
    forward
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let (j, d) = (*f)?;
            let (back, _) = backward[j]?;
            (back == i).then_some((i, j, d.sqrt()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn descriptor(seed: usize) -> Vec<f32> {
        (0..DESCRIPTOR_LEN).map(|k| ((seed * 31 + k * 7) % 23) as f32).collect()
    }

    #[test]
    fn mutual_nearest_keeps_only_symmetric_pairs() {
        // b holds a's descriptors 0..4 in reverse order, plus a near copy of a[0] that a[0] prefers.
        let a: Vec<f32> = (0..5).flat_map(descriptor).collect();
        let mut near0 = descriptor(0);
        near0[0] += 0.5;
        let b: Vec<f32> = (0..5).rev().flat_map(descriptor).chain(near0).collect();
        let matches = mutual_matches(&a, &b);
        let pairs: Vec<(usize, usize)> = matches.iter().map(|m| (m.0, m.1)).collect();
        assert_eq!(pairs, vec![(0, 4), (1, 3), (2, 2), (3, 1), (4, 0)]);
        assert!(matches.iter().all(|m| m.2 == 0.0));
    }
}
