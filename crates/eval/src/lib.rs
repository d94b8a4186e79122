//! # uwdepth-eval
//!
//! Evaluation of depth predictions over a data set, framework-free: the binary runs the network and hands each
//! frame's prediction (metres, 240x320) with its [`GroundTruth`] to a [`MethodAccumulator`] per method (the model
//! with priors, the model with the null prior, the prior-only baseline S1, the points of a prior-count sweep).
//!
//! * [`method`]: both protocols of `uwdepth-metrics` at once — the paper's `test.py` protocol (pixels pooled per
//!   batch at 240x320, mean and median over batches) and the per-image protocol (prediction upsampled
//!   bilinearly to the ground truth's resolution, windows 10 / 5 / 2 m) — plus per-frame values.
//! * [`bins`]: error per 0.5 m of ground-truth depth and the predicted-vs-true density histogram.
//! * [`report`]: the JSON report (`docs/eval-json.md`) and the Markdown tables.
//! * [`panel`]: figure panels like the paper's Fig. 4/5 (RGB / GT / S1 / S2 / prediction / |error|).
//! * [`plots`]: PNG plots drawn with plotters (error vs depth, error vs number of priors, predicted vs true,
//!   sparsification curves).
//! * [`uncertainty`]: how well a per-pixel σ ranks the errors (Spearman ρ, sparsification curves, AUSE).
//!
//! Text in images uses the bundled DejaVu Sans, so nothing depends on system fonts.

pub mod bins;
mod canvas;
mod font;
pub mod method;
pub mod panel;
pub mod plots;
pub mod report;
mod truth;
pub mod uncertainty;

pub use method::{MethodAccumulator, Pooling};
pub use truth::GroundTruth;
pub use uncertainty::{UncertaintyAccumulator, UncertaintyReport};

/// An evaluation error.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A prediction has NaN or infinite pixels (non-finite weights or inputs); scoring it would hide them.
    #[error("{stem}: {count} predicted pixel(s) are NaN or infinite")]
    NonFinitePrediction {
        /// The frame.
        stem: String,
        /// How many pixels.
        count: usize,
    },
    /// A prediction does not have the target's size.
    #[error("{stem}: prediction is {}x{}, the target {}x{}", found.0, found.1, expected.0, expected.1)]
    PredictionSize {
        /// The frame.
        stem: String,
        /// `(width, height)` of the prediction.
        found: (usize, usize),
        /// `(width, height)` of the target.
        expected: (usize, usize),
    },
    /// Ground truth without a single valid pixel.
    #[error("{origin}: ground truth has no valid pixel (all 0, negative or NaN)")]
    NoValidDepth {
        /// The depth file.
        origin: String,
    },
    /// An option out of range.
    #[error("{option}: {reason}")]
    BadOption {
        /// The option.
        option: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Drawing a plot or panel failed.
    #[error("drawing {what}: {reason}")]
    Plot {
        /// Which figure.
        what: &'static str,
        /// plotters' message.
        reason: String,
    },
    /// Metric inputs were inconsistent.
    #[error(transparent)]
    Metrics(#[from] uwdepth_metrics::MetricsError),
    /// Image or file error.
    #[error(transparent)]
    Core(#[from] uwdepth_core::CoreError),
}
