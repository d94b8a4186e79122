//! Fusion of a predicted depth map with the sparse priors it was made from.
//!
//! A network trained on renders gets the scale of a real scene only roughly right, and the error varies across
//! the frame (it is largest in the near range), while at the priors the depth is known. [`fuse_with_priors`]
//! combines the two in two steps, the non-learnt form of the "global, then local, scale alignment" of monocular
//! depth with sparse metric points:
//!
//! 1. **Alignment** ([`alignment_factors`]): a smooth multiplicative field towards the priors.
//!    - At every prior's grid pixel (row and column rounded half to even, as S1 places it), the log-ratio
//!      `ln(prior depth / predicted depth)`, clamped to ±`ln(`[`MAX_RATIO`]`)` so that one wrong prior cannot
//!      scale its neighbourhood by more than that.
//!    - On nodes every [`NODE_STEP_PX`] pixels (and on the last row and column), the inverse-distance weighted
//!      mean of the log-ratios of the [`NEIGHBOURS`] nearest priors (weight `1 / max(d, 0.5 px)`); bilinear in
//!      between. The depth is multiplied by the field's `exp`.
//! 2. **Blend**: `S2 · S1 + (1 − S2) · aligned`, with the network's own prior maps: on a prior (S2 = 1) the
//!    prior's depth, beyond a few σ of S2 (10 px at 240x320) the aligned prediction. σ is multiplied by the
//!    same factors and by `1 − S2` (the priors are taken as exact).
//!
//! A prediction that already agrees with its priors keeps its shape between them. On the 12 FLSea example
//! frames it took the bundled model from AbsRel 0.107 to below S1's (docs/default-model.md).

use uwdepth_core::{Grid, SparsePoint};

use crate::PriorMaps;
use crate::maps::{grid_coordinate, is_placeable};

/// How many of the nearest priors are averaged at a node.
pub const NEIGHBOURS: usize = 16;
/// The largest correction factor a prior may ask for (and the smallest, its inverse).
pub const MAX_RATIO: f64 = 2.0;
/// Spacing of the nodes the field is computed on (pixels of the grid); bilinear in between.
pub const NODE_STEP_PX: usize = 4;
/// Distances below this (pixels) weigh as this, so that a node on a prior does not take its value alone.
const MIN_WEIGHT_DISTANCE_PX: f64 = 0.5;

/// A prior where the prediction can be compared with it.
#[derive(Clone, Copy, Debug)]
struct Anchor {
    row: f64,
    col: f64,
    log_ratio: f64,
}

/// The multiplicative correction of `depth_m` (a grid the priors' row and column coordinates refer to) towards
/// `priors`: one factor per pixel, or `None` when no prior is usable (a usable depth, on the grid, where the
/// prediction is finite and > 0). Multiply depth, and its uncertainty σ, by it.
pub fn alignment_factors(depth_m: &Grid<f32>, priors: &[SparsePoint]) -> uwdepth_core::Result<Option<Grid<f32>>> {
    let anchors = anchors(depth_m, priors);
    if anchors.is_empty() {
        return Ok(None);
    }
    let (w, h) = (depth_m.width(), depth_m.height());
    let node_rows = node_positions(h);
    let node_cols = node_positions(w);
    let mut scratch = Vec::with_capacity(anchors.len());
    let mut nodes = Vec::with_capacity(node_rows.len() * node_cols.len());
    for &r in &node_rows {
        for &c in &node_cols {
            nodes.push(node_log_ratio(r as f64, c as f64, &anchors, &mut scratch));
        }
    }
    let row_weights = interpolation(&node_rows, h);
    let col_weights = interpolation(&node_cols, w);
    let stride = node_cols.len();
    let mut factors = Vec::with_capacity(w * h);
    for &(r0, r1, tr) in &row_weights {
        for &(c0, c1, tc) in &col_weights {
            let top = nodes[r0 * stride + c0] * (1.0 - tc) + nodes[r0 * stride + c1] * tc;
            let bottom = nodes[r1 * stride + c0] * (1.0 - tc) + nodes[r1 * stride + c1] * tc;
            factors.push((top * (1.0 - tr) + bottom * tr).exp() as f32);
        }
    }
    Ok(Some(Grid::new(w, h, factors)?))
}

