//! The evaluation run of `uwdepth eval` as a library: frames with ground truth in, per method (the model with
//! priors, with the null prior, the prior-only baseline S1) the metrics of both protocols, the uncertainty scores
//! and the error-vs-number-of-priors sweep out. The binary adds argument parsing, panels, plots and the report
//! file.

use std::collections::BTreeMap;

use uwdepth_core::{Grid, RgbImage, SparsePoint};
use uwdepth_data::{FullSample, LoadOptions, Sample, SampleFiles, load_sample_full, sample_seed};
use uwdepth_dense_priors::{PriorMaps, prior_maps, select_priors};
use uwdepth_eval::bins::DensityHistogram;
use uwdepth_eval::report::{MethodReport, SweepPoint};
use uwdepth_eval::{GroundTruth, MethodAccumulator, Pooling, UncertaintyAccumulator, UncertaintyReport};

use crate::error::{PipelineError, Result};
use crate::estimator::{DepthEstimate, DepthEstimator, InputRef};

/// What is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Method {
    /// The model with the seeded prior subset (the paper's UDFNet row).
    Priors,
    /// That prediction fused with the same priors ([`uwdepth_dense_priors::fusion`]; `infer --fuse-priors`).
    PriorsFused,
    /// The model with the all-zero null prior (the RGB-only row).
    Null,
    /// S1, the nearest-prior depth map, as the prediction (the paper's Table II "Prior" row).
    PriorOnly,
}

impl Method {
    /// The key in reports.
    pub fn key(self) -> &'static str {
        match self {
            Self::Priors => "udfnet_priors",
            Self::PriorsFused => "udfnet_priors_fused",
            Self::Null => "udfnet_null_prior",
            Self::PriorOnly => "prior_only",
        }
    }

    /// The label in tables and plots.
    pub fn label(self, max_priors: usize) -> String {
        match self {
            Self::Priors => format!("UDFNet ({max_priors} priors)"),
            Self::PriorsFused => format!("UDFNet fused with its priors ({max_priors} priors)"),
            Self::Null => "UDFNet (null prior)".to_string(),
            Self::PriorOnly => format!("prior only (S1, {max_priors} priors)"),
        }
    }
}

/// A point of the prior-count sweep: the requested count (`None` = every usable prior).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepCount(pub Option<usize>);

impl SweepCount {
    /// `all` or a whole number.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim() {
            "all" => Ok(Self(None)),
            t => t
                .parse()
                .map(|n| Self(Some(n)))
                .map_err(|_| PipelineError::Input(format!("`{t}` is not a count or `all`"))),
        }
    }

    /// As in reports.
    pub fn label(self) -> String {
        self.0.map_or("all".into(), |n| n.to_string())
    }

    fn limit(self) -> usize {
        self.0.unwrap_or(usize::MAX)
    }
}

/// A frame with its ground truth, ready for the network.
#[derive(Clone, Debug)]
pub struct EvalFrame {
    /// Its position in the data set.
    pub index: usize,
    /// The network's inputs.
    pub sample: Sample,
    /// Ground truth at both resolutions.
    pub truth: GroundTruth,
    /// Every usable prior of the CSV, in file order (for the sweep; empty without a prior file).
    pub all_priors: Vec<SparsePoint>,
}

/// Loads frame `index` with its ground truth; an error says why it cannot be evaluated (no depth file, no valid
/// pixel, or, when `needs_priors`, no usable prior).
pub fn load_eval_frame(
    files: &SampleFiles,
    index: usize,
    options: &LoadOptions,
    needs_priors: bool,
) -> Result<EvalFrame> {
    let why = |reason: &str| PipelineError::Input(reason.to_string());
    let Some(depth_path) = &files.depth else { return Err(why("no ground-truth depth file")) };
    let FullSample { sample, depth_m, all_priors } = load_sample_full(files, index, options)?;
    let (Some(target), Some(full)) = (sample.target.clone(), depth_m) else { return Err(why("no ground truth")) };
    let truth = GroundTruth::new(target, full, &depth_path.display().to_string())?;
    if needs_priors {
        let Some(csv) = &files.features else { return Err(why("no prior file")) };
        if sample.prior_maps.is_null() {
            return Err(PipelineError::Input(format!(
                "{}: no usable prior (every row has depth <= 0 or the file is empty)",
                csv.display()
            )));
        }
    }
    Ok(EvalFrame { index, sample, truth, all_priors })
}

/// The predictions of `chunk` fused with the priors each was made from (unchanged where none is usable).
fn fused(predictions: &[DepthEstimate], chunk: &[EvalFrame]) -> Result<Vec<DepthEstimate>> {
    predictions
        .iter()
        .zip(chunk)
        .map(|(p, l)| {
            let mut p = p.clone();
            p.fuse_with_priors(&l.sample.priors, &l.sample.prior_maps)?;
            Ok(p)
        })
        .collect()
}

/// One point of the sweep while it accumulates.
struct SweepAcc {
    count: SweepCount,
    model: MethodAccumulator,
    prior_only: Option<MethodAccumulator>,
    priors_used: usize,
    frames: usize,
}

