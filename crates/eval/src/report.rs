//! The evaluation report: what `uwdepth eval` writes as JSON (schema in `docs/eval-json.md`) and prints as
//! Markdown. Undefined values (NaN: an empty range, a negative SILog radicand) are written as JSON `null`.

use std::fmt::Write as _;

use serde::Serialize;
pub use uwdepth_metrics::per_image::ImageMetrics;
pub use uwdepth_metrics::pooled::PooledMetrics;

use crate::bins::DepthBin;

/// The `schema` value of the JSON report; bumped on incompatible changes.
pub const SCHEMA: &str = "uwdepth-eval/1";

/// The whole report.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// [`SCHEMA`].
    pub schema: &'static str,
    /// The uwdepth version that wrote it.
    pub uwdepth_version: String,
    /// What was run.
    pub config: RunConfig,
    /// Which frames were evaluated and which were not.
    pub frames: FrameCounts,
    /// One entry per method, in the order of `config.methods`.
    pub methods: Vec<MethodReport>,
    /// Error against the number of priors (empty when not run).
    pub prior_sweep: Vec<SweepPoint>,
    /// How well the model's σ ranks its errors, per model method (see [`crate::uncertainty`]).
    pub uncertainty: Vec<crate::UncertaintyReport>,
    /// Files written beside the report, relative to it.
    pub outputs: Vec<String>,
}

/// A weights file and its SHA-256.
#[derive(Clone, Debug, Serialize)]
pub struct WeightsId {
    /// The path as given.
    pub path: String,
    /// Lower-case hex SHA-256 of the file's bytes.
    pub sha256: String,
}

/// The configuration of a run.
#[derive(Clone, Debug, Serialize)]
pub struct RunConfig {
    /// The model evaluated with priors (and, unless `null_weights` is set, with the null prior).
    pub weights: WeightsId,
    /// A separate checkpoint for the null-prior row (the authors' RGB-only model).
    pub null_weights: Option<WeightsId>,
    /// The data set as given (index CSV or FLSea root and split).
    pub dataset: String,
    /// Priors per frame (seeded subset).
    pub max_priors: usize,
    /// Seed of the prior subsets.
    pub seed: u64,
    /// Method names, in report order.
    pub methods: Vec<String>,
    /// Prior counts of the sweep (`all` = every usable prior).
    pub prior_counts: Vec<String>,
}

/// Frames listed, evaluated and skipped.
#[derive(Clone, Debug, Serialize)]
pub struct FrameCounts {
    /// Frames in the data set.
    pub listed: usize,
    /// Frames every method was evaluated on.
    pub evaluated: usize,
    /// Frames left out, with the reason.
    pub skipped: Vec<SkippedFrame>,
}

/// A frame that was not evaluated.
#[derive(Clone, Debug, Serialize)]
pub struct SkippedFrame {
    /// Position in the data set.
    pub index: usize,
    /// RGB file stem.
    pub stem: String,
    /// Why.
    pub reason: String,
}

/// One method's results.
#[derive(Clone, Debug, Serialize)]
pub struct MethodReport {
    /// Key, e.g. `udfnet_priors`, `udfnet_null_prior`, `prior_only`.
    pub name: String,
    /// Human-readable label.
    pub label: String,
    /// Frames evaluated.
    pub frames: usize,
    /// The paper's protocol (`test.py`).
    pub test_py: TestPyReport,
    /// The per-image protocol at ground-truth resolution.
    pub per_image: PerImageReport,
    /// RMSE and AbsRel per 0.5 m ground-truth bin, pixels pooled over all frames at 240x320.
    pub error_vs_depth: Vec<DepthBin>,
    /// Per-frame values of both protocols (empty for sweep entries).
    pub per_frame: Vec<FrameReport>,
}

/// The `test.py` protocol: valid pixels of each batch pooled at 240x320; mean and median over batches.
#[derive(Clone, Debug, Serialize)]
pub struct TestPyReport {
    /// Frames per batch.
    pub pool_batch: usize,
    /// Whether an incomplete last batch was dropped.
    pub drop_last: bool,
    /// Frames not evaluated because of `drop_last`.
    pub frames_dropped: usize,
    /// Full range, `< 5 m`, `< 1 m` (on the target, strict).
    pub ranges: Vec<RangeReport>,
    /// Mean over batches of the batch's `target.max()` (test.py's `max_depth` line), metres.
    pub target_max_mean_m: f64,
    /// Median of the same.
    pub target_max_median_m: f64,
}

