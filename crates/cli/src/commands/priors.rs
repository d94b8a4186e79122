//! `uwdepth priors`: sparse depth priors from consecutive frames, as the reference extractor makes them (SIFT on
//! a 4x4 patch grid, mutual matching with the previous frame of the same sequence, epipolar inliers, depth read
//! from the ground truth), written as `<stem>_features.csv`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use uwdepth_core::io::prior_csv::write_sparse_priors_with_uncertainty;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_data::naming::{DEPTH_EXTENSIONS, depth_for, prior_file_for};
use uwdepth_sparse::extract::MIN_INLIERS;
use uwdepth_sparse::fundamental::{DEFAULT_RANSAC_THRESHOLD_PX, Method};
use uwdepth_sparse::ground_truth::{FrameOutcome, GroundTruthFrame, GroundTruthSummary, ground_truth_priors};
use uwdepth_sparse::lookup::{PRIOR_COLS, PRIOR_ROWS};
use uwdepth_sparse::map_projection::ZBufferOptions;
use uwdepth_sparse::sources::{DEFAULT_MAX_ROW_DIFF_PX, SequenceTriangulator, image_features, to_grid};
use uwdepth_sparse::triangulate::{DepthPoint, TriangulationFilter, stereo_points};
use uwdepth_sparse::{Features, PointSource, SelectOptions};
use uwdepth_synth::{CameraIntrinsics, read_tum_poses};

use crate::input::{DatasetArgs, file_stem, files_with_extensions, image_files, only_with};
use crate::progress;

pub(crate) mod map;

/// Default of `--max-time-diff`: 20 ms, a fifth of a frame at 10 Hz.
const DEFAULT_MAX_TIME_DIFF_S: f64 = 0.02;

/// Arguments of `uwdepth priors`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    dataset: DatasetArgs,
    #[command(flatten)]
    no_gt: NoGroundTruthArgs,
    /// With --images: the folder of the frames' ground-truth depth maps. The depth of `<stem>.<ext>` is the file
    /// `<stem>.{tif,tiff,png,npy}`, `<stem>_SeaErra_abs_depth.tif` (FLSea), `<stem>_depth.{tif,tiff,png,npy}`, or
    /// else the one file named `<stem>_*`. Depth is read from it as from an index CSV's depth column.
    #[arg(long, value_name = "DIR", requires = "images", conflicts_with_all = ["poses", "intrinsics"])]
    depth_dir: Option<PathBuf>,
    /// One consecutive pair PREV CUR: the priors of CUR, matched with PREV, depth read from --depth.
    #[arg(
        long,
        num_args = 2,
        value_names = ["PREV", "CUR"],
        requires = "depth",
        conflicts_with_all = ["dataset", "flsea", "images", "stereo"]
    )]
    pair: Option<Vec<PathBuf>>,
    /// With --pair: the ground-truth depth map of CUR.
    #[arg(long, value_name = "FILE", requires = "pair")]
    depth: Option<PathBuf>,
    /// Folder for `<stem>_features.csv` (default: `features/` beside each image folder, as FLSea's loader reads).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace prior files that exist already.
    #[arg(long)]
    overwrite: bool,
    /// Epipolar filter: lmeds or ransac (a pixel threshold; LMedS keeps nearly everything when most matches are
    /// wrong, and wrong matches near the epipolar line, which triangulation turns into wrong depths). Default:
    /// lmeds from ground truth (the reference), ransac with --poses.
    #[arg(long, value_enum)]
    epipolar: Option<EpipolarArg>,
    /// RANSAC inlier threshold in pixels of the images the keypoints are detected in: the 640x480 resize from
    /// ground truth (as the reference), the images' own pixels with --poses.
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_RANSAC_THRESHOLD_PX)]
    ransac_threshold: f64,
    /// Fewer inliers than this and the frame uses 400 standalone keypoints instead.
    #[arg(long, default_value_t = MIN_INLIERS)]
    min_inliers: usize,
    /// Seed of the robust estimator.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// CPU threads (default: all cores; at most 4 per core).
    #[arg(long, value_parser = crate::compute::parse_threads)]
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

