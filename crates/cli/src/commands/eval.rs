//! `uwdepth eval`: a checkpoint on a data set with ground truth, by the paper's protocol (test.py) and the
//! per-image protocol, beside the null prior and the prior-only baseline; figure panels, plots, a JSON report.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use sha2::{Digest, Sha256};
use uwdepth_core::io::atomic::write_bytes_atomic;
use uwdepth_core::io::rgb::write_rgb_png;
use uwdepth_core::{Grid, RgbImage, SparsePoint};
use uwdepth_data::{DatasetIndex, FullSample, LoadOptions, Sample, SampleFiles, load_sample_full, sample_seed};
use uwdepth_dense_priors::{DEFAULT_MAX_PRIORS, PriorMaps, prior_maps, select_priors};
use uwdepth_eval::method::TEST_PY_BATCH;
use uwdepth_eval::panel::{PanelFrame, render_panel};
use uwdepth_eval::report::{EvalReport, FrameCounts, RunConfig, SCHEMA, SkippedFrame, SweepPoint, WeightsId};
use uwdepth_eval::{GroundTruth, MethodAccumulator, Pooling, UncertaintyAccumulator, plots};
use uwdepth_pipeline::{DepthEstimate, DepthEstimator, EstimatorOptions, InputRef};

use crate::compute::{ComputeArgs, load_model};
use crate::input::DatasetArgs;
use crate::progress;

/// What is evaluated.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Method {
    /// The model with the seeded prior subset (the paper's UDFNet row).
    Priors,
    /// The model with the all-zero null prior (the RGB-only row; see --null-weights).
    Null,
    /// S1, the nearest-prior depth map, as the prediction (the paper's Table II "Prior" row).
    PriorOnly,
}

impl Method {
    fn key(self) -> &'static str {
        match self {
            Self::Priors => "udfnet_priors",
            Self::Null => "udfnet_null_prior",
            Self::PriorOnly => "prior_only",
        }
    }
}

/// Arguments of `uwdepth eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// UDFNet weights: the authors' `.pth` or a `.safetensors` export.
    #[arg(long, value_name = "FILE")]
    weights: PathBuf,
    #[command(flatten)]
    data: DatasetArgs,
    /// Weights of the null-prior row (the authors' RGB-only checkpoint); default: --weights.
    #[arg(long, value_name = "FILE")]
    null_weights: Option<PathBuf>,
    /// Methods, comma-separated, in table order.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Method::Priors, Method::Null, Method::PriorOnly])]
    methods: Vec<Method>,
    /// Priors per frame (seeded subset of the CSV; fewer are all used).
    #[arg(long, default_value_t = DEFAULT_MAX_PRIORS, value_parser = crate::counts::parse_count)]
    max_priors: usize,
    /// Seed of the prior subsets (results are deterministic for a given seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames pooled per batch in the test.py protocol.
    #[arg(long, default_value_t = TEST_PY_BATCH)]
    pool_batch: usize,
    /// Drop an incomplete last batch, as test.py's DataLoader(drop_last=True); with the default --pool-batch 8
    /// this reproduces test.py exactly (on the 12 example frames: frames 0-7 only).
    #[arg(long)]
    drop_last: bool,
    /// Prior counts of the error-vs-priors sweep, comma-separated (`all` = every usable prior; `none` = no sweep).
    #[arg(long, value_delimiter = ',', default_value = "0,10,25,50,100,200,all")]
    prior_counts: Vec<String>,
    /// Frames (stems or positions in the data set) drawn in the figure panels; default: the first four evaluated.
    #[arg(long, value_delimiter = ',')]
    panel_frames: Vec<String>,
    /// Frames per panel image.
    #[arg(long, default_value_t = 4)]
    panel_columns: usize,
    /// Write no figure panels.
    #[arg(long)]
    no_panels: bool,
    /// Write no plots.
    #[arg(long)]
    no_plots: bool,
    /// Output folder: eval.json, panels/, plots/.
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
    /// Images per forward pass.
    #[arg(long, default_value_t = 1, value_parser = crate::counts::parse_count)]
    batch_size: usize,
    #[command(flatten)]
    compute: ComputeArgs,
}

