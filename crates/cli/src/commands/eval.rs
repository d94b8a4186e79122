//! `uwdepth eval`: a checkpoint on a data set with ground truth, by the paper's protocol (test.py) and the
//! per-image protocol, beside the null prior and the prior-only baseline; figure panels, plots, a JSON report.

use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use sha2::{Digest, Sha256};
use uwdepth_core::io::atomic::write_bytes_atomic;
use uwdepth_core::io::rgb::write_rgb_png;
use uwdepth_core::{Grid, RgbImage};
use uwdepth_data::{DatasetIndex, LoadOptions};
use uwdepth_dense_priors::{DEFAULT_MAX_PRIORS, PriorMaps};
use uwdepth_eval::method::TEST_PY_BATCH;
use uwdepth_eval::panel::{PanelFrame, render_panel};
use uwdepth_eval::report::{EvalReport, FrameCounts, RunConfig, SCHEMA, SkippedFrame, WeightsId};
use uwdepth_eval::{GroundTruth, Pooling, plots};
use uwdepth_pipeline::evaluation::{EvalFrame, EvalResults, Evaluation, Method, SweepCount, load_eval_frame};
use uwdepth_pipeline::{DepthEstimator, EstimatorOptions};
use uwdepth_rerun::Frame;

use crate::compute::{ComputeArgs, load_model};
use crate::input::DatasetArgs;
use crate::progress;
use crate::recording::{Recorder, network_inputs};

/// What is evaluated.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum MethodArg {
    /// The model with the seeded prior subset (the paper's UDFNet row).
    Priors,
    /// That prediction fused with the same priors, as `infer --fuse-priors` makes it.
    PriorsFused,
    /// The model with the all-zero null prior (the RGB-only row; see --null-weights).
    Null,
    /// S1, the nearest-prior depth map, as the prediction (the paper's Table II "Prior" row).
    PriorOnly,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Priors => Self::Priors,
            MethodArg::PriorsFused => Self::PriorsFused,
            MethodArg::Null => Self::Null,
            MethodArg::PriorOnly => Self::PriorOnly,
        }
    }
}

/// Arguments of `uwdepth eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// UDFNet weights: the authors' `.pth` or a `.safetensors` export;
    /// default: the default model (`$UWDEPTH_MODEL`, then the places `docs/cli.md` lists).
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    #[command(flatten)]
    data: DatasetArgs,
    /// Weights of the null-prior row (the authors' RGB-only checkpoint); default: --weights.
    #[arg(long, value_name = "FILE")]
    null_weights: Option<PathBuf>,
    /// Methods, comma-separated, in table order.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [MethodArg::Priors, MethodArg::PriorsFused, MethodArg::Null, MethodArg::PriorOnly])]
    methods: Vec<MethodArg>,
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
    #[arg(long, value_name = "FILE.rrd", help = crate::recording::RERUN_HELP)]
    rerun: Option<PathBuf>,
    #[command(flatten)]
    compute: ComputeArgs,
}

/// One evaluated frame into the recording: its inputs, the prediction drawn in panels, and the ground truth at the
/// prediction's resolution (NaN where it is invalid), so that the recording shows the error too.
fn record_frame(recorder: &mut Recorder, l: &EvalFrame, pred_m: &Grid<f32>) -> Result<()> {
    let truth = l.truth.target.masked_depth_m();
    recorder.log(&Frame {
        index: l.index,
        depth_m: Some(pred_m),
        ground_truth_m: Some(&truth),
        ..network_inputs(&l.sample.stem, &l.sample.rgb, &l.sample.priors, &l.sample.prior_maps)
    })
}

/// What a panel column needs.
struct PanelData {
    stem: String,
    rgb: RgbImage,
    truth: GroundTruth,
    maps: PriorMaps,
    pred_m: Grid<f32>,
}

