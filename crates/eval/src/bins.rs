//! Error as a function of ground-truth depth, and the joint histogram of predicted and true depth.

use serde::Serialize;

/// Width of the ground-truth depth bins of the error-vs-depth curves, metres.
pub const DEPTH_BIN_M: f64 = 0.5;
/// Cell size of the predicted-vs-true density histogram, metres.
pub const DENSITY_CELL_M: f64 = 0.05;
/// Depth range the density histogram covers, metres (FLSea's ground truth stays below about 25 m).
pub const DENSITY_RANGE_M: f64 = 40.0;

/// Per-bin sums of the error-vs-depth curves.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DepthBins {
    count: Vec<u64>,
    sum_sq_err: Vec<f64>,
    sum_abs_rel: Vec<f64>,
}

/// One bin of an error-vs-depth curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DepthBin {
    /// Lower edge (inclusive), metres.
    pub lower_m: f64,
    /// Upper edge (exclusive), metres.
    pub upper_m: f64,
    /// Pixels in the bin.
    pub pixels: u64,
    /// `sqrt(mean((p - t)²))` over the bin's pixels, metres.
    pub rmse_m: f64,
    /// `mean(|p - t| / t)` over the bin's pixels.
    pub abs_rel: f64,
}

impl DepthBins {
    /// Adds the valid pixels of one image.
    pub fn add(&mut self, pred: &[f32], target: &[f32], mask: &[bool]) {
        for ((&p, &t), &m) in pred.iter().zip(target).zip(mask) {
            let (p, t) = (f64::from(p), f64::from(t));
            if !m || !t.is_finite() || t <= 0.0 {
                continue;
            }
            let bin = (t / DEPTH_BIN_M) as usize;
            if bin >= self.count.len() {
                self.count.resize(bin + 1, 0);
                self.sum_sq_err.resize(bin + 1, 0.0);
                self.sum_abs_rel.resize(bin + 1, 0.0);
            }
            self.count[bin] += 1;
            self.sum_sq_err[bin] += (p - t) * (p - t);
            self.sum_abs_rel[bin] += (p - t).abs() / t;
        }
    }

    /// The non-empty bins, nearest first.
    pub fn bins(&self) -> Vec<DepthBin> {
        (0..self.count.len())
            .filter(|&i| self.count[i] > 0)
            .map(|i| {
                let n = self.count[i] as f64;
                DepthBin {
                    lower_m: i as f64 * DEPTH_BIN_M,
                    upper_m: (i + 1) as f64 * DEPTH_BIN_M,
                    pixels: self.count[i],
                    rmse_m: (self.sum_sq_err[i] / n).sqrt(),
                    abs_rel: self.sum_abs_rel[i] / n,
                }
            })
            .collect()
    }
}

/// Counts of (true depth, predicted depth) pairs on a square grid of [`DENSITY_CELL_M`] cells over
/// `[0, DENSITY_RANGE_M)` on both axes.
#[derive(Clone, Debug, PartialEq)]
pub struct DensityHistogram {
    cells: usize,
    counts: Vec<u64>,
    outside: u64,
}

impl Default for DensityHistogram {
    fn default() -> Self {
        let cells = (DENSITY_RANGE_M / DENSITY_CELL_M).round() as usize;
        Self { cells, counts: vec![0; cells * cells], outside: 0 }
    }
}

impl DensityHistogram {
    /// Adds the valid pixels of one image.
    pub fn add(&mut self, pred: &[f32], target: &[f32], mask: &[bool]) {
        for ((&p, &t), &m) in pred.iter().zip(target).zip(mask) {
            let (p, t) = (f64::from(p), f64::from(t));
            if !m || !t.is_finite() || t <= 0.0 {
                continue;
            }
            match (self.cell(t), self.cell(p)) {
                (Some(ct), Some(cp)) => self.counts[cp * self.cells + ct] += 1,
                _ => self.outside += 1,
            }
        }
    }

    fn cell(&self, depth_m: f64) -> Option<usize> {
        let c = (depth_m / DENSITY_CELL_M).floor();
        (c >= 0.0 && c < self.cells as f64).then_some(c as usize)
    }

    /// Cells per axis.
    pub fn cells(&self) -> usize {
        self.cells
    }

    /// The count of cell (`true_cell`, `pred_cell`).
    pub fn count(&self, true_cell: usize, pred_cell: usize) -> u64 {
        self.counts.get(pred_cell * self.cells + true_cell).copied().unwrap_or(0)
    }

    /// Pairs outside the covered range (either depth).
    pub fn outside(&self) -> u64 {
        self.outside
    }

    /// The smallest depth (a multiple of the cell size) below which a fraction `q` of the pairs' true depths lie.
    pub fn true_depth_quantile_m(&self, q: f64) -> f64 {
        let total: u64 = self.counts.iter().sum();
        let goal = (q * total as f64).ceil() as u64;
        let mut seen = 0u64;
        for ct in 0..self.cells {
            seen += (0..self.cells).map(|cp| self.count(ct, cp)).sum::<u64>();
            if seen >= goal {
                return (ct + 1) as f64 * DENSITY_CELL_M;
            }
        }
        DENSITY_RANGE_M
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_hold_their_pixels() {
        let mut b = DepthBins::default();
        b.add(&[1.0, 2.0, 9.0], &[0.9, 1.0, 1.2], &[true, true, false]);
        let bins = b.bins();
        assert_eq!(bins.len(), 2);
        assert_eq!((bins[0].lower_m, bins[0].pixels), (0.5, 1));
        assert!((bins[1].rmse_m - 1.0).abs() < 1e-12);
        assert!((bins[1].abs_rel - 1.0).abs() < 1e-12);
    }

    #[test]
    fn density_counts_and_quantile() {
        let mut d = DensityHistogram::default();
        d.add(&[1.0, 1.02, 99.0], &[1.01, 1.0, 2.0], &[true; 3]);
        assert_eq!(d.count(20, 20), 2);
        assert_eq!(d.outside(), 1);
        assert!((d.true_depth_quantile_m(1.0) - 1.05).abs() < 1e-12);
    }
}