/// A sweep point: the requested count (`None` = all).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Count(Option<usize>);

impl Count {
    fn parse(s: &str) -> Result<Self> {
        match s.trim() {
            "all" => Ok(Self(None)),
            t => t
                .parse()
                .map(|n| Self(Some(n)))
                .with_context(|| format!("--prior-counts: `{t}` is not a count or `all`")),
        }
    }
    fn label(self) -> String {
        self.0.map_or("all".into(), |n| n.to_string())
    }
    fn limit(self) -> usize {
        self.0.unwrap_or(usize::MAX)
    }
}

/// A frame ready for the network.
struct Loaded {
    index: usize,
    sample: Sample,
    truth: GroundTruth,
    /// Every usable prior of the CSV, in file order (for the sweep; empty without a prior file).
    all_priors: Vec<SparsePoint>,
}

/// What a panel column needs.
struct PanelData {
    stem: String,
    rgb: RgbImage,
    truth: GroundTruth,
    maps: PriorMaps,
    pred_m: Grid<f32>,
}

/// One point of the sweep while it accumulates.
struct SweepAcc {
    count: Count,
    model: MethodAccumulator,
    prior_only: Option<MethodAccumulator>,
    priors_used: usize,
    frames: usize,
}

/// The models of a run.
struct Models {
    main: DepthEstimator,
    /// A separate null-prior checkpoint (`None`: the main model takes the null prior too).
    null: Option<DepthEstimator>,
}

impl Models {
    /// Depth and σ of each (image, prior maps) pair; the camera size is not used by the evaluation.
    fn predict(&self, null_model: bool, inputs: &[(&RgbImage, &PriorMaps)]) -> Result<Vec<DepthEstimate>> {
        let model = if null_model { self.null.as_ref().unwrap_or(&self.main) } else { &self.main };
        let refs: Vec<InputRef<'_>> = inputs
            .iter()
            .map(|(rgb, prior_maps)| InputRef { rgb, prior_maps, camera_size: (rgb.width(), rgb.height()) })
            .collect();
        Ok(model.estimate_inputs(&refs)?)
    }

    /// Depth only (the sweep).
    fn predict_depth(&self, inputs: &[(&RgbImage, &PriorMaps)]) -> Result<Vec<Grid<f32>>> {
        Ok(self.predict(false, inputs)?.into_iter().map(|e| e.depth_m).collect())
    }
}

