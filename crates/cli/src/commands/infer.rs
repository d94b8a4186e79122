//! `uwdepth infer`: depth maps from RGB images and sparse priors with a UDFNet checkpoint.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use uwdepth_core::SparsePoint;
use uwdepth_core::camera::PlumbBob;
use uwdepth_core::camera::Pose;
use uwdepth_core::camera::distortion::undistort_image;
use uwdepth_core::io::depth::{DepthFormat, write_depth};
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_core::io::rgb::write_rgb_png;
use uwdepth_core::resize::pillow;
use uwdepth_core::{CameraIntrinsics, RgbImage};
use uwdepth_data::index::read_index_csv;
use uwdepth_data::{DatasetIndex, LoadOptions, Sample, SampleFiles, load_sample, network_input};
use uwdepth_dense_priors::DEFAULT_MAX_PRIORS;
use uwdepth_pipeline::{
    CloudOptions, DepthEstimate, DepthEstimator, EstimatorOptions, InputRef, PointCloud, undistort_grid_points,
};
use uwdepth_rerun::Frame;
use uwdepth_sparse::fundamental::{DEFAULT_RANSAC_THRESHOLD_PX, Method};
use uwdepth_sparse::map_projection::MapPriors;
use uwdepth_sparse::sources::{DEFAULT_MAX_ROW_DIFF_PX, SequenceTriangulator, StereoRig, to_grid};
use uwdepth_sparse::triangulate::TriangulationFilter;
use uwdepth_viz::{Colormap, Normalisation, heatmap};

use crate::commands::prior_maps::FormatArg;
use crate::commands::priors::map::{load_frame_poses, load_map_priors};
use crate::compute::{ComputeArgs, load_model};
use crate::input::{file_stem, image_files, only_with};
use crate::progress;
use crate::recording::{self, Recorder, network_inputs};