/// One range of the `test.py` protocol.
#[derive(Clone, Debug, Serialize)]
pub struct RangeReport {
    /// `null` = all valid pixels, else `target < max_depth_m`.
    pub max_depth_m: Option<f64>,
    /// Batches with pixels in the range (others are skipped, as test.py does).
    pub batches: usize,
    /// `np.nanmean` over batches.
    pub mean: Summary,
    /// `np.nanmedian` over batches.
    pub median: Summary,
    /// The per-batch values.
    pub per_batch: Vec<PooledMetrics>,
}

/// Mean or median over batches of every `test.py` metric.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// RMSE, metres.
    pub rmse_lin: f64,
    /// RMSE of `ln`.
    pub rmse_log: f64,
    /// Scale-invariant RMSE of `ln` (population std of the log error).
    pub rmse_silog: f64,
    /// Mean absolute relative error.
    pub mare: f64,
    /// Mean absolute error, metres.
    pub mae: f64,
}

impl Summary {
    /// `reduce` (nan-mean or nan-median) of each metric over `batches`.
    pub fn of(batches: &[PooledMetrics], reduce: fn(&[f64]) -> f64) -> Self {
        let r = |f: fn(&PooledMetrics) -> f64| reduce(&batches.iter().map(f).collect::<Vec<_>>());
        Self {
            rmse_lin: r(|m| m.rmse_lin),
            rmse_log: r(|m| m.rmse_log),
            rmse_silog: r(|m| m.rmse_silog),
            mare: r(|m| m.mare),
            mae: r(|m| m.mae),
        }
    }
}

/// The per-image protocol over a data set.
#[derive(Clone, Debug, Serialize)]
pub struct PerImageReport {
    /// GT ≤ 10, 5, 2 m.
    pub windows: Vec<WindowReport>,
}

/// One ground-truth window of the per-image protocol.
#[derive(Clone, Debug, Serialize)]
pub struct WindowReport {
    /// Exclusive lower bound on the ground truth and lower clamp of the prediction, metres.
    pub min_depth_m: f64,
    /// Inclusive upper bound on the ground truth, metres.
    pub max_depth_m: f64,
    /// Images with pixels in the window.
    pub images: usize,
    /// Images without.
    pub skipped: usize,
    /// Mean over images (`null` when none).
    pub mean: Option<ImageMetrics>,
}

/// Per-frame values.
#[derive(Clone, Debug, Serialize)]
pub struct FrameReport {
    /// RGB file stem.
    pub stem: String,
    /// `test.py` metrics of this frame alone, per range (`null` metrics: no pixel in the range).
    pub test_py: Vec<RangeValue>,
    /// Per-image protocol, per window.
    pub per_image: Vec<WindowValue>,
}

/// A frame's `test.py` metrics in one range.
#[derive(Clone, Debug, Serialize)]
pub struct RangeValue {
    /// `null` = all valid pixels.
    pub max_depth_m: Option<f64>,
    /// The metrics.
    pub metrics: Option<PooledMetrics>,
}

/// A frame's per-image metrics in one window.
#[derive(Clone, Debug, Serialize)]
pub struct WindowValue {
    /// Upper bound of the window, metres.
    pub max_depth_m: f64,
    /// The metrics.
    pub metrics: Option<ImageMetrics>,
}

/// One point of the error-vs-number-of-priors sweep.
#[derive(Clone, Debug, Serialize)]
pub struct SweepPoint {
    /// The count asked for (`0`, `10`, ..., `all`).
    pub requested: String,
    /// Mean number of priors the frames actually had (a frame with fewer usable priors gives all it has).
    pub mean_priors_used: f64,
    /// The model with these priors (0: the null prior).
    pub model: SweepMetrics,
    /// S1 of these priors as the prediction (`null` for 0 priors).
    pub prior_only: Option<SweepMetrics>,
}

/// The headline numbers of one method at one sweep point.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SweepMetrics {
    /// `test.py` protocol, full range, mean over batches.
    pub test_py_full: Summary,
    /// Per-image protocol, GT ≤ 10 m, mean over images.
    pub per_image_10m: Option<ImageMetrics>,
}

impl MethodReport {
    /// The sweep's headline numbers of this report.
    pub fn sweep_metrics(&self) -> SweepMetrics {
        SweepMetrics {
            test_py_full: self.test_py.ranges.first().map_or(NAN_SUMMARY, |r| r.mean),
            per_image_10m: self.per_image.windows.first().and_then(|w| w.mean),
        }
    }
}

