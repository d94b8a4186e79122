//! One evaluated method (a model with priors, the null prior, the prior-only baseline, ...): both protocols,
//! the error-vs-depth bins and the density histogram, accumulated frame by frame.

use uwdepth_core::Grid;
use uwdepth_core::resize::resize_bilinear_f32;
use uwdepth_metrics::per_image::{DepthWindow, PerImageEvaluation};
use uwdepth_metrics::pooled::{PooledEvaluation, REFERENCE_RANGES_M, pooled_metrics};
use uwdepth_metrics::{nan_mean, nan_median};

use crate::bins::{DensityHistogram, DepthBins};
use crate::report::{
    FrameReport, MethodReport, PerImageReport, RangeReport, RangeValue, Summary, TestPyReport, WindowReport,
    WindowValue,
};
use crate::{EvalError, GroundTruth};

/// The ground-truth windows of the per-image protocol, metres (SPADE-style re-scoring: 10, 5 and 2 m).
pub const PER_IMAGE_WINDOWS_M: [f64; 3] = [10.0, 5.0, 2.0];
/// `test.py`'s batch size (spec §7).
pub const TEST_PY_BATCH: usize = 8;

/// How `test.py`-protocol batches are formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pooling {
    /// Frames pooled per batch.
    pub batch: usize,
    /// Drop a last, incomplete batch (as `test.py`'s `DataLoader(drop_last=True)`).
    pub drop_last: bool,
}

impl Pooling {
    /// Exactly `test.py`: batches of 8, an incomplete last batch dropped.
    pub const TEST_PY: Self = Self { batch: TEST_PY_BATCH, drop_last: true };
}

impl Default for Pooling {
    /// Batches of 8 like `test.py`, but the last incomplete batch is evaluated, so every frame counts.
    fn default() -> Self {
        Self { batch: TEST_PY_BATCH, drop_last: false }
    }
}

/// The frames of the batch being filled.
#[derive(Clone, Debug, Default)]
struct PendingBatch {
    pred: Vec<f32>,
    target: Vec<f32>,
    mask: Vec<bool>,
    frames: usize,
    target_max_m: f64,
}

/// Accumulates one method over a data set.
#[derive(Clone, Debug)]
pub struct MethodAccumulator {
    name: String,
    label: String,
    pooling: Pooling,
    keep_frames: bool,
    pooled: PooledEvaluation,
    pending: PendingBatch,
    target_max_per_batch: Vec<f64>,
    per_image: Vec<PerImageEvaluation>,
    bins: DepthBins,
    density: DensityHistogram,
    frames: Vec<FrameReport>,
    frames_added: usize,
}

impl MethodAccumulator {
    /// A method called `name` (a JSON key such as `udfnet_priors`) and `label` (for tables and plots). With
    /// `keep_frames`, per-frame numbers are kept for the report.
    pub fn new(name: &str, label: &str, pooling: Pooling, keep_frames: bool) -> Result<Self, EvalError> {
        if pooling.batch == 0 {
            return Err(EvalError::BadOption { option: "pool batch", reason: "must be at least 1".into() });
        }
        Ok(Self {
            name: name.to_string(),
            label: label.to_string(),
            pooling,
            keep_frames,
            pooled: PooledEvaluation::default(),
            pending: PendingBatch::default(),
            target_max_per_batch: Vec::new(),
            per_image: PER_IMAGE_WINDOWS_M.iter().map(|&m| PerImageEvaluation::new(DepthWindow::up_to(m))).collect(),
            bins: DepthBins::default(),
            density: DensityHistogram::default(),
            frames: Vec::new(),
            frames_added: 0,
        })
    }

