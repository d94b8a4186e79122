//! The paper's evaluation protocol, as the authors' `test.py` computes it (spec §7).

use crate::stats::{nan_mean, nan_median};
use crate::{LOG_EPS, MetricsError, check_lengths};

/// The ranges `test.py` reports: all valid pixels, then `target < 5 m` and `target < 1 m`.
pub const REFERENCE_RANGES_M: [Option<f64>; 3] = [None, Some(5.0), Some(1.0)];

/// The four metrics of one batch.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PooledMetrics {
    /// `sqrt(mean((p - t)²))`, metres.
    pub rmse_lin: f64,
    /// `sqrt(mean(d²))` with `d = ln(p + eps) - ln(t + eps)` (`SILogLoss(correction=0, scaling=1)`).
    pub rmse_log: f64,
    /// `sqrt(mean(d²) - mean(d)²)` (`SILogLoss(correction=1, scaling=1)`); NaN when rounding makes the
    /// radicand negative, as in the reference.
    pub rmse_silog: f64,
    /// `mean(|p - t| / t)`.
    pub mare: f64,
    /// `mean(|p - t|)`, metres (the reference's logged `L1Loss`).
    pub mae: f64,
    /// Number of pooled pixels.
    pub pixels: usize,
}

/// The metrics over the pixels of a batch where `mask` is set and, for a finite `max_depth_m`, `target < max`
/// (strict, on the target). `None` when no pixel is left: `test.py` skips that batch for that range.
pub fn pooled_metrics(
    pred: &[f32],
    target: &[f32],
    mask: &[bool],
    max_depth_m: Option<f64>,
) -> Result<Option<PooledMetrics>, MetricsError> {
    check_lengths(pred, target, mask)?;
    let (mut n, mut se, mut sd, mut sd2, mut sare, mut sae) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
    for ((&p, &t), &m) in pred.iter().zip(target).zip(mask) {
        let (p, t) = (f64::from(p), f64::from(t));
        if !m || max_depth_m.is_some_and(|r| t >= r) {
            continue;
        }
        let d = (p + LOG_EPS).ln() - (t + LOG_EPS).ln();
        n += 1;
        se += (p - t) * (p - t);
        sd += d;
        sd2 += d * d;
        sare += (p - t).abs() / t;
        sae += (p - t).abs();
    }
    if n == 0 {
        return Ok(None);
    }
    let nf = n as f64;
    let (mean_d, mean_d2) = (sd / nf, sd2 / nf);
    Ok(Some(PooledMetrics {
        rmse_lin: (se / nf).sqrt(),
        rmse_log: mean_d2.sqrt(),
        rmse_silog: (mean_d2 - mean_d * mean_d).sqrt(),
        mare: sare / nf,
        mae: sae / nf,
        pixels: n,
    }))
}

/// Mean and median over batches of one metric.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// `np.nanmean` of the per-batch values.
    pub mean: f64,
    /// `np.nanmedian` of the per-batch values.
    pub median: f64,
}

impl Summary {
    fn of(values: &[f64]) -> Self {
        Self { mean: nan_mean(values), median: nan_median(values) }
    }
}

/// Per-batch values of one range, and their summaries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RangeResult {
    /// One entry per batch that had pixels in this range.
    pub per_batch: Vec<PooledMetrics>,
}

impl RangeResult {
    /// Mean and median of `rmse_lin`.
    pub fn rmse_lin(&self) -> Summary {
        self.summary(|m| m.rmse_lin)
    }
    /// Mean and median of `rmse_log`.
    pub fn rmse_log(&self) -> Summary {
        self.summary(|m| m.rmse_log)
    }
    /// Mean and median of `rmse_silog`.
    pub fn rmse_silog(&self) -> Summary {
        self.summary(|m| m.rmse_silog)
    }
    /// Mean and median of `mare`.
    pub fn mare(&self) -> Summary {
        self.summary(|m| m.mare)
    }
    /// Mean and median of any per-batch quantity.
    pub fn summary(&self, f: impl Fn(&PooledMetrics) -> f64) -> Summary {
        Summary::of(&self.per_batch.iter().map(f).collect::<Vec<_>>())
    }
}

/// Accumulates batches for a set of ranges, as `test.py`'s loop does.
#[derive(Clone, Debug, PartialEq)]
pub struct PooledEvaluation {
    ranges_m: Vec<Option<f64>>,
    results: Vec<RangeResult>,
}

impl Default for PooledEvaluation {
    /// The reference ranges: full, < 5 m, < 1 m.
    fn default() -> Self {
        Self::new(&REFERENCE_RANGES_M)
    }
}

impl PooledEvaluation {
    /// An evaluation over `ranges_m` (`None` = all valid pixels).
    pub fn new(ranges_m: &[Option<f64>]) -> Self {
        Self { ranges_m: ranges_m.to_vec(), results: vec![RangeResult::default(); ranges_m.len()] }
    }

    /// Adds one batch (all its images flattened together).
    pub fn add_batch(&mut self, pred: &[f32], target: &[f32], mask: &[bool]) -> Result<(), MetricsError> {
        for (range, result) in self.ranges_m.iter().zip(&mut self.results) {
            if let Some(m) = pooled_metrics(pred, target, mask, *range)? {
                result.per_batch.push(m);
            }
        }
        Ok(())
    }

    /// The ranges and their results.
    pub fn results(&self) -> impl Iterator<Item = (Option<f64>, &RangeResult)> {
        self.ranges_m.iter().copied().zip(&self.results)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_prediction_is_zero_and_empty_range_is_skipped() {
        let t = [2.0, 3.0, 4.0];
        let m = pooled_metrics(&t, &t, &[true; 3], None).unwrap().unwrap();
        assert_eq!((m.rmse_lin, m.rmse_log, m.mare, m.pixels), (0.0, 0.0, 0.0, 3));
        assert_eq!(pooled_metrics(&t, &t, &[true; 3], Some(2.0)).unwrap(), None);
        assert_eq!(pooled_metrics(&t, &t, &[false; 3], None).unwrap(), None);
    }

    #[test]
    fn range_cut_is_strict_on_the_target() {
        let m = pooled_metrics(&[1.0, 9.0], &[2.0, 5.0], &[true, true], Some(5.0)).unwrap().unwrap();
        assert_eq!(m.pixels, 1);
        assert_eq!(m.rmse_lin, 1.0);
    }

    #[test]
    fn mismatched_lengths_are_an_error() {
        assert!(pooled_metrics(&[1.0], &[1.0, 2.0], &[true], None).is_err());
    }
}