const NAN_SUMMARY: Summary =
    Summary { rmse_lin: f64::NAN, rmse_log: f64::NAN, rmse_silog: f64::NAN, mare: f64::NAN, mae: f64::NAN };

fn range_name(max_depth_m: Option<f64>) -> String {
    max_depth_m.map_or("full".to_string(), |m| format!("< {m} m"))
}

fn num(v: f64) -> String {
    if v.is_finite() { format!("{v:.4}") } else { "–".to_string() }
}

impl EvalReport {
    /// The tables printed by `uwdepth eval`.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let f = &self.frames;
        let _ = writeln!(s, "{} of {} frame(s) evaluated, {} skipped.\n", f.evaluated, f.listed, f.skipped.len());
        if let Some(first) = self.methods.first() {
            let t = &first.test_py;
            let _ = writeln!(
                s,
                "Paper protocol (test.py): valid pixels pooled per batch of {} at 240x320{}; mean over {} batch(es) \
                 [median].\n",
                t.pool_batch,
                if t.drop_last { ", incomplete last batch dropped" } else { "" },
                t.ranges.first().map_or(0, |r| r.batches)
            );
        }
        let _ = writeln!(s, "| method | range | RMSE lin [m] | RMSE log | RMSE SILog | MARE |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for m in &self.methods {
            for r in &m.test_py.ranges {
                let cell = |a: f64, b: f64| format!("{} [{}]", num(a), num(b));
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {} |",
                    m.label,
                    range_name(r.max_depth_m),
                    cell(r.mean.rmse_lin, r.median.rmse_lin),
                    cell(r.mean.rmse_log, r.median.rmse_log),
                    cell(r.mean.rmse_silog, r.median.rmse_silog),
                    cell(r.mean.mare, r.median.mare),
                );
            }
        }
        let _ = writeln!(
            s,
            "\nPer-image protocol: prediction upsampled bilinearly to the ground-truth resolution, GT in (0.01 m, max], \
             mean over images.\n"
        );
        let _ = writeln!(
            s,
            "| method | GT ≤ | MAE [m] | RMSE [m] | AbsRel | SILog | δ<1.25 | δ<1.25² | δ<1.25³ | images |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
        for m in &self.methods {
            for w in &m.per_image.windows {
                let row = w.mean.map_or_else(
                    || "– | – | – | – | – | – | –".to_string(),
                    |v| [v.mae, v.rmse, v.abs_rel, v.silog, v.delta[0], v.delta[1], v.delta[2]].map(num).join(" | "),
                );
                let _ = writeln!(s, "| {} | {} m | {row} | {} |", m.label, w.max_depth_m, w.images);
            }
        }
        if !self.prior_sweep.is_empty() {
            let _ = writeln!(s, "\nError against the number of priors (per-image protocol, GT ≤ 10 m).\n");
            let _ = writeln!(
                s,
                "| priors | mean used | model RMSE [m] | model AbsRel | prior-only RMSE [m] | prior-only AbsRel |"
            );
            let _ = writeln!(s, "|---|---|---|---|---|---|");
            for p in &self.prior_sweep {
                let pair = |m: Option<&SweepMetrics>| {
                    m.and_then(|m| m.per_image_10m)
                        .map_or("– | –".to_string(), |v| format!("{} | {}", num(v.rmse), num(v.abs_rel)))
                };
                let _ = writeln!(
                    s,
                    "| {} | {:.1} | {} | {} |",
                    p.requested,
                    p.mean_priors_used,
                    pair(Some(&p.model)),
                    pair(p.prior_only.as_ref())
                );
            }
        }
        if !self.uncertainty.is_empty() {
            let _ = writeln!(
                s,
                "\nUncertainty σ (spread of the depth-bin probabilities) against |error|: valid GT in (0.01 m, 10 m] \
                 at 240x320, mean over frames; AUSE 0 = σ orders the errors as well as the errors themselves.\n"
            );
            let _ = writeln!(s, "| method | frames | Spearman ρ(σ, abs. error) | AUSE RMSE [m] | AUSE AbsRel |");
            let _ = writeln!(s, "|---|---|---|---|---|");
            for u in &self.uncertainty {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} |",
                    u.name,
                    u.frames,
                    num(u.spearman_abs_error),
                    num(u.ause_rmse_m),
                    num(u.ause_abs_rel)
                );
            }
        }
        if !f.skipped.is_empty() {
            let _ = writeln!(s, "\nSkipped frames:\n");
            for k in &f.skipped {
                let _ = writeln!(s, "- {} (#{}): {}", k.stem, k.index, k.reason);
            }
        }
        s
    }
}