/// What a finished evaluation gives.
#[derive(Debug)]
pub struct EvalResults {
    /// One report per method, in the order asked for.
    pub methods: Vec<MethodReport>,
    /// The predicted-vs-true density of each method, in the same order.
    pub densities: Vec<DensityHistogram>,
    /// The σ scores of the model's methods.
    pub uncertainty: Vec<UncertaintyReport>,
    /// The prior-count sweep.
    pub sweep: Vec<SweepPoint>,
}

/// An evaluation run: models, accumulators, options.
pub struct Evaluation {
    main: DepthEstimator,
    /// A separate null-prior checkpoint (`None`: the main model takes the null prior too).
    null: Option<DepthEstimator>,
    order: Vec<Method>,
    options: LoadOptions,
    methods: BTreeMap<Method, MethodAccumulator>,
    uncertainty: BTreeMap<Method, UncertaintyAccumulator>,
    sweep: Vec<SweepAcc>,
}

impl Evaluation {
    /// A run of `methods` (in table order) and the sweep `counts` with the main model and optionally a separate
    /// null-prior model; `options` are the estimators' load options (prior subset size and seed).
    pub fn new(
        main: DepthEstimator,
        null: Option<DepthEstimator>,
        methods: &[Method],
        counts: &[SweepCount],
        pooling: Pooling,
    ) -> Result<Self> {
        if methods.is_empty() {
            return Err(PipelineError::Input("no method to evaluate".into()));
        }
        let options = main.options().load;
        let mut accs = BTreeMap::new();
        for &m in methods {
            accs.insert(m, MethodAccumulator::new(m.key(), &m.label(options.max_priors), pooling, true)?);
        }
        let sweep = counts
            .iter()
            .map(|&count| -> Result<SweepAcc> {
                let name = format!("sweep_{}", count.label());
                Ok(SweepAcc {
                    count,
                    model: MethodAccumulator::new(&name, &name, pooling, false)?,
                    prior_only: (count.0 != Some(0))
                        .then(|| MethodAccumulator::new(&name, &name, pooling, false))
                        .transpose()?,
                    priors_used: 0,
                    frames: 0,
                })
            })
            .collect::<Result<_>>()?;
        let uncertainty = methods
            .iter()
            .filter(|&&m| m != Method::PriorOnly)
            .map(|&m| (m, UncertaintyAccumulator::new(m.key())))
            .collect();
        Ok(Self { main, null, order: methods.to_vec(), options, methods: accs, uncertainty, sweep })
    }

    /// Whether frames need priors (any method or sweep point but the null prior uses them).
    pub fn needs_priors(&self) -> bool {
        self.order.iter().any(|&m| m != Method::Null) || !self.sweep.is_empty()
    }

    /// Depth and σ of each (image, prior maps) pair.
    fn predict(&self, null_model: bool, inputs: &[(&RgbImage, &PriorMaps)]) -> Result<Vec<DepthEstimate>> {
        let model = if null_model { self.null.as_ref().unwrap_or(&self.main) } else { &self.main };
        let refs: Vec<InputRef<'_>> = inputs
            .iter()
            // Method::PriorsFused fuses after the fact, so the priors are not needed here.
            .map(|(rgb, prior_maps)| InputRef {
                rgb,
                prior_maps,
                priors: &[],
                camera_size: (rgb.width(), rgb.height()),
            })
            .collect();
        model.estimate_inputs(&refs)
    }

    fn predict_depth(&self, inputs: &[(&RgbImage, &PriorMaps)]) -> Result<Vec<Grid<f32>>> {
        Ok(self.predict(false, inputs)?.into_iter().map(|e| e.depth_m).collect())
    }

    /// Runs every method and sweep point on a chunk of frames (one forward pass per model and prior set); returns
    /// the prediction to draw in panels (with priors if that method runs, else the null prior's, else S1).
    pub fn add_chunk(&mut self, chunk: &[EvalFrame]) -> Result<Vec<Grid<f32>>> {
        let null_maps = prior_maps(&[], &self.options.prior)?;
        let with_priors: Vec<_> = chunk.iter().map(|l| (&l.sample.rgb, &l.sample.prior_maps)).collect();
        let with_null: Vec<_> = chunk.iter().map(|l| (&l.sample.rgb, &null_maps)).collect();
        let need_priors_pred =
            self.order.iter().any(|m| matches!(m, Method::Priors | Method::PriorsFused)) || !self.sweep.is_empty();
        let need_null_pred = self.order.contains(&Method::Null) || self.sweep.iter().any(|s| s.count.0 == Some(0));
        let pred_priors = if need_priors_pred { Some(self.predict(false, &with_priors)?) } else { None };
        let pred_null = if need_null_pred { Some(self.predict(true, &with_null)?) } else { None };
        let pred_fused = match (&pred_priors, self.order.contains(&Method::PriorsFused)) {
            (Some(p), true) => Some(fused(p, chunk)?),
            _ => None,
        };

        for (&m, acc) in self.methods.iter_mut() {
            for (k, l) in chunk.iter().enumerate() {
                let pred = match m {
                    Method::Priors => pred_priors.as_ref().map(|p| &p[k]),
                    Method::PriorsFused => pred_fused.as_ref().map(|p| &p[k]),
                    Method::Null => pred_null.as_ref().map(|p| &p[k]),
                    Method::PriorOnly => None,
                };
                let depth_m = pred.map_or(&l.sample.prior_maps.s1_depth_m, |p| &p.depth_m);
                acc.add_frame(&l.sample.stem, depth_m, &l.truth)?;
                if let (Some(u), Some(p)) = (self.uncertainty.get_mut(&m), pred) {
                    let sigma_m = p.sigma_m.as_ref().ok_or_else(|| PipelineError::Input("no σ computed".into()))?;
                    u.add_frame(&l.sample.stem, &p.depth_m, sigma_m, &l.truth)?;
                }
            }
        }
        self.add_sweep(chunk, pred_priors.as_deref(), pred_null.as_deref(), &null_maps)?;
        Ok(pred_priors
            .or(pred_null)
            .map(|p| p.into_iter().map(|e| e.depth_m).collect())
            .unwrap_or_else(|| chunk.iter().map(|l| l.sample.prior_maps.s1_depth_m.clone()).collect()))
    }