    /// The method's label.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// Adds the prediction of one frame (metres, at the target's 240x320 size).
    pub fn add_frame(&mut self, stem: &str, pred_m: &Grid<f32>, truth: &GroundTruth) -> Result<(), EvalError> {
        let target = &truth.target;
        let size = (pred_m.width(), pred_m.height());
        let want = (target.depth_m.width(), target.depth_m.height());
        if size != want {
            return Err(EvalError::PredictionSize { stem: stem.to_string(), found: size, expected: want });
        }
        let count = uwdepth_core::validity::count_non_finite(pred_m.as_slice());
        if count > 0 {
            return Err(EvalError::NonFinitePrediction { stem: stem.to_string(), count });
        }
        let (p, t, m) = (pred_m.as_slice(), target.depth_m.as_slice(), target.mask.as_slice());
        let mut frame = FrameReport { stem: stem.to_string(), test_py: Vec::new(), per_image: Vec::new() };
        for range in REFERENCE_RANGES_M {
            let metrics = pooled_metrics(p, t, m, range)?;
            frame.test_py.push(RangeValue { max_depth_m: range, metrics });
        }
        self.bins.add(p, t, m);
        self.density.add(p, t, m);

        let full = &truth.full_depth_m;
        let upsampled;
        let pred_full = if (full.width(), full.height()) == size {
            pred_m
        } else {
            upsampled = resize_bilinear_f32(pred_m, full.width(), full.height())?;
            &upsampled
        };
        let full_mask = truth.full_mask.as_slice();
        for eval in &mut self.per_image {
            let metrics = eval.add_image(pred_full.as_slice(), full.as_slice(), full_mask)?;
            frame.per_image.push(WindowValue { max_depth_m: eval.window().max_depth_m, metrics });
        }
        if self.keep_frames {
            self.frames.push(frame);
        }

        self.pending.pred.extend_from_slice(p);
        self.pending.target.extend_from_slice(t);
        self.pending.mask.extend_from_slice(m);
        self.pending.frames += 1;
        self.pending.target_max_m = self.pending.target_max_m.max(f64::from(target.max_valid_m));
        self.frames_added += 1;
        if self.pending.frames == self.pooling.batch {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), EvalError> {
        let batch = std::mem::take(&mut self.pending);
        self.pooled.add_batch(&batch.pred, &batch.target, &batch.mask)?;
        self.target_max_per_batch.push(batch.target_max_m);
        Ok(())
    }

    /// Closes the last batch and returns the report and the density histogram (for the scatter plot).
    pub fn finish(mut self) -> Result<(MethodReport, DensityHistogram), EvalError> {
        let frames_dropped = if self.pending.frames > 0 && self.pooling.drop_last {
            self.pending.frames
        } else {
            if self.pending.frames > 0 {
                self.flush()?;
            }
            0
        };
        let ranges = self
            .pooled
            .results()
            .map(|(max_depth_m, r)| RangeReport {
                max_depth_m,
                batches: r.per_batch.len(),
                mean: Summary::of(&r.per_batch, nan_mean),
                median: Summary::of(&r.per_batch, nan_median),
                per_batch: r.per_batch.clone(),
            })
            .collect();
        let test_py = TestPyReport {
            pool_batch: self.pooling.batch,
            drop_last: self.pooling.drop_last,
            frames_dropped,
            ranges,
            target_max_mean_m: nan_mean(&self.target_max_per_batch),
            target_max_median_m: nan_median(&self.target_max_per_batch),
        };
        let per_image = PerImageReport {
            windows: self
                .per_image
                .iter()
                .map(|e| WindowReport {
                    min_depth_m: e.window().min_depth_m,
                    max_depth_m: e.window().max_depth_m,
                    images: e.images().len(),
                    skipped: e.skipped(),
                    mean: e.mean(),
                })
                .collect(),
        };
        let report = MethodReport {
            name: self.name,
            label: self.label,
            frames: self.frames_added,
            test_py,
            per_image,
            error_vs_depth: self.bins.bins(),
            per_frame: self.frames,
        };
        Ok((report, self.density))
    }
}

#[cfg(test)]
mod tests {
    use uwdepth_core::validity::replace_invalid_with_max;

    use super::*;

    fn truth(values: &[f32]) -> GroundTruth {
        let small = Grid::new(values.len(), 1, values.to_vec()).unwrap();
        let target = replace_invalid_with_max(&small, "test").unwrap();
        GroundTruth::new(target, small, "test").unwrap()
    }

    #[test]
    fn batches_pool_frames_and_drop_last_drops_the_remainder() {
        let t = truth(&[1.0, 2.0, 0.0]);
        let pred = Grid::new(3, 1, vec![1.5, 2.0, 7.0]).unwrap();
        for (pooling, batches, dropped) in
            [(Pooling { batch: 2, drop_last: false }, 2, 0), (Pooling { batch: 2, drop_last: true }, 1, 1)]
        {
            let mut acc = MethodAccumulator::new("m", "M", pooling, true).unwrap();
            for i in 0..3 {
                acc.add_frame(&i.to_string(), &pred, &t).unwrap();
            }
            let (report, _) = acc.finish().unwrap();
            let full = &report.test_py.ranges[0];
            assert_eq!((full.batches, report.test_py.frames_dropped), (batches, dropped));
            // The invalid pixel (target replaced by 2.0) is not evaluated: errors 0.5, 0.
            assert!((full.mean.rmse_lin - 0.125f64.sqrt()).abs() < 1e-12);
            assert_eq!(report.per_frame.len(), 3);
            assert_eq!(report.test_py.target_max_mean_m, 2.0);
        }
    }

    #[test]
    fn prediction_of_the_wrong_size_is_an_error() {
        let t = truth(&[1.0, 2.0]);
        let mut acc = MethodAccumulator::new("m", "M", Pooling::default(), false).unwrap();
        let err = acc.add_frame("x", &Grid::filled(3, 1, 1.0).unwrap(), &t).unwrap_err();
        assert!(err.to_string().contains("x"), "{err}");
    }

    #[test]
    fn a_non_finite_prediction_is_an_error_not_a_score() {
        let t = truth(&[1.0, 2.0, 3.0]);
        let mut acc = MethodAccumulator::new("m", "M", Pooling::default(), false).unwrap();
        let pred = Grid::new(3, 1, vec![1.0, f32::NAN, f32::INFINITY]).unwrap();
        let err = acc.add_frame("0007", &pred, &t).unwrap_err().to_string();
        assert_eq!(err, "0007: 2 predicted pixel(s) are NaN or infinite");
    }
}