/// Arguments of `uwdepth infer`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// UDFNet weights: the authors' `.pth` (`torch.save(state_dict)`) or a `.safetensors` export;
    /// default: the default model (`$UWDEPTH_MODEL`, then the places `docs/cli.md` lists).
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// One RGB image (TIFF, PNG, JPEG); give its priors with --priors unless --no-priors.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["dataset", "images"])]
    image: Option<PathBuf>,
    /// Prior CSV of --image (`row,column,depth` in the 240x320 grid).
    #[arg(long, value_name = "CSV", requires = "image")]
    priors: Option<PathBuf>,
    /// An index CSV (`rgb,depth,features`); the depth column is not needed for inference.
    #[arg(long, value_name = "CSV", conflicts_with = "images")]
    dataset: Option<PathBuf>,
    /// A folder of images; the priors of `<stem>.<ext>` are `<stem>_features.csv` in --priors-dir.
    #[arg(long, value_name = "DIR")]
    images: Option<PathBuf>,
    /// Where the prior CSVs of --images are (default: the images folder).
    #[arg(long, value_name = "DIR", requires = "images")]
    priors_dir: Option<PathBuf>,
    /// With --images: priors from a SLAM map's 3-D points (CSV or PLY, world frame) projected into each frame
    /// with --poses and --intrinsics, as `uwdepth priors --map-points` makes them, without prior files.
    #[arg(long, value_name = "FILE", requires = "images")]
    map_points: Option<PathBuf>,
    /// Camera-to-world poses (TUM) of --images, matched to the images by --timestamps, time-stamp names or order:
    /// with --map-points to project the map; without, depth by two-view triangulation with the frame --gap
    /// before (as `priors --poses`: SIFT, mutual matches, RANSAC, 1 px reprojection, 0.5° parallax). Needs
    /// --intrinsics.
    #[arg(long, value_name = "FILE", requires = "images")]
    poses: Option<PathBuf>,
    /// With --poses and no --map-points: triangulate with the frame this many before [default: 1].
    #[arg(long, value_parser = crate::counts::parse_count)]
    gap: Option<usize>,
    /// With --images: priors by disparity from the right images of a rectified stereo rig, same names in DIR (as
    /// `priors --stereo`). Needs --focal-px and --baseline-m.
    #[arg(long, value_name = "DIR", requires = "images")]
    stereo_right: Option<PathBuf>,
    /// With --stereo-right: focal length (pixels).
    #[arg(long, allow_negative_numbers = true)]
    focal_px: Option<f64>,
    /// With --stereo-right: baseline (metres).
    #[arg(long, allow_negative_numbers = true)]
    baseline_m: Option<f64>,
    /// With --stereo-right: principal points' column difference, right minus left (pixels) [default: 0].
    #[arg(long, allow_negative_numbers = true)]
    doffs_px: Option<f64>,
    /// With --stereo-right: largest row difference of a match (pixels) [default: 1].
    #[arg(long, allow_negative_numbers = true)]
    max_row_diff: Option<f64>,
    /// With --poses: one time stamp (seconds) per image, in name order.
    #[arg(long, value_name = "FILE")]
    timestamps: Option<PathBuf>,
    /// With --poses: the largest difference between an image's time and its pose's (seconds).
    #[arg(long, value_name = "SECONDS", default_value_t = DEFAULT_MAX_TIME_DIFF_S)]
    max_time_diff: f64,
    /// Run the RGB-only model with the all-zero null prior (use with a null-prior checkpoint).
    #[arg(long)]
    no_priors: bool,
    /// At most this many priors per image (seeded subset; fewer are kept in file order).
    #[arg(long, default_value_t = DEFAULT_MAX_PRIORS, value_parser = crate::counts::parse_count)]
    max_priors: usize,
    #[arg(long, help = super::FUSE_PRIORS_HELP)]
    fuse_priors: bool,
    /// Seed of the prior subsets.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out/infer")]
    out: PathBuf,
    /// Depth file format.
    #[arg(long, value_enum, default_value_t = FormatArg::Tif)]
    format: FormatArg,
    /// Also write `<stem>_rgb_heatmap.png`: the network's RGB input beside the heatmap.
    #[arg(long)]
    side_by_side: bool,
    /// Also write `<stem>_depth_full.<ext>`: the depth upsampled (bilinear) to the input image's resolution.
    #[arg(long)]
    full_res: bool,
    /// Also write `<stem>_sigma.<ext>`, the per-pixel uncertainty in metres (the spread of the network's depth-bin
    /// probabilities), and `<stem>_sigma_heatmap.png` (inferno: bright = uncertain).
    #[arg(long)]
    uncertainty: bool,
    /// Also write `<stem>.ply`: the depth as a coloured point cloud (binary PLY, camera optical frame x right, y
    /// down, z forward, metres; with σ per point) at the network's resolution. Needs --intrinsics.
    #[arg(long)]
    point_cloud: bool,
    /// Camera intrinsics of the images (our JSON or a ROS camera_info YAML), for --point-cloud and --map-points.
    /// A camera_info with plumb_bob distortion undistorts every image first (and the prior CSVs' points, taken as
    /// positions in the raw images); the outputs are then those of the undistorted, ideal pinhole camera.
    #[arg(long, value_name = "FILE")]
    intrinsics: Option<PathBuf>,
    /// --point-cloud: the frame of the points: camera (optical frame), or world (through the frames' poses; needs
    /// --poses, with --map-points or triangulation).
    #[arg(long, value_enum, default_value_t = CloudFrame::Camera)]
    cloud_frame: CloudFrame,
    /// --point-cloud: leave out points deeper than this (metres).
    #[arg(long, value_name = "METRES", value_parser = crate::counts::parse_positive_m)]
    max_depth: Option<f32>,
    /// --point-cloud: leave out points whose uncertainty σ is above this (metres).
    #[arg(long, value_name = "METRES", value_parser = crate::counts::parse_positive_m)]
    max_sigma: Option<f32>,
    /// Images per forward pass.
    #[arg(long, default_value_t = 1, value_parser = crate::counts::parse_count)]
    batch_size: usize,
    #[arg(long, value_name = "FILE.rrd", help = crate::recording::RERUN_HELP)]
    rerun: Option<PathBuf>,
    #[command(flatten)]
    compute: ComputeArgs,
}

/// Default of `--max-time-diff`: 20 ms, a fifth of a frame at 10 Hz (as `priors --map-points`).
const DEFAULT_MAX_TIME_DIFF_S: f64 = 0.02;

/// The frame of written point clouds.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloudFrame {
    /// The camera's optical frame (x right, y down, z forward).
    Camera,
    /// The world frame of the poses.
    World,
}