/// Fuses `depth_m` (and its σ, if given) with the priors it was predicted from, in place: alignment, then the
/// blend with S1 by S2 (module docs). `priors` are in the coordinates of the grid `maps` and `depth_m` share.
/// Returns whether any prior was usable; without one (or with the null prior) nothing changes.
pub fn fuse_with_priors(
    depth_m: &mut Grid<f32>,
    sigma_m: Option<&mut Grid<f32>>,
    priors: &[SparsePoint],
    maps: &PriorMaps,
) -> uwdepth_core::Result<bool> {
    let size = (depth_m.width(), depth_m.height());
    if (maps.s1_depth_m.width(), maps.s1_depth_m.height()) != size {
        return Err(uwdepth_core::CoreError::SizeMismatch {
            what: "prior maps for fusion",
            found: maps.s1_depth_m.as_slice().len(),
            expected: depth_m.as_slice().len(),
        });
    }
    if maps.is_null() {
        return Ok(false);
    }
    let Some(factors) = alignment_factors(depth_m, priors)? else { return Ok(false) };
    apply_factors(depth_m, &factors)?;
    let (s1, s2) = (maps.s1_depth_m.as_slice(), maps.s2_proximity.as_slice());
    for ((d, &prior), &w) in depth_m.as_mut_slice().iter_mut().zip(s1).zip(s2) {
        *d = w * prior + (1.0 - w) * *d;
    }
    if let Some(sigma) = sigma_m {
        apply_factors(sigma, &factors)?;
        for (s, &w) in sigma.as_mut_slice().iter_mut().zip(s2) {
            *s *= 1.0 - w;
        }
    }
    Ok(true)
}

/// Multiplies `values` by `factors` pixel by pixel (both the same size).
pub fn apply_factors(values: &mut Grid<f32>, factors: &Grid<f32>) -> uwdepth_core::Result<()> {
    if (values.width(), values.height()) != (factors.width(), factors.height()) {
        return Err(uwdepth_core::CoreError::SizeMismatch {
            what: "alignment factors",
            found: factors.as_slice().len(),
            expected: values.as_slice().len(),
        });
    }
    for (v, f) in values.as_mut_slice().iter_mut().zip(factors.as_slice()) {
        *v *= f;
    }
    Ok(())
}

/// The usable priors with their clamped log-ratio to the prediction at the pixel S1 places them on.
fn anchors(depth_m: &Grid<f32>, priors: &[SparsePoint]) -> Vec<Anchor> {
    let max_log = MAX_RATIO.ln();
    priors
        .iter()
        .filter(|p| is_placeable(p))
        .filter_map(|p| {
            let row = usize::try_from(grid_coordinate(p.row)).ok()?;
            let col = usize::try_from(grid_coordinate(p.col)).ok()?;
            let predicted = f64::from(depth_m.get(row, col)?);
            (predicted.is_finite() && predicted > 0.0).then(|| Anchor {
                row: p.row,
                col: p.col,
                log_ratio: (p.depth_m / predicted).ln().clamp(-max_log, max_log),
            })
        })
        .collect()
}

/// Node rows (or columns) of an axis of `len` pixels: every [`NODE_STEP_PX`], and the last pixel.
fn node_positions(len: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (0..len).step_by(NODE_STEP_PX).collect();
    if v.last().is_some_and(|&last| last + 1 < len) {
        v.push(len - 1);
    }
    v
}

/// For each pixel of an axis: the nodes before and after it and the weight of the one after.
fn interpolation(nodes: &[usize], len: usize) -> Vec<(usize, usize, f64)> {
    let mut k = 0;
    (0..len)
        .map(|x| {
            while k + 1 < nodes.len() && nodes[k + 1] <= x {
                k += 1;
            }
            if k + 1 == nodes.len() {
                (k, k, 0.0)
            } else {
                let t = (x - nodes[k]) as f64 / (nodes[k + 1] - nodes[k]) as f64;
                (k, k + 1, t)
            }
        })
        .collect()
}