pub fn run(args: &Args) -> Result<()> {
    if args.batch_size == 0 || args.panel_columns == 0 {
        bail!("--batch-size and --panel-columns must be at least 1");
    }
    if args.methods.is_empty() {
        bail!("--methods: give at least one of priors, null, prior-only");
    }
    let counts: Vec<Count> = if args.prior_counts.iter().any(|c| c.trim() == "none") {
        Vec::new()
    } else {
        args.prior_counts.iter().map(|c| Count::parse(c)).collect::<Result<_>>()?
    };
    let index = args.data.load_unchecked()?;
    check_panel_frames(&args.panel_frames, &index)?;
    let device = args.compute.device()?;
    let options = LoadOptions { max_priors: args.max_priors, seed: args.seed, ..LoadOptions::default() };
    let estimator = |path: &Path| -> Result<DepthEstimator> {
        let model = load_model(path, &device, false)?;
        Ok(DepthEstimator::new(model, device.clone(), EstimatorOptions { load: options, uncertainty: true }))
    };
    let main = estimator(&args.weights)?;
    let null = args.null_weights.as_deref().map(estimator).transpose()?;
    let models = Models { main, null };
    let config = RunConfig {
        weights: weights_id(&args.weights)?,
        null_weights: args.null_weights.as_deref().map(weights_id).transpose()?,
        dataset: args.data.describe(),
        max_priors: args.max_priors,
        seed: args.seed,
        methods: args.methods.iter().map(|m| m.key().to_string()).collect(),
        prior_counts: counts.iter().map(|c| c.label()).collect(),
    };
    let pooling = Pooling { batch: args.pool_batch, drop_last: args.drop_last };
    let mut methods: BTreeMap<Method, MethodAccumulator> = BTreeMap::new();
    for &m in &args.methods {
        let label = match m {
            Method::Priors => format!("UDFNet ({} priors)", args.max_priors),
            Method::Null => "UDFNet (null prior)".to_string(),
            Method::PriorOnly => format!("prior only (S1, {} priors)", args.max_priors),
        };
        methods.insert(m, MethodAccumulator::new(m.key(), &label, pooling, true)?);
    }
    let mut sweep: Vec<SweepAcc> = counts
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

    let mut uncertainty: BTreeMap<Method, UncertaintyAccumulator> = args
        .methods
        .iter()
        .filter(|&&m| m != Method::PriorOnly)
        .map(|&m| (m, UncertaintyAccumulator::new(m.key())))
        .collect();
    let needs_priors = args.methods.iter().any(|&m| m != Method::Null) || !sweep.is_empty();
    let mut panel_data: Vec<PanelData> = Vec::new();
    let mut skipped: Vec<SkippedFrame> = Vec::new();
    let mut evaluated = 0usize;
    let bar = progress::bar(index.samples.len(), "eval");
    for (chunk_i, files) in index.samples.chunks(args.batch_size).enumerate() {
        let mut chunk = Vec::new();
        for (j, f) in files.iter().enumerate() {
            let i = chunk_i * args.batch_size + j;
            match load_frame(f, i, &options, needs_priors) {
                Ok(l) => chunk.push(l),
                Err(e) => {
                    let reason = progress::error_text(e.as_ref());
                    progress::warn(&bar, &format!("{}: skipped: {reason}", f.stem()));
                    skipped.push(SkippedFrame { index: i, stem: f.stem(), reason });
                    bar.inc(1);
                }
            }
        }
        if chunk.is_empty() {
            continue;
        }
        let mut accs = Accumulators { methods: &mut methods, uncertainty: &mut uncertainty, sweep: &mut sweep };
        let preds = evaluate_chunk(&models, &chunk, &args.methods, &options, &mut accs)?;
        for (k, l) in chunk.into_iter().enumerate() {
            if wants_panel(args, &l, evaluated) {
                let pred_m = preds.get(k).cloned().context("missing prediction")?;
                panel_data.push(PanelData {
                    stem: l.sample.stem.clone(),
                    rgb: l.sample.rgb,
                    truth: l.truth,
                    maps: l.sample.prior_maps,
                    pred_m,
                });
            }
            progress::info(&bar, &format!("{}: {} priors", l.sample.stem, l.sample.priors.len()));
            evaluated += 1;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    if evaluated == 0 {
        bail!("no frame could be evaluated ({} skipped)", skipped.len());
    }

    let mut reports = Vec::new();
    let mut densities = Vec::new();
    for &m in &args.methods {
        let acc = methods.remove(&m).context("method accumulator")?;
        let (report, density) = acc.finish()?;
        reports.push(report);
        densities.push(density);
    }
    let uncertainty: Vec<_> = uncertainty.into_values().map(UncertaintyAccumulator::finish).collect();
    let mut prior_sweep = Vec::new();
    for s in sweep {
        let (model, _) = s.model.finish()?;
        let prior_only = s.prior_only.map(|p| p.finish()).transpose()?.map(|(r, _)| r.sweep_metrics());
        prior_sweep.push(SweepPoint {
            requested: s.count.label(),
            mean_priors_used: s.priors_used as f64 / s.frames.max(1) as f64,
            model: model.sweep_metrics(),
            prior_only,
        });
    }

    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut outputs = Vec::new();
    if !args.no_panels && !panel_data.is_empty() {
        std::fs::create_dir_all(args.out.join("panels"))?;
        for (p, group) in panel_data.chunks(args.panel_columns).enumerate() {
            let frames: Vec<PanelFrame> = group
                .iter()
                .map(|d| PanelFrame {
                    stem: &d.stem,
                    rgb: &d.rgb,
                    truth: &d.truth,
                    s1_depth_m: &d.maps.s1_depth_m,
                    s2_proximity: &d.maps.s2_proximity,
                    pred_m: &d.pred_m,
                })
                .collect();
            let name = format!("panels/panel_{p:03}.png");
            write_rgb_png(&args.out.join(&name), &render_panel(&frames)?)?;
            outputs.push(name);
        }
    }
    if !args.no_plots {
        std::fs::create_dir_all(args.out.join("plots"))?;
        plots::error_vs_depth(&reports, &args.out.join("plots/error_vs_depth.png"))?;
        outputs.push("plots/error_vs_depth.png".into());
        let labelled: Vec<(&str, &_)> = reports.iter().map(|r| r.label.as_str()).zip(&densities).collect();
        plots::predicted_vs_true(&labelled, &args.out.join("plots/predicted_vs_true.png"))?;
        outputs.push("plots/predicted_vs_true.png".into());
        if !prior_sweep.is_empty() {
            plots::error_vs_priors(&prior_sweep, &args.out.join("plots/error_vs_priors.png"))?;
            outputs.push("plots/error_vs_priors.png".into());
        }
        if uncertainty.iter().any(|u| u.frames > 0) {
            plots::sparsification(&uncertainty, &args.out.join("plots/sparsification.png"))?;
            outputs.push("plots/sparsification.png".into());
        }
    }
    let report = EvalReport {
        schema: SCHEMA,
        uwdepth_version: env!("CARGO_PKG_VERSION").to_string(),
        config,
        frames: FrameCounts { listed: index.samples.len(), evaluated, skipped },
        methods: reports,
        prior_sweep,
        uncertainty,
        outputs,
    };
    let json_path = args.out.join("eval.json");
    let json = serde_json::to_vec_pretty(&report).context("serialising the report")?;
    write_bytes_atomic(&json_path, &json)?;
    print!("{}", report.markdown());
    println!("\nreport: {}", json_path.display());
    Ok(())
}

/// The path and SHA-256 of a weights file.
fn weights_id(path: &Path) -> Result<WeightsId> {
    let mut file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buf).with_context(|| format!("reading {}", path.display()))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    let sha256 = hasher.finalize().iter().map(|b| format!("{b:02x}")).collect();
    Ok(WeightsId { path: path.display().to_string(), sha256 })
}

/// Loads a frame with its ground truth at both resolutions; an error says why the frame cannot be evaluated.
fn load_frame(files: &SampleFiles, index: usize, options: &LoadOptions, needs_priors: bool) -> Result<Loaded> {
    let Some(depth_path) = &files.depth else { bail!("no ground-truth depth file") };
    let FullSample { sample, depth_m, all_priors } = load_sample_full(files, index, options)?;
    let (Some(target), Some(full)) = (sample.target.clone(), depth_m) else { bail!("no ground truth") };
    let truth = GroundTruth::new(target, full, &depth_path.display().to_string())?;
    if needs_priors {
        let Some(csv) = &files.features else { bail!("no prior file") };
        if sample.prior_maps.is_null() {
            bail!("{}: no usable prior (every row has depth <= 0 or the file is empty)", csv.display());
        }
    }
    Ok(Loaded { index, sample, truth, all_priors })
}

/// Every `--panel-frames` entry must name a frame of the data set by stem or position (one that did not used to
/// leave the panels empty without a word).
fn check_panel_frames(wanted: &[String], index: &DatasetIndex) -> Result<()> {
    let stems: std::collections::HashSet<String> = index.samples.iter().map(|f| f.stem()).collect();
    let unknown: Vec<&str> = wanted
        .iter()
        .filter(|p| !stems.contains(*p) && !p.parse::<usize>().is_ok_and(|i| i < index.samples.len()))
        .map(String::as_str)
        .collect();
    if !unknown.is_empty() {
        bail!(
            "--panel-frames: {} name(s) no frame of {} (give file stems or positions 0 to {}): {}",
            unknown.len(),
            index.source_name,
            index.samples.len().saturating_sub(1),
            unknown.join(", ")
        );
    }
    Ok(())
}

fn wants_panel(args: &Args, l: &Loaded, evaluated_before: usize) -> bool {
    if args.no_panels {
        return false;
    }
    if args.panel_frames.is_empty() {
        return evaluated_before < args.panel_columns;
    }
    args.panel_frames.iter().any(|p| p == &l.sample.stem || p.parse::<usize>().is_ok_and(|i| i == l.index))
}

/// What a chunk of frames is added to.
struct Accumulators<'a> {
    methods: &'a mut BTreeMap<Method, MethodAccumulator>,
    /// The σ evaluation of the model's methods.
    uncertainty: &'a mut BTreeMap<Method, UncertaintyAccumulator>,
    sweep: &'a mut [SweepAcc],
}

