//! How well a per-pixel uncertainty σ ranks the errors: Spearman's rank correlation of σ with the absolute
//! error, and sparsification curves with their area above the oracle (AUSE, Ilg et al. 2018; Poggi et al. 2020).
//!
//! Per frame, on the valid ground-truth pixels of the 240x320 target with GT in (0.01 m, 10 m] (the per-image
//! protocol's 10 m window): the pixels are removed in order of decreasing σ, [`SPARSIFICATION_STEPS`] fractions
//! from 0 to 95 %, and the RMSE and AbsRel of the remaining ones form the curve; the oracle removes them in order
//! of decreasing error instead. AUSE is the area between the two curves over the removed fraction (trapezoids on
//! [0, 0.95]); 0 means σ orders the errors perfectly. Curves, ρ and AUSE are averaged over frames.

use serde::Serialize;
use uwdepth_core::Grid;

use crate::{EvalError, GroundTruth};

/// Points of a sparsification curve: removed fractions 0, 1/20, ..., 19/20.
pub const SPARSIFICATION_STEPS: usize = 20;
/// Ground truth deeper than this is left out (the per-image protocol's widest window).
pub const MAX_DEPTH_M: f32 = 10.0;
/// Ground truth at or below this is left out (the per-image protocol's lower bound).
pub const MIN_DEPTH_M: f32 = 0.01;
/// Frames with fewer usable pixels are not scored (their curves would be a handful of pixels).
pub const MIN_PIXELS: usize = 100;

/// The removed fractions of the curves.
pub fn fractions() -> Vec<f64> {
    (0..SPARSIFICATION_STEPS).map(|i| i as f64 / SPARSIFICATION_STEPS as f64).collect()
}

/// Ranks from 1, ties sharing their mean rank.
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let mean_rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = mean_rank;
        }
        i = j + 1;
    }
    ranks
}

/// Spearman's rank correlation (Pearson's on the ranks, ties averaged); NaN when either side is constant.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        cov += (x - ma) * (y - mb);
        va += (x - ma) * (x - ma);
        vb += (y - mb) * (y - mb);
    }
    cov / (va * vb).sqrt()
}

/// The sparsification curve of `error` (per pixel, ≥ 0) when pixels are removed in decreasing order of `key`:
/// the root of the mean `error²` (`rms`) or the mean `error` of what remains, at [`fractions`].
pub fn sparsification(key: &[f64], error: &[f64], rms: bool) -> Vec<f64> {
    let mut order: Vec<usize> = (0..key.len()).collect();
    order.sort_by(|&a, &b| key[b].total_cmp(&key[a])); // most uncertain first
    // suffix[k] = Σ over order[k..] of the error (or its square).
    let mut suffix = vec![0.0; order.len() + 1];
    for k in (0..order.len()).rev() {
        let e = error[order[k]];
        suffix[k] = suffix[k + 1] + if rms { e * e } else { e };
    }
    let n = order.len();
    fractions()
        .iter()
        .map(|f| {
            let removed = ((f * n as f64).round() as usize).min(n - 1);
            let mean = suffix[removed] / (n - removed) as f64;
            if rms { mean.sqrt() } else { mean }
        })
        .collect()
}

/// The area between a curve and its oracle over the removed fraction (trapezoids, [`fractions`]).
pub fn ause(curve: &[f64], oracle: &[f64]) -> f64 {
    let step = 1.0 / SPARSIFICATION_STEPS as f64;
    let gap: Vec<f64> = curve.iter().zip(oracle).map(|(c, o)| c - o).collect();
    gap.windows(2).map(|w| 0.5 * (w[0] + w[1]) * step).sum()
}

/// The uncertainty evaluation of one method.
#[derive(Clone, Debug, Serialize)]
pub struct UncertaintyReport {
    /// Method key (as in the method reports).
    pub name: String,
    /// Frames scored.
    pub frames: usize,
    /// Frames left out for having fewer than [`MIN_PIXELS`] usable pixels.
    pub frames_too_small: usize,
    /// Mean over frames of Spearman's ρ between σ and |error|.
    pub spearman_abs_error: f64,
    /// Mean AUSE of the RMSE curve (metres).
    pub ause_rmse_m: f64,
    /// Mean AUSE of the AbsRel curve.
    pub ause_abs_rel: f64,
    /// The removed fractions of the curves.
    pub fractions: Vec<f64>,
    /// Mean RMSE (m) of the remaining pixels when the most uncertain are removed.
    pub rmse_by_sigma_m: Vec<f64>,
    /// Mean RMSE (m) when the largest errors are removed (the oracle).
    pub rmse_oracle_m: Vec<f64>,
    /// Mean AbsRel when the most uncertain are removed.
    pub abs_rel_by_sigma: Vec<f64>,
    /// Mean AbsRel when the largest relative errors are removed (the oracle).
    pub abs_rel_oracle: Vec<f64>,
}

/// Sums of one method's frames.
#[derive(Clone, Debug)]
pub struct UncertaintyAccumulator {
    name: String,
    frames: usize,
    too_small: usize,
    spearman: f64,
    ause_rmse: f64,
    ause_abs_rel: f64,
    curves: [Vec<f64>; 4],
}