/// The weighted mean log-ratio of the [`NEIGHBOURS`] anchors nearest to (row, col).
fn node_log_ratio(row: f64, col: f64, anchors: &[Anchor], scratch: &mut Vec<(f64, f64)>) -> f64 {
    scratch.clear();
    scratch.extend(anchors.iter().map(|a| ((a.row - row).powi(2) + (a.col - col).powi(2), a.log_ratio)));
    let k = NEIGHBOURS.min(scratch.len());
    if k < scratch.len() {
        scratch.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    }
    let (mut sum, mut weight) = (0.0, 0.0);
    for &(d2, log_ratio) in &scratch[..k] {
        let w = 1.0 / d2.sqrt().max(MIN_WEIGHT_DISTANCE_PX);
        sum += w * log_ratio;
        weight += w;
    }
    sum / weight
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(row: f64, col: f64, depth_m: f64) -> SparsePoint {
        SparsePoint { row, col, depth_m }
    }

    #[test]
    fn a_prediction_off_by_one_factor_everywhere_is_corrected_exactly() {
        let depth = Grid::filled(33, 21, 2.0_f32).unwrap();
        let priors: Vec<_> = (0..20).map(|i| point(f64::from(i % 5) * 5.0, f64::from(i / 5) * 8.0, 3.0)).collect();
        let factors = alignment_factors(&depth, &priors).unwrap().unwrap();
        assert!(factors.as_slice().iter().all(|&f| (f - 1.5).abs() < 1e-6), "every factor is 3/2");
    }

    #[test]
    fn agreeing_priors_leave_the_prediction_unchanged() {
        let values: Vec<f32> = (0..40 * 30).map(|i| 1.0 + (i % 17) as f32 * 0.25).collect();
        let depth = Grid::new(40, 30, values).unwrap();
        let priors: Vec<_> = [(3, 4), (20, 30), (29, 0), (10, 39)]
            .iter()
            .map(|&(r, c)| point(r as f64, c as f64, f64::from(depth.get(r, c).unwrap())))
            .collect();
        let mut aligned = depth.clone();
        apply_factors(&mut aligned, &alignment_factors(&depth, &priors).unwrap().unwrap()).unwrap();
        assert_eq!(aligned, depth);
    }

    #[test]
    fn the_correction_follows_the_nearest_priors_and_is_clamped() {
        // Left half: priors twice as deep as predicted; right half: a prior 10x shallower, clamped to 1/2.
        let depth = Grid::filled(64, 16, 1.0_f32).unwrap();
        let mut priors: Vec<_> = (0..NEIGHBOURS).map(|i| point((i % 16) as f64, 0.0, 2.0)).collect();
        priors.extend((0..NEIGHBOURS).map(|i| point((i % 16) as f64, 63.0, 0.1)));
        let f = alignment_factors(&depth, &priors).unwrap().unwrap();
        let (left, right) = (f.get(8, 0).unwrap(), f.get(8, 63).unwrap());
        assert!(left > 1.5 && left <= 2.0 + 1e-6, "left {left}");
        assert!((0.5 - 1e-6..0.67).contains(&right), "right {right}");
        assert!(f.get(8, 16).unwrap() > 1.5 && f.get(8, 48).unwrap() < 0.67, "each side follows its own priors");
    }

    #[test]
    fn unusable_priors_give_no_factors() {
        let mut depth = Grid::filled(8, 8, 1.0_f32).unwrap();
        depth.as_mut_slice()[0] = f32::NAN;
        let priors = [point(0.0, 0.0, 2.0), point(-3.0, 2.0, 2.0), point(2.0, 2.0, -1.0), point(f64::NAN, 1.0, 1.0)];
        assert!(alignment_factors(&depth, &priors).unwrap().is_none());
        assert!(alignment_factors(&depth, &[]).unwrap().is_none());
    }

    #[test]
    fn nodes_cover_the_last_pixel_and_interpolate_between() {
        assert_eq!(node_positions(9), vec![0, 4, 8]);
        assert_eq!(node_positions(10), vec![0, 4, 8, 9]);
        assert_eq!(node_positions(1), vec![0]);
        let weights = interpolation(&node_positions(10), 10);
        assert_eq!(weights[2], (0, 1, 0.5));
        assert_eq!(weights[8], (2, 3, 0.0));
        assert_eq!(weights[9], (3, 3, 0.0));
    }

    #[test]
    fn fusion_takes_the_prior_on_it_and_the_aligned_prediction_far_from_it() {
        let config = crate::PriorMapConfig::default();
        let priors = [point(120.0, 160.0, 4.0)];
        let maps = crate::prior_maps(&priors, &config).unwrap();
        let mut depth = Grid::filled(320, 240, 2.0_f32).unwrap();
        let mut sigma = Grid::filled(320, 240, 0.5_f32).unwrap();
        assert!(fuse_with_priors(&mut depth, Some(&mut sigma), &priors, &maps).unwrap());
        assert_eq!(depth.get(120, 160), Some(4.0), "on the prior: its depth");
        assert_eq!(sigma.get(120, 160), Some(0.0));
        // Far away: the prediction scaled by the clamped ratio 2, σ with it.
        assert!((depth.get(0, 0).unwrap() - 4.0).abs() < 1e-5 && (sigma.get(0, 0).unwrap() - 1.0).abs() < 1e-5);

        let null = crate::prior_maps(&[], &config).unwrap();
        let mut untouched = Grid::filled(320, 240, 2.0_f32).unwrap();
        assert!(!fuse_with_priors(&mut untouched, None, &priors, &null).unwrap());
        assert!(untouched.as_slice().iter().all(|&d| d == 2.0));
        let small = crate::prior_maps(&priors, &crate::PriorMapConfig::scaled(32, 24)).unwrap();
        assert!(fuse_with_priors(&mut untouched, None, &priors, &small).is_err(), "maps of another size");
    }

    #[test]
    fn factors_of_the_wrong_size_are_an_error() {
        let mut values = Grid::filled(4, 4, 1.0_f32).unwrap();
        assert!(apply_factors(&mut values, &Grid::filled(4, 3, 1.0).unwrap()).is_err());
    }
}