    fn add_sweep(
        &mut self,
        chunk: &[EvalFrame],
        pred_priors: Option<&[DepthEstimate]>,
        pred_null: Option<&[DepthEstimate]>,
        null_maps: &PriorMaps,
    ) -> Result<()> {
        let options = self.options;
        let mut sweep = std::mem::take(&mut self.sweep);
        let result = (|| -> Result<()> {
            for s in sweep.iter_mut() {
                // The maps of this count; `None` where the frame's main prediction already used exactly this subset.
                let mut maps: Vec<Option<PriorMaps>> = Vec::new();
                for l in chunk {
                    let available = l.all_priors.len();
                    let same_as_main = s.count.0 == Some(options.max_priors)
                        || (s.count.limit() >= available && options.max_priors >= available);
                    maps.push(if same_as_main || s.count.0 == Some(0) {
                        None
                    } else {
                        let seed = sample_seed(options.seed, l.index);
                        Some(prior_maps(&select_priors(&l.all_priors, s.count.limit(), seed), &options.prior)?)
                    });
                }
                let todo: Vec<usize> = (0..chunk.len()).filter(|&k| maps[k].is_some()).collect();
                let inputs: Vec<_> =
                    todo.iter().filter_map(|&k| maps[k].as_ref().map(|m| (&chunk[k].sample.rgb, m))).collect();
                let fresh = if inputs.is_empty() { Vec::new() } else { self.predict_depth(&inputs)? };
                let missing = || PipelineError::Input("a prediction of the sweep is missing".into());
                for (k, l) in chunk.iter().enumerate() {
                    let (pred, s1, used) = if s.count.0 == Some(0) {
                        // 0 priors is the null prior through the model evaluated with priors.
                        let pred = if self.null.is_none() {
                            pred_null.map(|p| p[k].depth_m.clone()).ok_or_else(missing)?
                        } else {
                            self.predict_depth(&[(&l.sample.rgb, null_maps)])?.remove(0)
                        };
                        (pred, None, 0)
                    } else if let Some(m) = &maps[k] {
                        let pos = todo.iter().position(|&t| t == k).ok_or_else(missing)?;
                        (fresh[pos].clone(), Some(&m.s1_depth_m), m.used_points)
                    } else {
                        let p = pred_priors.map(|p| p[k].depth_m.clone()).ok_or_else(missing)?;
                        (p, Some(&l.sample.prior_maps.s1_depth_m), l.sample.prior_maps.used_points)
                    };
                    s.model.add_frame(&l.sample.stem, &pred, &l.truth)?;
                    if let (Some(acc), Some(s1)) = (s.prior_only.as_mut(), s1) {
                        acc.add_frame(&l.sample.stem, s1, &l.truth)?;
                    }
                    s.priors_used += used;
                    s.frames += 1;
                }
            }
            Ok(())
        })();
        self.sweep = sweep;
        result
    }

    /// The reports.
    pub fn finish(mut self) -> Result<EvalResults> {
        let (mut methods, mut densities) = (Vec::new(), Vec::new());
        for m in &self.order {
            let acc = self.methods.remove(m).ok_or_else(|| PipelineError::Input("method accumulator".into()))?;
            let (report, density) = acc.finish()?;
            methods.push(report);
            densities.push(density);
        }
        let uncertainty = self.uncertainty.into_values().map(UncertaintyAccumulator::finish).collect();
        let mut sweep = Vec::new();
        for s in self.sweep {
            let (model, _) = s.model.finish()?;
            let prior_only = s.prior_only.map(|p| p.finish()).transpose()?.map(|(r, _)| r.sweep_metrics());
            sweep.push(SweepPoint {
                requested: s.count.label(),
                mean_priors_used: s.priors_used as f64 / s.frames.max(1) as f64,
                model: model.sweep_metrics(),
                prior_only,
            });
        }
        Ok(EvalResults { methods, densities, uncertainty, sweep })
    }
}