/// Fails when two inputs would write the same prior file (`<stem>_features.csv` of `0000.png` and `0000.tiff`, or of
/// two sequences' `0000` into one --out folder), naming every clash.
fn check_unique_targets<'a>(targets: impl IntoIterator<Item = (&'a PathBuf, &'a Path)>) -> Result<()> {
    let named = targets.into_iter().map(|(target, input)| (target.display().to_string(), input));
    Ok(uwdepth_data::index::check_unique_names("priors", named)?)
}

/// Runs `uwdepth priors`.
pub fn run(args: &Args) -> Result<()> {
    crate::compute::set_threads(args.threads)?;
    args.no_gt.check_mode_options()?;
    only_with("--images", args.no_gt.images.is_some(), &[("--depth-dir", args.depth_dir.is_some())])?;
    only_with("--pair", args.pair.is_some(), &[("--depth", args.depth.is_some())])?;
    if !(args.ransac_threshold.is_finite() && args.ransac_threshold > 0.0) {
        bail!("--ransac-threshold {} must be a positive number of pixels", args.ransac_threshold);
    }
    let options = |default: EpipolarArg| SelectOptions {
        method: match args.epipolar.unwrap_or(default) {
            EpipolarArg::Lmeds => Method::LMedS,
            EpipolarArg::Ransac => Method::Ransac { threshold_px: args.ransac_threshold },
        },
        min_inliers: args.min_inliers,
        seed: args.seed,
    };
    if let Some(pair) = &args.no_gt.stereo {
        let out = args.out.as_deref().context("--stereo needs --out DIR")?;
        return run_stereo(&args.no_gt, pair, out, args.overwrite);
    }
    if let Some(dir) = &args.no_gt.images
        && args.depth_dir.is_none()
    {
        if args.no_gt.poses.is_none() || args.no_gt.intrinsics.is_none() {
            bail!(
                "--images needs --depth-dir DIR (depth read from ground truth) or --poses FILE and --intrinsics FILE \
                 (depth by triangulation)"
            );
        }
        let out = args.out.as_deref().context("--images with --poses needs --out DIR")?;
        if let Some(map_path) = &args.no_gt.map_points {
            return map::run_map(&args.no_gt, map_path, dir, out, args.overwrite);
        }
        return run_poses(&args.no_gt, dir, out, args.overwrite, &options(EpipolarArg::Ransac));
    }
    let frames = ground_truth_frames(args)?;
    let written = run_ground_truth(&frames, args.overwrite, &options(EpipolarArg::Lmeds))?;
    nothing_written_is_an_error(written)
}

/// A run that wrote no prior file fails (exit 1), as `infer` and `eval` do when no frame could be processed; the
/// warnings above say why each frame was skipped.
fn nothing_written_is_an_error(written: usize) -> Result<()> {
    if written == 0 {
        bail!("no prior file was written (see the warnings above)");
    }
    Ok(())
}

/// The ground-truth mode over `frames` ([`ground_truth_priors`]), with a progress bar, a line per frame and a
/// summary. Returns the number of files written.
pub fn run_ground_truth(frames: &[GroundTruthFrame], overwrite: bool, options: &SelectOptions) -> Result<usize> {
    check_unique_targets(frames.iter().filter_map(|f| Some((f.target.as_ref()?, f.rgb.as_path()))))?;
    if !overwrite && let Some(existing) = frames.iter().filter_map(|f| f.target.as_ref()).find(|p| p.exists()) {
        bail!("{} exists (and maybe more): pass --overwrite to replace prior files, or --out DIR", existing.display());
    }
    let start = Instant::now();
    let bar = progress::bar(frames.len(), "priors");
    let summary = ground_truth_priors(frames, options, |frame, outcome| {
        bar.inc(1);
        let stem = file_stem(&frame.rgb);
        match outcome {
            FrameOutcome::Written { priors, source } => {
                let how = match source {
                    PointSource::Matched { matches, inliers } => format!("{inliers} of {matches} matches are inliers"),
                    PointSource::Standalone { reason } => format!("standalone keypoints: {reason}"),
                };
                if priors == 0 {
                    progress::warn(
                        &bar,
                        &format!("{stem}: no keypoint has a valid depth; the file has only its header"),
                    );
                }
                progress::info(&bar, &format!("{stem}: {priors} priors ({how})"));
            }
            FrameOutcome::NoDepth { why } => {
                progress::warn(&bar, &format!("{stem}: skipped: no ground-truth depth to read the priors from: {why}"));
            }
            FrameOutcome::Failed { error } => progress::warn_skipped(&bar, &stem, error),
            FrameOutcome::MatchedOnly => {}
        }
    })?;
    bar.finish_and_clear();
    let GroundTruthSummary { written, fallbacks, skipped, points } = summary;
    println!(
        "{written} prior file(s) written, {skipped} frame(s) skipped, {fallbacks} fallback(s) to standalone keypoints; \
         {:.0} priors per frame on average; {:.1} s",
        if written > 0 { points as f64 / written as f64 } else { 0.0 },
        start.elapsed().as_secs_f64()
    );
    Ok(written)
}