pub fn run(args: &Args) -> Result<()> {
    let device = args.compute.device()?;
    let index = input_index(args)?;
    let map_mode = args.map_points.is_some();
    only_with(
        "--point-cloud",
        args.point_cloud,
        &[("--max-depth", args.max_depth.is_some()), ("--max-sigma", args.max_sigma.is_some())],
    )?;
    if args.intrinsics.is_some() && args.no_priors && !args.point_cloud {
        bail!("--intrinsics with --no-priors is only used with --point-cloud");
    }
    // With a distortion (camera_info YAML, plumb_bob), every frame is undistorted before the network sees it.
    let (camera, distortion) = match &args.intrinsics {
        Some(path) => {
            let (k, d) = CameraIntrinsics::read_calibration(path)?;
            (Some(k), d)
        }
        None if args.point_cloud => bail!("--point-cloud needs --intrinsics FILE (JSON or ROS camera_info YAML)"),
        None => (None, None),
    };
    let triangulate = args.poses.is_some() && !map_mode;
    let stereo = args.stereo_right.is_some();
    only_with(
        "--poses",
        args.poses.is_some(),
        &[
            ("--timestamps", args.timestamps.is_some()),
            ("--max-time-diff", args.max_time_diff != DEFAULT_MAX_TIME_DIFF_S),
        ],
    )?;
    only_with("--poses without --map-points", triangulate, &[("--gap", args.gap.is_some())])?;
    let stereo_flags = [
        ("--focal-px", args.focal_px.is_some()),
        ("--baseline-m", args.baseline_m.is_some()),
        ("--doffs-px", args.doffs_px.is_some()),
        ("--max-row-diff", args.max_row_diff.is_some()),
    ];
    only_with("--stereo-right", stereo, &stereo_flags)?;
    let sources = [map_mode, triangulate, stereo, args.priors_dir.is_some(), args.no_priors];
    if sources.iter().filter(|&&on| on).count() > 1 {
        bail!("give one prior source: --priors-dir, --map-points, --poses, --stereo-right or --no-priors");
    }
    if (map_mode || triangulate) && args.intrinsics.is_none() {
        bail!("--map-points and --poses need --intrinsics FILE (JSON or ROS camera_info YAML)");
    }
    if stereo && distortion.is_some() {
        bail!("--stereo-right takes rectified pairs: the --intrinsics have a lens distortion");
    }
    let stems: Vec<String> = index.samples.iter().map(SampleFiles::stem).collect();
    let frame_poses = |poses: &Path| load_frame_poses(poses, &stems, args.timestamps.as_deref(), args.max_time_diff);
    let mut source = match (&args.map_points, &args.poses, &camera) {
        (Some(map), Some(poses), Some(k)) => SequenceSource::Map(load_map_priors(
            map,
            poses,
            *k,
            &stems,
            args.timestamps.as_deref(),
            args.max_time_diff,
        )?),
        (Some(_), None, _) => bail!("--map-points needs --poses FILE and --intrinsics FILE"),
        (None, Some(poses), Some(k)) => {
            let filter = TriangulationFilter::default();
            let method = Method::Ransac { threshold_px: DEFAULT_RANSAC_THRESHOLD_PX };
            let triangulator = SequenceTriangulator::new(*k, filter, method, args.seed, args.gap.unwrap_or(1));
            SequenceSource::Triangulate(triangulator, frame_poses(poses)?)
        }
        _ if stereo => {
            let (Some(focal_px), Some(baseline_m)) = (args.focal_px, args.baseline_m) else {
                bail!("--stereo-right needs --focal-px and --baseline-m");
            };
            let rig = StereoRig {
                focal_px,
                baseline_m,
                doffs_px: args.doffs_px.unwrap_or(0.0),
                max_row_diff_px: args.max_row_diff.unwrap_or(DEFAULT_MAX_ROW_DIFF_PX),
            };
            rig.check().map_err(|e| anyhow::anyhow!("--stereo-right: {e}"))?;
            SequenceSource::Stereo(rig, args.stereo_right.clone().unwrap_or_default())
        }
        (None, None, Some(k)) if distortion.is_some() => SequenceSource::Files(*k),
        _ => SequenceSource::Reference,
    };
    let point_cloud_camera = camera.filter(|_| args.point_cloud);
    only_with("--point-cloud", args.point_cloud, &[("--cloud-frame", args.cloud_frame == CloudFrame::World)])?;
    // Each frame's pose where the source has them, by its stem (stems are unique, checked by input_index).
    let known_poses: Option<std::collections::HashMap<String, Pose>> = match &source {
        SequenceSource::Map(map) => Some(stems.iter().cloned().zip(map.poses.iter().copied()).collect()),
        SequenceSource::Triangulate(_, poses) => Some(stems.iter().cloned().zip(poses.iter().copied()).collect()),
        _ => None,
    };
    // World-frame clouds need them.
    let cloud_poses = match args.cloud_frame {
        CloudFrame::Camera => None,
        CloudFrame::World if known_poses.is_some() => known_poses.as_ref(),
        CloudFrame::World => {
            bail!("--cloud-frame world needs the frames' poses: --poses (with --map-points or alone)")
        }
    };
    let mut recorder = Recorder::open(args.rerun.as_deref(), "uwdepth infer")?;
    let model = load_model(&crate::weights::resolve(args.weights.as_deref())?, &device, false)?;
    let options = LoadOptions { max_priors: args.max_priors, seed: args.seed, ..LoadOptions::default() };
    // Recordings show σ too.
    let uncertainty = args.uncertainty || args.point_cloud || args.rerun.is_some();
    let estimator = DepthEstimator::new(
        model,
        device,
        EstimatorOptions { load: options, uncertainty, fuse_priors: args.fuse_priors },
    );
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let run_start = Instant::now();
    let bar = progress::bar(index.samples.len(), "infer");
    // Three stages overlap: a loader thread decodes the next batch and builds its priors, this thread runs the
    // network, a writer thread encodes and writes the previous batch's outputs.
    let (done, failed, model_secs) = std::thread::scope(|scope| -> Result<(usize, usize, f64)> {
        let (load_tx, load_rx) = std::sync::mpsc::sync_channel::<Vec<Sample>>(1);
        let (write_tx, write_rx) = std::sync::mpsc::sync_channel::<(Vec<Sample>, Vec<DepthEstimate>, f64)>(1);
        let loader = scope.spawn(|| {
            let mut failed = 0usize;
            for (chunk_i, files) in index.samples.chunks(args.batch_size).enumerate() {
                let mut samples: Vec<Sample> = Vec::new();
                for (j, f) in files.iter().enumerate() {
                    let i = chunk_i * args.batch_size + j;
                    let loaded = match &mut source {
                        SequenceSource::Reference => load_for_inference(f, i, &options, args.no_priors),
                        other => load_sequence_frame(f, i, &options, distortion.as_ref(), other),
                    };
                    match loaded {
                        Ok(s) => samples.push(s),
                        Err(e) => {
                            progress::warn_skipped(&bar, f.stem(), e.as_ref());
                            failed += 1;
                            bar.inc(1);
                        }
                    }
                }
                if !samples.is_empty() && load_tx.send(samples).is_err() {
                    break; // the network stage stopped on an error
                }
            }
            drop(load_tx);
            failed
        });
        let writer = scope.spawn(|| -> Result<(usize, usize)> {
            let (mut done, mut not_finite) = (0usize, 0usize);
            for (samples, estimates, secs) in write_rx {
                for (sample, estimate) in samples.iter().zip(&estimates) {
                    let depth_m = &estimate.depth_m;
                    let bad = uwdepth_core::validity::count_non_finite(depth_m.as_slice());
                    if bad > 0 {
                        // Writers store invalid pixels as 0: a NaN prediction would be an all-zero map.
                        let why = format!("{bad} predicted pixel(s) are NaN or infinite; nothing written");
                        progress::warn(&bar, &format!("{}: skipped: {why}", sample.stem));
                        not_finite += 1;
                        bar.inc(1);
                        continue;
                    }
                    let pose = cloud_poses.and_then(|p| p.get(&sample.stem).copied());
                    let cloud = write_outputs(args, sample, estimate, point_cloud_camera.as_ref(), pose)?;
                    if let Some(recorder) = recorder.as_mut() {
                        recorder.log(&Frame {
                            index: done + not_finite,
                            camera,
                            pose: known_poses.as_ref().and_then(|p| p.get(&sample.stem).copied()),
                            depth_m: Some(depth_m),
                            sigma_m: estimate.sigma_m.as_ref(),
                            cloud: cloud.as_ref().map(recording::cloud),
                            ..network_inputs(&sample.stem, &sample.rgb, &sample.priors, &sample.prior_maps)
                        })?;
                    }
                    let (near_m, far_m) = depth_m.value_range();
                    let per_image_ms = 1e3 * secs / samples.len() as f64;
                    let line = format!(
                        "{}: {} priors, depth {near_m:.3}-{far_m:.3} m, {per_image_ms:.0} ms",
                        sample.stem,
                        sample.priors.len()
                    );
                    progress::info(&bar, &line);
                    done += 1;
                    bar.inc(1);
                }
            }
            Ok((done, not_finite))
        });
        let mut model_secs = 0.0f64;
        let mut result = Ok(());
        for samples in load_rx {
            let inputs: Vec<InputRef<'_>> = samples.iter().map(InputRef::from).collect();
            let start = Instant::now();
            let depth = estimator.estimate_inputs(&inputs).map_err(anyhow::Error::from);
            drop(inputs);
            let secs = start.elapsed().as_secs_f64();
            match depth {
                Ok(depth) => {
                    model_secs += secs;
                    if write_tx.send((samples, depth, secs)).is_err() {
                        break; // the writer stopped on an error, reported below
                    }
                }
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        drop(write_tx);
        let failed = loader.join().map_err(|_| anyhow::anyhow!("the image loader thread panicked"))?;
        let (done, not_finite) = writer.join().map_err(|_| anyhow::anyhow!("the output writer thread panicked"))??;
        result.map(|()| (done, failed + not_finite, model_secs))
    })?;
    bar.finish_and_clear();
    if let Some(recorder) = recorder {
        recorder.finish()?;
    }
    let fps = if model_secs > 0.0 { done as f64 / model_secs } else { 0.0 };
    let overall_fps = done as f64 / run_start.elapsed().as_secs_f64().max(1e-9);
    println!(
        "{done} image(s) written to {}, {failed} skipped; network {:.3} s per image ({fps:.2} FPS), \
         {overall_fps:.2} frames/s overall",
        args.out.display(),
        if done > 0 { model_secs / done as f64 } else { 0.0 }
    );
    if done == 0 {
        bail!("no image could be processed");
    }
    Ok(())
}

/// The samples to run, from --image, --dataset or --images.
fn input_index(args: &Args) -> Result<DatasetIndex> {
    only_with("--image", args.image.is_some(), &[("--priors", args.priors.is_some())])?;
    only_with("--images", args.images.is_some(), &[("--priors-dir", args.priors_dir.is_some())])?;
    let mut index = if let Some(image) = &args.image {
        if args.priors.is_none() && !args.no_priors {
            bail!("--image needs --priors CSV (or --no-priors for the RGB-only model)");
        }
        DatasetIndex {
            source_name: image.display().to_string(),
            samples: vec![SampleFiles { rgb: image.clone(), depth: None, features: args.priors.clone() }],
        }
    } else if let Some(csv) = &args.dataset {
        let mut index = read_index_csv(csv).with_context(|| format!("reading {}", csv.display()))?;
        for s in &mut index.samples {
            s.depth = None;
        }
        index
    } else if let Some(dir) = &args.images {
        folder_index(dir, args.priors_dir.as_deref().unwrap_or(dir))?
    } else {
        bail!("give one of --image FILE, --dataset CSV or --images DIR");
    };
    if args.no_priors && args.map_points.is_some() {
        bail!("--no-priors and --map-points exclude each other");
    }
    // Inline prior sources need no prior files.
    let inline = args.map_points.is_some() || args.poses.is_some() || args.stereo_right.is_some();
    if args.no_priors || inline {
        for s in &mut index.samples {
            s.features = None;
        }
    } else {
        let missing: Vec<String> =
            index.samples.iter().filter(|s| s.features.is_none()).map(|s| s.rgb.display().to_string()).collect();
        if !missing.is_empty() {
            bail!(
                "{} image(s) have no prior file (use --no-priors for the RGB-only model): {}",
                missing.len(),
                missing.join(", ")
            );
        }
    }
    index.check_files_exist()?;
    index.check_unique_stems()?;
    Ok(index)
}

/// Image files of a folder, sorted, with `<stem>_features.csv` from `priors_dir` where it exists.
fn folder_index(dir: &Path, priors_dir: &Path) -> Result<DatasetIndex> {
    let images = image_files(dir)?;
    if images.is_empty() {
        bail!("{}: no .tif/.tiff/.png/.jpg images", dir.display());
    }
    let samples = images
        .into_iter()
        .map(|rgb| {
            let csv = priors_dir.join(format!("{}_features.csv", file_stem(&rgb)));
            SampleFiles { rgb, depth: None, features: csv.is_file().then_some(csv) }
        })
        .collect();
    Ok(DatasetIndex { source_name: dir.display().to_string(), samples })
}

/// Where the frames' priors come from.
enum SequenceSource {
    /// The prior CSVs (or none), read by `load_sample` exactly as the reference's loader.
    Reference,
    /// The prior CSVs of a distorted camera: image and points are undistorted first.
    Files(CameraIntrinsics),
    /// Projected from a SLAM map into the ideal pinhole camera.
    Map(MapPriors),
    /// Triangulated with an earlier frame through the frames' poses.
    Triangulate(SequenceTriangulator, Vec<Pose>),
    /// By disparity with the same-named right image in the folder.
    Stereo(StereoRig, PathBuf),
}

/// A frame whose priors are not a CSV read as the reference reads it: the image (undistorted with a
/// distortion) and its priors from the source.
fn load_sequence_frame(
    files: &SampleFiles,
    index: usize,
    options: &LoadOptions,
    distortion: Option<&PlumbBob>,
    source: &mut SequenceSource,
) -> Result<Sample> {
    let original = read_rgb(&files.rgb)?;
    let size = (original.width(), original.height());
    let grid = (options.prior.width, options.prior.height);
    let camera = match source {
        SequenceSource::Files(k) => Some(*k),
        SequenceSource::Map(map) => Some(map.camera),
        SequenceSource::Triangulate(triangulator, _) => Some(*triangulator.camera()),
        SequenceSource::Reference | SequenceSource::Stereo(..) => None,
    };
    if let Some(k) = &camera {
        k.check_image_size(size.0, size.1, &files.rgb.display().to_string())?;
    }
    let image = match (distortion, &camera) {
        (Some(d), Some(k)) => undistort_image(&original, k, d)?,
        _ => original,
    };
    let (points, dropped): (Vec<SparsePoint>, usize) = match source {
        SequenceSource::Reference => bail!("the reference path reads its own frames"),
        // Without a prior file (--no-priors), the null prior.
        SequenceSource::Files(_) if files.features.is_none() => (Vec::new(), 0),
        SequenceSource::Files(k) => {
            let csv = files.features.as_ref().context("no prior file")?;
            let read = read_sparse_priors(csv)?;
            if read.points.is_empty() {
                bail!("no usable prior in {}", csv.display());
            }
            let points = match distortion {
                Some(d) => undistort_grid_points(&read.points, k, d, grid),
                None => read.points,
            };
            (points, read.dropped)
        }
        SequenceSource::Map(map) => {
            let (points, seen) = map.frame(index, grid).context("no pose for this frame")?;
            if points.is_empty() {
                bail!(
                    "no map point is visible ({} behind the camera, {} outside the image, {} hidden)",
                    seen.behind,
                    seen.outside,
                    seen.hidden
                );
            }
            (points.into_iter().map(|p| p.0).collect(), 0)
        }
        SequenceSource::Triangulate(triangulator, poses) => {
            let pose = poses.get(index).context("no pose for this frame")?;
            let points = triangulator.next_frame(&image, pose)?.context("no earlier frame to triangulate with")?;
            if points.is_empty() {
                bail!("no point could be triangulated");
            }
            (to_grid(&points, size, grid).into_iter().map(|p| p.0).collect(), 0)
        }
        SequenceSource::Stereo(rig, right_dir) => {
            let right_path = right_dir.join(files.rgb.file_name().unwrap_or_default());
            let right = read_rgb(&right_path).with_context(|| format!("right image {}", right_path.display()))?;
            let points = rig.points(&image, &right)?;
            if points.is_empty() {
                bail!("no stereo match gave a depth");
            }
            (to_grid(&points, size, grid).into_iter().map(|p| p.0).collect(), 0)
        }
    };
    let (rgb, priors, prior_maps) = network_input(&image, &points, index, options)?;
    Ok(Sample {
        stem: files.stem(),
        rgb,
        original_size: size,
        target: None,
        priors,
        dropped_priors: dropped,
        prior_maps,
    })
}

fn load_for_inference(files: &SampleFiles, index: usize, options: &LoadOptions, no_priors: bool) -> Result<Sample> {
    let sample = load_sample(files, index, options)?;
    if !no_priors && sample.prior_maps.is_null() {
        bail!("no usable prior in {}", files.features.as_ref().map_or("-".into(), |p| p.display().to_string()));
    }
    Ok(sample)
}

fn write_outputs(
    args: &Args,
    sample: &Sample,
    estimate: &DepthEstimate,
    camera: Option<&CameraIntrinsics>,
    pose: Option<Pose>,
) -> Result<Option<PointCloud>> {
    let format = DepthFormat::from(args.format);
    let stem = &sample.stem;
    let depth_m = &estimate.depth_m;
    write_depth(&args.out.join(format!("{stem}_depth.{}", format.extension())), depth_m, format)?;
    let heat = heatmap(depth_m, Colormap::InfernoR, Normalisation::MinMax)?;
    write_rgb_png(&args.out.join(format!("{stem}_heatmap.png")), &heat)?;
    if args.side_by_side {
        write_rgb_png(&args.out.join(format!("{stem}_rgb_heatmap.png")), &side_by_side(&sample.rgb, &heat)?)?;
    }
    if args.full_res {
        let full = estimate.depth_at_camera_m()?;
        write_depth(&args.out.join(format!("{stem}_depth_full.{}", format.extension())), &full, format)?;
    }
    if let (true, Some(sigma_m)) = (args.uncertainty, &estimate.sigma_m) {
        write_depth(&args.out.join(format!("{stem}_sigma.{}", format.extension())), sigma_m, format)?;
        let heat = heatmap(sigma_m, Colormap::Inferno, Normalisation::MinMax)?;
        write_rgb_png(&args.out.join(format!("{stem}_sigma_heatmap.png")), &heat)?;
    }
    if let Some(k) = camera {
        let (w, h) = sample.original_size;
        k.check_image_size(w, h, &sample.stem)?;
        // Colours from the network's input image: the same rays through the intrinsics resized to it.
        let k_input = k.resized(sample.rgb.width(), sample.rgb.height());
        let options = CloudOptions { max_depth_m: args.max_depth, max_sigma_m: args.max_sigma, pose };
        let cloud = uwdepth_pipeline::unproject(depth_m, estimate.sigma_m.as_ref(), &sample.rgb, &k_input, &options)?;
        cloud.write_ply(&args.out.join(format!("{stem}.ply")))?;
        return Ok(Some(cloud));
    }
    Ok(None)
}

/// Padding of the side-by-side image, like torchvision's `make_grid` (2 px, black).
const GRID_PADDING: usize = 2;

/// The RGB input and the heatmap (nearest-upsampled to the RGB size) side by side, as the reference's
/// `{idx}_rgb_heatmap.png` lays them out.
fn side_by_side(rgb: &RgbImage, heat: &RgbImage) -> Result<RgbImage> {
    let (w, h) = (rgb.width(), rgb.height());
    let heat_up = if (heat.width(), heat.height()) == (w, h) {
        heat.clone()
    } else {
        let cols = pillow::nearest_indices(heat.width(), w);
        let rows = pillow::nearest_indices(heat.height(), h);
        let mut data = Vec::with_capacity(w * h * 3);
        for &r in &rows {
            for &c in &cols {
                data.extend(heat.pixel(r, c).unwrap_or([0; 3]));
            }
        }
        RgbImage::new(w, h, data)?
    };
    let (out_w, out_h) = (2 * w + 3 * GRID_PADDING, h + 2 * GRID_PADDING);
    let mut out = vec![0u8; out_w * out_h * 3];
    for (k, img) in [rgb, &heat_up].into_iter().enumerate() {
        let x0 = GRID_PADDING + k * (w + GRID_PADDING);
        for row in 0..h {
            let dst = ((row + GRID_PADDING) * out_w + x0) * 3;
            out[dst..dst + w * 3].copy_from_slice(&img.as_raw()[row * w * 3..(row + 1) * w * 3]);
        }
    }
    Ok(RgbImage::new(out_w, out_h, out)?)
}