pub fn run(args: &Args) -> Result<()> {
    if args.batch_size == 0 || args.panel_columns == 0 {
        bail!("--batch-size and --panel-columns must be at least 1");
    }
    if args.methods.is_empty() {
        bail!("--methods: give at least one of priors, priors-fused, null, prior-only");
    }
    let counts: Vec<SweepCount> = if args.prior_counts.iter().any(|c| c.trim() == "none") {
        Vec::new()
    } else {
        args.prior_counts
            .iter()
            .map(|c| SweepCount::parse(c).with_context(|| "--prior-counts".to_string()))
            .collect::<Result<_>>()?
    };
    let index = args.data.load_unchecked()?;
    check_panel_frames(&args.panel_frames, &index)?;
    let device = args.compute.device()?;
    let options = LoadOptions { max_priors: args.max_priors, seed: args.seed, ..LoadOptions::default() };
    let estimator = |path: &Path| -> Result<DepthEstimator> {
        let model = load_model(path, &device, false)?;
        Ok(DepthEstimator::new(
            model,
            device.clone(),
            EstimatorOptions { load: options, uncertainty: true, fuse_priors: false },
        ))
    };
    let weights = crate::weights::resolve(args.weights.as_deref())?;
    let main = estimator(&weights)?;
    let null = args.null_weights.as_deref().map(estimator).transpose()?;
    let methods: Vec<Method> = args.methods.iter().map(|&m| Method::from(m)).collect();
    let config = RunConfig {
        weights: weights_id(&weights)?,
        null_weights: args.null_weights.as_deref().map(weights_id).transpose()?,
        dataset: args.data.describe(),
        max_priors: args.max_priors,
        seed: args.seed,
        methods: methods.iter().map(|m| m.key().to_string()).collect(),
        prior_counts: counts.iter().map(|c| c.label()).collect(),
    };
    let pooling = Pooling { batch: args.pool_batch, drop_last: args.drop_last };
    let mut evaluation = Evaluation::new(main, null, &methods, &counts, pooling)?;
    let needs_priors = evaluation.needs_priors();
    let mut panel_data: Vec<PanelData> = Vec::new();
    let mut skipped: Vec<SkippedFrame> = Vec::new();
    let mut evaluated = 0usize;
    let mut recorder = Recorder::open(args.rerun.as_deref(), "uwdepth eval")?;
    let bar = progress::bar(index.samples.len(), "eval");
    for (chunk_i, files) in index.samples.chunks(args.batch_size).enumerate() {
        let mut chunk = Vec::new();
        for (j, f) in files.iter().enumerate() {
            let i = chunk_i * args.batch_size + j;
            match load_eval_frame(f, i, &options, needs_priors) {
                Ok(l) => chunk.push(l),
                Err(e) => {
                    let reason = progress::error_text(&e);
                    progress::warn(&bar, &format!("{}: skipped: {reason}", f.stem()));
                    skipped.push(SkippedFrame { index: i, stem: f.stem(), reason });
                    bar.inc(1);
                }
            }
        }
        if chunk.is_empty() {
            continue;
        }
        let preds = evaluation.add_chunk(&chunk)?;
        if let Some(recorder) = recorder.as_mut() {
            for (l, pred_m) in chunk.iter().zip(&preds) {
                record_frame(recorder, l, pred_m)?;
            }
        }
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
    if let Some(recorder) = recorder {
        recorder.finish()?;
    }
    if evaluated == 0 {
        bail!("no frame could be evaluated ({} skipped)", skipped.len());
    }
    let EvalResults { methods: reports, densities, uncertainty, sweep: prior_sweep } = evaluation.finish()?;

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

fn wants_panel(args: &Args, l: &EvalFrame, evaluated_before: usize) -> bool {
    if args.no_panels {
        return false;
    }
    if args.panel_frames.is_empty() {
        return evaluated_before < args.panel_columns;
    }
    args.panel_frames.iter().any(|p| p == &l.sample.stem || p.parse::<usize>().is_ok_and(|i| i == l.index))
}