/// The frames of `--pair`, `--images` with `--depth-dir`, or the index CSV / FLSea root.
fn ground_truth_frames(args: &Args) -> Result<Vec<GroundTruthFrame>> {
    if let (Some(pair), Some(depth)) = (&args.pair, &args.depth) {
        let sequence = PathBuf::from("--pair");
        return Ok(vec![
            GroundTruthFrame {
                rgb: pair[0].clone(),
                depth: Err("the first frame of --pair".into()),
                sequence: sequence.clone(),
                target: None,
            },
            GroundTruthFrame {
                target: Some(prior_file_for(&pair[1], args.out.as_deref())),
                rgb: pair[1].clone(),
                depth: Ok(depth.clone()),
                sequence,
            },
        ]);
    }
    if let (Some(images), Some(depth_dir)) = (&args.no_gt.images, &args.depth_dir) {
        return folder_frames(images, depth_dir, args.out.as_deref());
    }
    let index = args.dataset.load_unchecked()?;
    if index.samples.is_empty() {
        bail!("{} lists no frames", args.dataset.describe());
    }
    Ok(index
        .samples
        .into_iter()
        .map(|s| GroundTruthFrame {
            sequence: s.rgb.parent().map(Path::to_path_buf).unwrap_or_default(),
            target: Some(prior_file_for(&s.rgb, args.out.as_deref())),
            rgb: s.rgb,
            depth: s.depth.ok_or_else(|| "the index gives it no ground-truth depth map".to_string()),
        })
        .collect())
}

/// The frames of an image folder (one sequence, in name order) with their depth maps from `depth_dir`.
/// Prior files go to `out` (or beside the image folder).
pub fn folder_frames(images: &Path, depth_dir: &Path, out: Option<&Path>) -> Result<Vec<GroundTruthFrame>> {
    let files = image_files(images)?;
    if files.is_empty() {
        bail!("{} holds no images (.tif, .tiff, .png, .jpg)", images.display());
    }
    let depths = depth_files(depth_dir)?;
    Ok(files
        .into_iter()
        .map(|rgb| {
            let depth = depth_for(&file_stem(&rgb), &depths).map_err(|e| format!("{e} in {}", depth_dir.display()));
            GroundTruthFrame { target: Some(prior_file_for(&rgb, out)), depth, rgb, sequence: images.to_path_buf() }
        })
        .collect())
}

/// The depth maps of a folder, sorted by name.
fn depth_files(dir: &Path) -> Result<Vec<PathBuf>> {
    files_with_extensions(dir, &DEPTH_EXTENSIONS).context("reading the depth folder")
}

