//! `uwdepth priors`: sparse depth priors from consecutive frames, as the reference extractor makes them (SIFT on
//! a 4x4 patch grid, mutual matching with the previous frame of the same sequence, epipolar inliers, depth read
//! from the ground truth), written as `<stem>_features.csv`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::prior_csv::write_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_sparse::extract::MIN_INLIERS;
use uwdepth_sparse::fundamental::{DEFAULT_RANSAC_THRESHOLD_PX, Method};
use uwdepth_sparse::lookup::GroundTruthGrid;
use uwdepth_sparse::{FrameFeatures, PointSource, SelectOptions, select_points};

use crate::input::DatasetArgs;
use crate::progress;

/// Suffix of the written prior files (the reference's).
const FEATURES_SUFFIX: &str = "_features.csv";

/// Arguments of `uwdepth priors`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Folder for `<stem>_features.csv` (default: `features/` beside each image folder, as FLSea's loader reads).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace prior files that exist already.
    #[arg(long)]
    overwrite: bool,
    /// Epipolar filter: lmeds (the reference) or ransac (a pixel threshold; LMedS keeps nearly everything when
    /// most matches are wrong).
    #[arg(long, value_enum, default_value_t = EpipolarArg::Lmeds)]
    epipolar: EpipolarArg,
    /// RANSAC inlier threshold in pixels of the 640x480 detection image.
    #[arg(long, default_value_t = DEFAULT_RANSAC_THRESHOLD_PX)]
    ransac_threshold: f64,
    /// Fewer inliers than this and the frame uses 400 standalone keypoints instead.
    #[arg(long, default_value_t = MIN_INLIERS)]
    min_inliers: usize,
    /// Seed of the robust estimator.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// CPU threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

/// `--epipolar` values.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpipolarArg {
    /// Least median of squares (cv2.FM_LMEDS).
    Lmeds,
    /// RANSAC with --ransac-threshold.
    Ransac,
}

/// Where the priors of `rgb` go.
fn output_path(rgb: &Path, out: Option<&Path>) -> PathBuf {
    let stem = rgb.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = format!("{stem}{FEATURES_SUFFIX}");
    match out {
        Some(dir) => dir.join(name),
        None => {
            let image_dir = rgb.parent().unwrap_or(Path::new("."));
            image_dir.parent().unwrap_or(Path::new(".")).join("features").join(name)
        }
    }
}

/// Runs `uwdepth priors`.
pub fn run(args: &Args) -> Result<()> {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build_global().context("setting --threads")?;
    }
    if !(args.ransac_threshold.is_finite() && args.ransac_threshold > 0.0) {
        bail!("--ransac-threshold {} must be a positive number of pixels", args.ransac_threshold);
    }
    let options = SelectOptions {
        method: match args.epipolar {
            EpipolarArg::Lmeds => Method::LMedS,
            EpipolarArg::Ransac => Method::Ransac { threshold_px: args.ransac_threshold },
        },
        min_inliers: args.min_inliers,
        seed: args.seed,
    };
    let index = args.dataset.load_unchecked()?;
    if index.samples.is_empty() {
        bail!("{} lists no frames", args.dataset.describe());
    }
    let targets: Vec<PathBuf> = index.samples.iter().map(|s| output_path(&s.rgb, args.out.as_deref())).collect();
    if !args.overwrite
        && let Some(existing) = targets.iter().find(|p| p.exists())
    {
        bail!("{} exists (and maybe more): pass --overwrite to replace prior files, or --out DIR", existing.display());
    }
    let start = Instant::now();
    let bar = progress::bar(index.samples.len(), "priors");
    let mut previous: Option<(PathBuf, FrameFeatures)> = None;
    let (mut written, mut fallbacks, mut skipped, mut points_total) = (0usize, 0usize, 0usize, 0usize);
    for (sample, target) in index.samples.iter().zip(&targets) {
        bar.inc(1);
        let stem = sample.stem();
        let sequence = sample.rgb.parent().map(Path::to_path_buf).unwrap_or_default();
        let frame =
            match read_rgb(&sample.rgb).map_err(anyhow::Error::from).and_then(|rgb| Ok(FrameFeatures::detect(&rgb)?)) {
                Ok(f) => f,
                Err(e) => {
                    progress::warn(&bar, &format!("{stem}: skipped: {e:#}"));
                    skipped += 1;
                    previous = None;
                    continue;
                }
            };
        let prev = previous.as_ref().filter(|(seq, _)| *seq == sequence).map(|(_, f)| f);
        let chosen = select_points(&frame, prev, &options);
        previous = Some((sequence, frame));
        let Some(depth_path) = &sample.depth else {
            progress::warn(&bar, &format!("{stem}: skipped: no ground-truth depth to read the priors from"));
            skipped += 1;
            continue;
        };
        let grid = match read_depth(depth_path).map_err(anyhow::Error::from).and_then(|d| Ok(GroundTruthGrid::new(&d)?))
        {
            Ok(g) => g,
            Err(e) => {
                progress::warn(&bar, &format!("{stem}: skipped: {e:#}"));
                skipped += 1;
                continue;
            }
        };
        let priors = grid.priors(&chosen.points_xy);
        if let Some(dir) = target.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        write_sparse_priors(target, &priors)?;
        written += 1;
        points_total += priors.len();
        let how = match &chosen.source {
            PointSource::Matched { matches, inliers } => format!("{inliers} of {matches} matches are inliers"),
            PointSource::Standalone { reason } => {
                fallbacks += 1;
                format!("standalone keypoints: {reason}")
            }
        };
        if priors.is_empty() {
            progress::warn(&bar, &format!("{stem}: no keypoint has a valid depth; the file has only its header"));
        }
        progress::info(&bar, &format!("{stem}: {} priors ({how})", priors.len()));
    }
    bar.finish_and_clear();
    println!(
        "{written} prior file(s) written, {skipped} frame(s) skipped, {fallbacks} fallback(s) to standalone keypoints; \
         {:.0} priors per frame on average; {:.1} s",
        if written > 0 { points_total as f64 / written as f64 } else { 0.0 },
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
