//! The per-image protocol of the depth-estimation literature (Eigen et al. 2014; KITTI and NYU benchmarks).
//!
//! Per image: ground truth valid and in `(min_depth_m, max_depth_m]`; the prediction clamped to at least
//! `min_depth_m`; then the metrics below; over a data set, the mean over images.

use crate::{MetricsError, check_lengths};

/// The lower ground-truth bound and prediction clamp of the protocol, metres.
pub const DEFAULT_MIN_DEPTH_M: f64 = 0.01;
/// The δ-accuracy base: δ_k is the fraction of pixels with `max(p/t, t/p) < 1.25^k`.
pub const DELTA_BASE: f64 = 1.25;
/// SILog is reported ×100 (KITTI convention).
pub const SILOG_SCALE: f64 = 100.0;

/// The ground-truth range of one evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthWindow {
    /// Exclusive lower bound on the ground truth, and lower clamp of the prediction, metres.
    pub min_depth_m: f64,
    /// Inclusive upper bound on the ground truth, metres.
    pub max_depth_m: f64,
}

impl DepthWindow {
    /// `(0.01 m, max_depth_m]`.
    pub fn up_to(max_depth_m: f64) -> Self {
        Self { min_depth_m: DEFAULT_MIN_DEPTH_M, max_depth_m }
    }
}

/// The metrics of one image.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ImageMetrics {
    /// `mean(|p - t| / t)`.
    pub abs_rel: f64,
    /// `mean((p - t)² / t)`, metres.
    pub sq_rel: f64,
    /// `mean(|p - t|)`, metres.
    pub mae: f64,
    /// `sqrt(mean((p - t)²))`, metres.
    pub rmse: f64,
    /// `sqrt(mean((ln p - ln t)²))`.
    pub rmse_log: f64,
    /// `100 · sqrt(mean(d²) - mean(d)²)`, `d = ln p - ln t`.
    pub silog: f64,
    /// Fractions of pixels with `max(p/t, t/p) < 1.25^k`, k = 1, 2, 3.
    pub delta: [f64; 3],
    /// Pixels evaluated.
    pub pixels: usize,
}

/// The metrics of one image, or `None` when no pixel lies in the window.
pub fn image_metrics(
    pred: &[f32],
    target: &[f32],
    mask: &[bool],
    window: DepthWindow,
) -> Result<Option<ImageMetrics>, MetricsError> {
    check_lengths(pred, target, mask)?;
    let mut acc = [0.0f64; 9];
    let mut n = 0usize;
    for ((&p, &t), &m) in pred.iter().zip(target).zip(mask) {
        let t = f64::from(t);
        if !m || !t.is_finite() || t <= window.min_depth_m || t > window.max_depth_m {
            continue;
        }
        let p = f64::from(p).max(window.min_depth_m);
        let p = if p.is_nan() { window.min_depth_m } else { p };
        let err = p - t;
        let d = p.ln() - t.ln();
        let ratio = (p / t).max(t / p);
        n += 1;
        acc[0] += err.abs() / t;
        acc[1] += err * err / t;
        acc[2] += err.abs();
        acc[3] += err * err;
        acc[4] += d * d;
        acc[5] += d;
        for k in 0..3 {
            if ratio < DELTA_BASE.powi(k as i32 + 1) {
                acc[6 + k] += 1.0;
            }
        }
    }
    if n == 0 {
        return Ok(None);
    }
    let nf = n as f64;
    let mean = acc.map(|s| s / nf);
    Ok(Some(ImageMetrics {
        abs_rel: mean[0],
        sq_rel: mean[1],
        mae: mean[2],
        rmse: mean[3].sqrt(),
        rmse_log: mean[4].sqrt(),
        silog: SILOG_SCALE * (mean[4] - mean[5] * mean[5]).max(0.0).sqrt(),
        delta: [mean[6], mean[7], mean[8]],
        pixels: n,
    }))
}

/// Per-image metrics over a data set.
#[derive(Clone, Debug, PartialEq)]
pub struct PerImageEvaluation {
    window: DepthWindow,
    images: Vec<ImageMetrics>,
    skipped: usize,
}

impl PerImageEvaluation {
    /// An evaluation with the given ground-truth window.
    pub fn new(window: DepthWindow) -> Self {
        Self { window, images: Vec::new(), skipped: 0 }
    }

    /// Adds one image and returns its metrics; an image without pixels in the window is counted in
    /// [`skipped`](Self::skipped) and gives `None`.
    pub fn add_image(
        &mut self,
        pred: &[f32],
        target: &[f32],
        mask: &[bool],
    ) -> Result<Option<ImageMetrics>, MetricsError> {
        let metrics = image_metrics(pred, target, mask, self.window)?;
        match metrics {
            Some(m) => self.images.push(m),
            None => self.skipped += 1,
        }
        Ok(metrics)
    }

    /// The window.
    pub fn window(&self) -> DepthWindow {
        self.window
    }

    /// The evaluated images' metrics, in order.
    pub fn images(&self) -> &[ImageMetrics] {
        &self.images
    }

    /// Images with no pixel in the window.
    pub fn skipped(&self) -> usize {
        self.skipped
    }

    /// The mean over images of every metric; `None` when no image was evaluated.
    pub fn mean(&self) -> Option<ImageMetrics> {
        let n = self.images.len();
        if n == 0 {
            return None;
        }
        let avg = |f: &dyn Fn(&ImageMetrics) -> f64| self.images.iter().map(f).sum::<f64>() / n as f64;
        Some(ImageMetrics {
            abs_rel: avg(&|m| m.abs_rel),
            sq_rel: avg(&|m| m.sq_rel),
            mae: avg(&|m| m.mae),
            rmse: avg(&|m| m.rmse),
            rmse_log: avg(&|m| m.rmse_log),
            silog: avg(&|m| m.silog),
            delta: [avg(&|m| m.delta[0]), avg(&|m| m.delta[1]), avg(&|m| m.delta[2])],
            pixels: self.images.iter().map(|m| m.pixels).sum(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_values() {
        // t = 1, 2; p = 2, 2 → errors 1, 0.
        let m = image_metrics(&[2.0, 2.0], &[1.0, 2.0], &[true, true], DepthWindow::up_to(10.0)).unwrap().unwrap();
        assert_eq!(m.abs_rel, 0.5);
        assert_eq!(m.sq_rel, 0.5);
        assert_eq!(m.mae, 0.5);
        assert!((m.rmse - 0.5f64.sqrt()).abs() < 1e-15);
        assert!((m.rmse_log - (0.5 * 2f64.ln().powi(2)).sqrt()).abs() < 1e-15);
        // d = ln 2, 0 → var = (ln 2)²/4.
        assert!((m.silog - 100.0 * 2f64.ln() / 2.0).abs() < 1e-12);
        // ratio 2 > 1.25³ ≈ 1.95: only the exact pixel counts.
        assert_eq!(m.delta, [0.5, 0.5, 0.5]);
    }

    #[test]
    fn window_and_clamp() {
        let w = DepthWindow::up_to(5.0);
        // t = 5 is inside (inclusive), 6 is outside, 0.01 is outside (exclusive); p = 0 is clamped to 0.01.
        let m = image_metrics(&[0.0, 1.0, 1.0], &[5.0, 6.0, 0.01], &[true; 3], w).unwrap().unwrap();
        assert_eq!(m.pixels, 1);
        assert!((m.mae - 4.99).abs() < 1e-12);
        let mut e = PerImageEvaluation::new(w);
        e.add_image(&[1.0], &[9.0], &[true]).unwrap();
        assert_eq!((e.skipped(), e.mean()), (1, None));
    }
}