impl NoGroundTruthArgs {
    /// Options of one mode given without that mode fail instead of being ignored (clap drops `requires` when an
    /// argument that conflicts with the required one is present, e.g. `--dataset X --focal-px 5`).
    fn check_mode_options(&self) -> Result<()> {
        let stereo_only = [
            ("--focal-px", self.focal_px.is_some()),
            ("--baseline-m", self.baseline_m.is_some()),
            ("--doffs-px", self.doffs_px.is_some()),
            ("--max-row-diff", self.max_row_diff.is_some()),
        ];
        only_with("--stereo", self.stereo.is_some(), &stereo_only)?;
        let images_only = [
            ("--poses", self.poses.is_some()),
            ("--intrinsics", self.intrinsics.is_some()),
            ("--gap", self.gap.is_some()),
            ("--map-points", self.map_points.is_some()),
        ];
        only_with("--images", self.images.is_some(), &images_only)?;
        let map_only = [
            ("--timestamps", self.timestamps.is_some()),
            ("--max-time-diff", self.max_time_diff != DEFAULT_MAX_TIME_DIFF_S),
            ("--splat-radius-px", self.splat_radius_px != ZBufferOptions::default().splat_radius_px),
        ];
        only_with("--map-points", self.map_points.is_some(), &map_only)?;
        if self.map_points.is_some() && self.gap.is_some() {
            bail!("--gap is for triangulation; --map-points takes the depth from the map");
        }
        Ok(())
    }
}

/// Priors without ground truth: `--stereo` or `--images` with `--poses`.
#[derive(clap::Args, Debug)]
pub struct NoGroundTruthArgs {
    /// A rectified stereo pair LEFT RIGHT (two images, or two folders of images with the same names): metric
    /// depth of the left keypoints by disparity. Needs --focal-px and --baseline-m.
    #[arg(long, num_args = 2, value_names = ["LEFT", "RIGHT"], conflicts_with_all = ["dataset", "flsea", "images"])]
    pub stereo: Option<Vec<PathBuf>>,
    /// Focal length of the rectified pair (pixels).
    #[arg(long, allow_negative_numbers = true, requires = "stereo")]
    pub focal_px: Option<f64>,
    /// Baseline of the rectified pair (metres).
    #[arg(long, allow_negative_numbers = true, requires = "stereo")]
    pub baseline_m: Option<f64>,
    /// Column difference of the principal points, right minus left (pixels; Middlebury's `doffs`) [default: 0].
    #[arg(long, allow_negative_numbers = true, requires = "stereo")]
    pub doffs_px: Option<f64>,
    /// Largest row difference of a stereo match (pixels) [default: 1].
    #[arg(long, allow_negative_numbers = true, requires = "stereo")]
    pub max_row_diff: Option<f64>,
    /// A folder of consecutive frames of one camera (sorted by name). With --depth-dir, depth is read from the
    /// ground truth as for --dataset; with --poses and --intrinsics, it comes from triangulation with the
    /// previous frame.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["dataset", "flsea"])]
    pub images: Option<PathBuf>,
    /// Camera-to-world poses, one line per frame in the images' order: TUM format `timestamp tx ty tz qx qy qz qw`
    /// (metres; camera x right, y down, z forward), as `uwdepth synth` writes them.
    #[arg(long, requires = "images")]
    pub poses: Option<PathBuf>,
    /// Intrinsics of the images: our JSON `{"width", "height", "fx", "fy", "cx", "cy"}` (pixels), or a ROS
    /// `camera_info` YAML (`.yaml`, camera_calibration format; distortion must be zero: rectified images).
    #[arg(long, requires = "images")]
    pub intrinsics: Option<PathBuf>,
    /// Triangulate each frame with the frame this many before it (a longer baseline: at 0.3 m/s and 10 Hz
    /// consecutive frames are 3 cm apart, too little parallax for points beyond a few metres) [default: 1].
    #[arg(long, requires = "images", value_parser = crate::counts::parse_count)]
    pub gap: Option<usize>,
    /// With --images, --poses and --intrinsics: depth from a SLAM map's 3-D points (world frame, metres; CSV
    /// `x,y,z[,uncertainty]` or PLY, e.g. ORB-SLAM3's map points) projected into each frame, hidden ones removed
    /// by a z-buffer, instead of triangulation. Frames are matched to poses by --timestamps, by image names that
    /// are time stamps, or else one pose per image in name order.
    #[arg(long, value_name = "FILE", requires = "images")]
    pub map_points: Option<PathBuf>,
    /// With --map-points: one time stamp (seconds) per image, in name order, to match the trajectory's.
    #[arg(long, value_name = "FILE")]
    pub timestamps: Option<PathBuf>,
    /// With --map-points: the largest difference between a frame's time and its pose's (seconds).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true, default_value_t = DEFAULT_MAX_TIME_DIFF_S)]
    pub max_time_diff: f64,
    /// With --map-points: how far (pixels) a map point hides the points behind it: a point deeper than 1.2 times
    /// a point projected within this many rows and columns of it is hidden (0: no hidden-point test).
    #[arg(long, default_value_t = ZBufferOptions::default().splat_radius_px)]
    pub splat_radius_px: usize,
    /// Largest reprojection error of a triangulated point (pixels).
    #[arg(long, allow_negative_numbers = true, default_value_t = TriangulationFilter::default().max_reprojection_px)]
    pub max_reprojection_px: f64,
    /// Smallest angle between the two viewing rays (degrees).
    #[arg(long, allow_negative_numbers = true, default_value_t = TriangulationFilter::default().min_parallax_deg)]
    pub min_parallax_deg: f64,
}

