//! # uwdepth-metrics
//!
//! Two evaluation protocols, both on flat `pred`/`target`/`mask` slices (any resolution):
//!
//! * [`pooled`]: exactly what the authors' `test.py` reports (spec §7): per batch, the valid pixels of the whole
//!   batch are pooled, optionally cut to `target < r`, and RMSE, RMSE(log), RMSE(SILog) and MARE are computed;
//!   over batches the mean and median are taken ignoring NaN. These are means of per-batch values, not global
//!   per-pixel statistics, and they are what the paper's Tables I/II contain.
//! * [`per_image`]: the protocol of the wider depth literature (KITTI/NYU style): per image, ground truth in
//!   `(min, max]`, prediction clamped to `min`, AbsRel, SqRel, MAE, RMSE, RMSE(log), SILog and δ thresholds,
//!   averaged over images.
//!
//! All arithmetic is in `f64`; logs use the reference's `eps = 1e-10`.

pub mod per_image;
pub mod pooled;
mod stats;

pub use stats::{nan_mean, nan_median};

/// The `eps` the reference adds inside logarithms (`SILogLoss`, spec §4).
pub const LOG_EPS: f64 = 1e-10;

/// An error in the inputs of a metric.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MetricsError {
    /// Prediction, target and mask do not have the same number of pixels.
    #[error("length mismatch: pred has {pred} values, target {target}, mask {mask}")]
    LengthMismatch {
        /// Values in the prediction.
        pred: usize,
        /// Values in the target.
        target: usize,
        /// Values in the mask.
        mask: usize,
    },
}

/// Checks that the three inputs have one value per pixel.
fn check_lengths(pred: &[f32], target: &[f32], mask: &[bool]) -> Result<(), MetricsError> {
    if pred.len() != target.len() || pred.len() != mask.len() {
        return Err(MetricsError::LengthMismatch { pred: pred.len(), target: target.len(), mask: mask.len() });
    }
    Ok(())
}
