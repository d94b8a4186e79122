//! Prior holes: a training augmentation of our own (not in the reference) that removes every prior inside one or
//! two random rectangles of the frame before the prior subset is drawn.
//!
//! Where the priors come from decides where they are missing. Rendered dives have none in open water (SIFT finds
//! no features there, random priors are drawn from valid ground truth only), so a model trained on them learns
//! "no prior nearby (S2 ≈ 0) → far", and on real frames it pushes every textureless patch of nearby rock or sand
//! into the distance. Holes at random places make the absence of priors say nothing about range.
//!
//! One draw: with probability [`HOLE_PROBABILITY`], 1 or 2 rectangles, each side a uniform fraction in
//! [`HOLE_SIDE`] of the grid's side, placed uniformly inside the grid; the points in any of them are dropped.

use uwdepth_core::SparsePoint;
use uwdepth_core::rng::SplitMix64;

/// Probability that a sample gets holes.
pub const HOLE_PROBABILITY: f64 = 0.5;
/// Most rectangles per sample.
pub const MAX_HOLES: usize = 2;
/// A rectangle's side as a fraction of the grid's side, uniform in this range.
pub const HOLE_SIDE: (f64, f64) = (0.2, 0.5);

/// A rectangle in the prior grid: rows `row0..row1`, columns `col0..col1` (sub-pixel, half-open).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hole {
    /// First row.
    pub row0: f64,
    /// End row.
    pub row1: f64,
    /// First column.
    pub col0: f64,
    /// End column.
    pub col1: f64,
}

impl Hole {
    /// Whether `p` lies inside.
    pub fn contains(&self, p: &SparsePoint) -> bool {
        (self.row0..self.row1).contains(&p.row) && (self.col0..self.col1).contains(&p.col)
    }
}

/// Draws the holes of one sample in a `height x width` prior grid (none with probability `1 - HOLE_PROBABILITY`).
pub fn draw_holes(rng: &mut SplitMix64, height: usize, width: usize) -> Vec<Hole> {
    if rng.next_f64() >= HOLE_PROBABILITY {
        return Vec::new();
    }
    let count = 1 + rng.below(MAX_HOLES as u64) as usize;
    let (h, w) = (height as f64, width as f64);
    (0..count)
        .map(|_| {
            let side = |rng: &mut SplitMix64| HOLE_SIDE.0 + (HOLE_SIDE.1 - HOLE_SIDE.0) * rng.next_f64();
            let (hh, hw) = (side(rng) * h, side(rng) * w);
            let (row0, col0) = (rng.next_f64() * (h - hh), rng.next_f64() * (w - hw));
            Hole { row0, row1: row0 + hh, col0, col1: col0 + hw }
        })
        .collect()
}

/// The points outside every hole, in their order.
pub fn outside_holes(points: &[SparsePoint], holes: &[Hole]) -> Vec<SparsePoint> {
    points.iter().filter(|p| !holes.iter().any(|h| h.contains(p))).copied().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_inside_a_hole_are_dropped_and_the_rest_keep_their_order() {
        let points: Vec<SparsePoint> =
            (0..10).map(|i| SparsePoint { row: f64::from(i), col: f64::from(i), depth_m: 1.0 }).collect();
        let hole = Hole { row0: 2.0, row1: 5.0, col0: 0.0, col1: 4.5 };
        let kept = outside_holes(&points, &[hole]);
        let rows: Vec<f64> = kept.iter().map(|p| p.row).collect();
        assert_eq!(rows, [0.0, 1.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        assert_eq!(outside_holes(&points, &[]), points);
    }

    #[test]
    fn holes_are_seeded_inside_the_grid_and_of_the_stated_size() {
        assert_eq!(draw_holes(&mut SplitMix64::new(4), 144, 192), draw_holes(&mut SplitMix64::new(4), 144, 192));
        let mut rng = SplitMix64::new(8);
        let (mut with_holes, mut total) = (0, 0);
        for _ in 0..1000 {
            let holes = draw_holes(&mut rng, 240, 320);
            with_holes += usize::from(!holes.is_empty());
            total += holes.len();
            for h in holes {
                assert!(h.row0 >= 0.0 && h.row1 <= 240.0 && h.col0 >= 0.0 && h.col1 <= 320.0, "{h:?}");
                let (fh, fw) = ((h.row1 - h.row0) / 240.0, (h.col1 - h.col0) / 320.0);
                assert!((0.2..=0.5).contains(&fh) && (0.2..=0.5).contains(&fw), "{h:?}");
            }
        }
        assert!((430..570).contains(&with_holes), "{with_holes} of 1000 with holes");
        assert!(total > with_holes + 150 && total < 2 * with_holes, "{total} holes in {with_holes} samples");
    }
}