/// Frame `path` of a camera with intrinsics `k` (from `k_path`) whose priors go to `target`: an error if the target
/// exists without `overwrite` or the image does not have the intrinsics' size.
fn read_frame_of(
    path: &Path,
    target: &Path,
    overwrite: bool,
    k: &uwdepth_core::CameraIntrinsics,
    k_path: &Path,
) -> Result<uwdepth_core::RgbImage> {
    if target.exists() && !overwrite {
        bail!("{} exists: pass --overwrite to replace it", target.display());
    }
    let image = read_rgb(path)?;
    k.check_image_size(image.width(), image.height(), &format!("{} with {}", path.display(), k_path.display()))?;
    Ok(image)
}

/// Detects the 4x4-grid SIFT keypoints (1000 per frame) of an image at its own resolution.
fn detect_native(path: &Path) -> Result<(Features, (usize, usize))> {
    let rgb = read_rgb(path)?;
    Ok((image_features(&rgb)?, (rgb.width(), rgb.height())))
}

/// Writes depth points of a `size` image as priors in the 240x320 grid, with their uncertainty.
fn write_points(path: &Path, points: &[DepthPoint], size: (usize, usize)) -> Result<()> {
    let rows = to_grid(points, size, (PRIOR_COLS, PRIOR_ROWS));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(write_sparse_priors_with_uncertainty(path, &rows)?)
}