impl UncertaintyAccumulator {
    /// An empty accumulator for method `name`.
    pub fn new(name: &str) -> Self {
        let zeros = || vec![0.0; SPARSIFICATION_STEPS];
        Self {
            name: name.to_string(),
            frames: 0,
            too_small: 0,
            spearman: 0.0,
            ause_rmse: 0.0,
            ause_abs_rel: 0.0,
            curves: [zeros(), zeros(), zeros(), zeros()],
        }
    }

    /// Scores one frame: prediction and σ at the target's size (240x320).
    pub fn add_frame(
        &mut self,
        stem: &str,
        pred_m: &Grid<f32>,
        sigma_m: &Grid<f32>,
        truth: &GroundTruth,
    ) -> Result<(), EvalError> {
        let target = &truth.target;
        let size = (target.depth_m.width(), target.depth_m.height());
        for grid in [pred_m, sigma_m] {
            if (grid.width(), grid.height()) != size {
                return Err(EvalError::PredictionSize {
                    stem: stem.to_string(),
                    found: (grid.width(), grid.height()),
                    expected: size,
                });
            }
        }
        let (mut sigma, mut abs_err, mut rel_err) = (Vec::new(), Vec::new(), Vec::new());
        let pixels = target.depth_m.as_slice().iter().zip(target.mask.as_slice());
        for (((&gt, &valid), &pred), &s) in pixels.zip(pred_m.as_slice()).zip(sigma_m.as_slice()) {
            if valid && gt > MIN_DEPTH_M && gt <= MAX_DEPTH_M && pred.is_finite() && s.is_finite() {
                let e = f64::from((pred - gt).abs());
                sigma.push(f64::from(s));
                abs_err.push(e);
                rel_err.push(e / f64::from(gt));
            }
        }
        if sigma.len() < MIN_PIXELS {
            self.too_small += 1;
            return Ok(());
        }
        let curves = [
            sparsification(&sigma, &abs_err, true),
            sparsification(&abs_err, &abs_err, true),
            sparsification(&sigma, &rel_err, false),
            sparsification(&rel_err, &rel_err, false),
        ];
        self.spearman += spearman(&sigma, &abs_err);
        self.ause_rmse += ause(&curves[0], &curves[1]);
        self.ause_abs_rel += ause(&curves[2], &curves[3]);
        for (sum, c) in self.curves.iter_mut().zip(&curves) {
            sum.iter_mut().zip(c).for_each(|(s, v)| *s += v);
        }
        self.frames += 1;
        Ok(())
    }

    /// The means over the scored frames (NaN where no frame was scored).
    pub fn finish(self) -> UncertaintyReport {
        let n = self.frames as f64;
        let [a, b, c, d] = self.curves.map(|c| c.into_iter().map(|v| v / n).collect::<Vec<f64>>());
        UncertaintyReport {
            name: self.name,
            frames: self.frames,
            frames_too_small: self.too_small,
            spearman_abs_error: self.spearman / n,
            ause_rmse_m: self.ause_rmse / n,
            ause_abs_rel: self.ause_abs_rel / n,
            fractions: fractions(),
            rmse_by_sigma_m: a,
            rmse_oracle_m: b,
            abs_rel_by_sigma: c,
            abs_rel_oracle: d,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_of_monotone_reversed_and_tied_orders() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((spearman(&a, &[10.0, 20.0, 30.0, 40.0, 1e6]) - 1.0).abs() < 1e-12);
        assert!((spearman(&a, &[5.0, 4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
        // scipy.stats.spearmanr([1, 2, 3, 4, 5], [2, 1, 4, 3, 5]) = 0.8
        assert!((spearman(&a, &[2.0, 1.0, 4.0, 3.0, 5.0]) - 0.8).abs() < 1e-12);
        assert!(spearman(&a, &[1.0; 5]).is_nan(), "a constant side has no rank correlation");
    }

    #[test]
    fn a_perfect_sigma_has_zero_ause_and_a_reversed_one_a_positive_area() {
        let error: Vec<f64> = (0..1000).map(|i| f64::from(i) * 0.001).collect();
        let oracle = sparsification(&error, &error, true);
        assert_eq!(oracle[0], (error.iter().map(|e| e * e).sum::<f64>() / 1000.0).sqrt());
        assert!(oracle.windows(2).all(|w| w[1] <= w[0]), "the oracle curve falls");
        let scaled: Vec<f64> = error.iter().map(|e| 3.0 * e + 1.0).collect();
        assert_eq!(ause(&sparsification(&scaled, &error, true), &oracle), 0.0, "any increasing σ is perfect");
        let reversed: Vec<f64> = error.iter().map(|e| -e).collect();
        let worst = sparsification(&reversed, &error, true);
        assert!(worst.windows(2).all(|w| w[1] >= w[0]), "removing the best pixels first raises the error");
        assert!(ause(&worst, &oracle) > 0.1, "{}", ause(&worst, &oracle));
        // The mean error's curve at 50 % removed: the mean of the lower half.
        let mean = sparsification(&error, &error, false);
        assert!((mean[10] - 0.2495).abs() < 1e-12, "{}", mean[10]);
    }
}