/// Runs every method and sweep point on a chunk of frames; returns the prediction drawn in panels (with priors
/// if that method runs, else the null prior's).
fn evaluate_chunk(
    models: &Models,
    chunk: &[Loaded],
    methods: &[Method],
    options: &LoadOptions,
    accs: &mut Accumulators<'_>,
) -> Result<Vec<Grid<f32>>> {
    let sweep = &mut *accs.sweep;
    let null_maps = prior_maps(&[], &options.prior)?;
    let with_priors: Vec<_> = chunk.iter().map(|l| (&l.sample.rgb, &l.sample.prior_maps)).collect();
    let with_null: Vec<_> = chunk.iter().map(|l| (&l.sample.rgb, &null_maps)).collect();
    let need_priors_pred = methods.contains(&Method::Priors) || !sweep.is_empty();
    let need_null_pred = methods.contains(&Method::Null) || sweep.iter().any(|s| s.count.0 == Some(0));
    let pred_priors = if need_priors_pred { Some(models.predict(false, &with_priors)?) } else { None };
    let pred_null = if need_null_pred { Some(models.predict(true, &with_null)?) } else { None };

    for (&m, acc) in accs.methods.iter_mut() {
        for (k, l) in chunk.iter().enumerate() {
            let pred = match m {
                Method::Priors => pred_priors.as_ref().map(|p| &p[k]),
                Method::Null => pred_null.as_ref().map(|p| &p[k]),
                Method::PriorOnly => None,
            };
            let depth_m = pred.map_or(&l.sample.prior_maps.s1_depth_m, |p| &p.depth_m);
            acc.add_frame(&l.sample.stem, depth_m, &l.truth)?;
            if let (Some(u), Some(p)) = (accs.uncertainty.get_mut(&m), pred) {
                let sigma_m = p.sigma_m.as_ref().context("the estimator computed no sigma")?;
                u.add_frame(&l.sample.stem, &p.depth_m, sigma_m, &l.truth)?;
            }
        }
    }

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
        let inputs: Vec<_> = todo.iter().filter_map(|&k| maps[k].as_ref().map(|m| (&chunk[k].sample.rgb, m))).collect();
        let fresh = if inputs.is_empty() { Vec::new() } else { models.predict_depth(&inputs)? };
        let models_null_is_main = models.null.is_none();
        for (k, l) in chunk.iter().enumerate() {
            let (pred, s1, used) = if s.count.0 == Some(0) {
                // 0 priors is the null prior through the model evaluated with priors.
                let pred = if models_null_is_main {
                    pred_null.as_ref().map(|p| p[k].depth_m.clone()).context("null prediction")?
                } else {
                    models.predict_depth(&[(&l.sample.rgb, &null_maps)])?.remove(0)
                };
                (pred, None, 0)
            } else if let Some(m) = &maps[k] {
                let pos = todo.iter().position(|&t| t == k).context("sweep prediction")?;
                (fresh[pos].clone(), Some(&m.s1_depth_m), m.used_points)
            } else {
                let p = pred_priors.as_ref().map(|p| p[k].depth_m.clone()).context("prediction")?;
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
    Ok(pred_priors
        .or(pred_null)
        .map(|p| p.into_iter().map(|e| e.depth_m).collect())
        .unwrap_or_else(|| chunk.iter().map(|l| l.sample.prior_maps.s1_depth_m.clone()).collect()))
}