/// `--stereo LEFT RIGHT`.
pub fn run_stereo(args: &NoGroundTruthArgs, pair: &[PathBuf], out: &Path, overwrite: bool) -> Result<()> {
    let (Some(f), Some(b)) = (args.focal_px, args.baseline_m) else {
        bail!("--stereo needs --focal-px and --baseline-m");
    };
    if !(f.is_finite() && f > 0.0 && b.is_finite() && b > 0.0) {
        bail!("--focal-px {f} and --baseline-m {b} must be positive");
    }
    let doffs_px = args.doffs_px.unwrap_or(0.0);
    let max_row_diff = args.max_row_diff.unwrap_or(DEFAULT_MAX_ROW_DIFF_PX);
    if !doffs_px.is_finite() {
        bail!("--doffs-px {doffs_px} must be a number of pixels");
    }
    if !(max_row_diff.is_finite() && max_row_diff >= 0.0) {
        bail!("--max-row-diff {max_row_diff} must be a number of pixels, ≥ 0");
    }
    let pairs: Vec<(PathBuf, PathBuf)> = if pair[0].is_dir() {
        image_files(&pair[0])?
            .into_iter()
            .map(|l| {
                let r = pair[1].join(l.file_name().unwrap_or_default());
                (l, r)
            })
            .collect()
    } else {
        vec![(pair[0].clone(), pair[1].clone())]
    };
    let targets: Vec<PathBuf> = pairs.iter().map(|(left, _)| prior_file_for(left, Some(out))).collect();
    check_unique_targets(targets.iter().zip(pairs.iter().map(|(left, _)| left.as_path())))?;
    let bar = progress::bar(pairs.len(), "stereo priors");
    let (mut total, mut written) = (0, 0);
    for ((left, right), target) in pairs.iter().zip(&targets) {
        bar.inc(1);
        if target.exists() && !overwrite {
            bail!("{} exists: pass --overwrite to replace it", target.display());
        }
        let detected = detect_native(left)
            .with_context(|| format!("left image {}", left.display()))
            .and_then(|l| Ok((l, detect_native(right).with_context(|| format!("right image {}", right.display()))?)));
        let ((fl, size_l), (fr, size_r)) = match detected {
            Ok(both) => both,
            // A folder pair without its right image (or with an unreadable one) is skipped, not the whole run.
            Err(e) => {
                progress::warn_skipped(&bar, left.display(), e.as_ref());
                continue;
            }
        };
        if size_l != size_r {
            progress::warn(
                &bar,
                &format!(
                    "{}: the right image is {}x{}, the left {}x{}: not a rectified pair, skipped",
                    left.display(),
                    size_r.0,
                    size_r.1,
                    size_l.0,
                    size_l.1
                ),
            );
            continue;
        }
        let points = match stereo_points(&fl, &fr, f, b, doffs_px, max_row_diff) {
            Ok(points) => points,
            Err(e) => {
                progress::warn(&bar, &format!("{} and {}: skipped: {e}", left.display(), right.display()));
                continue;
            }
        };
        write_points(target, &points, size_l)?;
        total += points.len();
        written += 1;
        progress::info(&bar, &format!("{}: {} priors by disparity", left.display(), points.len()));
    }
    bar.finish_and_clear();
    println!("{written} of {} pair(s) written, {total} priors in {}", pairs.len(), out.display());
    nothing_written_is_an_error(written)
}

/// `--images DIR --poses FILE --intrinsics FILE`.
pub fn run_poses(
    args: &NoGroundTruthArgs,
    dir: &Path,
    out: &Path,
    overwrite: bool,
    options: &SelectOptions,
) -> Result<()> {
    let (Some(poses_path), Some(k_path)) = (&args.poses, &args.intrinsics) else {
        bail!("--images needs --poses and --intrinsics");
    };
    let images = image_files(dir)?;
    let poses = read_tum_poses(poses_path)?;
    if poses.len() != images.len() {
        bail!(
            "{} has {} poses but {} holds {} images: one pose per image, in name order",
            poses_path.display(),
            poses.len(),
            dir.display(),
            images.len()
        );
    }
    let k = CameraIntrinsics::read(k_path)?;
    let filter =
        TriangulationFilter { max_reprojection_px: args.max_reprojection_px, min_parallax_deg: args.min_parallax_deg };
    let gap = args.gap.unwrap_or(1);
    let targets: Vec<PathBuf> = images.iter().map(|path| prior_file_for(path, Some(out))).collect();
    check_unique_targets(targets.iter().zip(images.iter().map(PathBuf::as_path)))?;
    let bar = progress::bar(images.len(), "triangulated priors");
    let mut triangulator = SequenceTriangulator::new(k, filter, options.method, options.seed, gap);
    let (mut total, mut written) = (0, 0);
    for (i, (path, target)) in images.iter().zip(&targets).enumerate() {
        bar.inc(1);
        let image = read_frame_of(path, target, overwrite, &k, k_path)?;
        match triangulator.next_frame(&image, &poses[i].1)? {
            Some(points) => {
                write_points(target, &points, (k.width, k.height))?;
                total += points.len();
                written += 1;
                progress::info(&bar, &format!("{}: {} priors triangulated", path.display(), points.len()));
            }
            None => progress::warn(
                &bar,
                &format!("{}: no frame {gap} before it to triangulate with: no prior file", path.display()),
            ),
        }
    }
    bar.finish_and_clear();
    println!("{written} prior file(s) in {}, {total} priors", out.display());
    nothing_written_is_an_error(written)
}
