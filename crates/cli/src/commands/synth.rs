//! `uwdepth synth`: render a synthetic underwater sequence with exact depth, poses and intrinsics.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use uwdepth_core::io::atomic::write_bytes_atomic;
use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::rgb::{read_rgb, write_rgb_png};
use uwdepth_core::validity::is_valid_depth;
use uwdepth_core::{Pose, RgbImage};
use uwdepth_data::SampleFiles;
use uwdepth_sparse::SelectOptions;
use uwdepth_synth::render::{Caustics, Lights};
use uwdepth_synth::scene::{DEFAULT_GRID_SPACING_M, DEFAULT_WATER_DEPTH_M};
use uwdepth_synth::sequence::{Compression, DEPTH_SUFFIX, FEATURES_SUFFIX, frame_stem};
use uwdepth_synth::trajectory::{DEFAULT_RATE_HZ, DEFAULT_SPEED_MPS};
use uwdepth_synth::{
    CameraIntrinsics, Motion, RenderConfig, SceneConfig, SceneKind, SequenceConfig, Water, write_sequence,
};
use uwdepth_viz::{Colormap, Normalisation, heatmap};

use crate::commands::priors;
use crate::input::file_stem;
use crate::progress;
use crate::recording::{self, Recorder, network_inputs};
use uwdepth_rerun::Frame;

/// The water type when `--water` is not given.
const DEFAULT_WATER: &str = "jerlov-iii";

/// Arguments of `uwdepth synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene preset: seafloor (sand, ripples, boulders), structures (Red Sea-like cubes, pyramids, tables,
    /// pipes), pier (pillar rows), canyon (rock walls, boulders).
    #[arg(long, default_value = "structures", value_parser = clap::builder::PossibleValuesParser::new(SceneKind::NAMES))]
    scene: String,
    /// Number of frames.
    #[arg(long, default_value_t = 100)]
    frames: usize,
    /// Seed of the scene, trajectory, noise and priors: the same seed writes identical files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder (one FLSea location: imgs/, depth/, features/, dataset.csv, poses.txt, intrinsics.json).
    #[arg(long)]
    out: PathBuf,
    /// Write into a folder that already holds files.
    #[arg(long)]
    overwrite: bool,
    /// Camera motion: forward-looking transect or downward-looking lawnmower lanes.
    #[arg(long, value_enum, default_value_t = MotionArg::Forward)]
    motion: MotionArg,
    /// Image size WIDTHxHEIGHT.
    #[arg(long, default_value = "968x608", value_parser = parse_size)]
    size: (usize, usize),
    /// Horizontal field of view in degrees (square pixels, centred principal point).
    #[arg(long, allow_negative_numbers = true, default_value_t = uwdepth_core::camera::DEFAULT_HFOV_DEG)]
    hfov: f64,
    /// Water type: jerlov-i, jerlov-iii (default), coastal-1c, coastal-5c, coastal-9c.
    #[arg(long)]
    water: Option<String>,
    /// Mean seafloor depth below the surface (m): sets how much downwelling light is left.
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_WATER_DEPTH_M)]
    water_depth: f64,
    /// Range (m) beyond which rays see open water (depth 0).
    #[arg(long, allow_negative_numbers = true, default_value_t = 20.0)]
    max_range: f64,
    /// Height-field vertex spacing (m).
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_GRID_SPACING_M)]
    grid_spacing: f64,
    /// Sparse priors per frame sampled from the rendered depth (0: no prior files; with --prior-source random).
    #[arg(long, default_value_t = 400)]
    priors: usize,
    /// Where the priors come from: random pixels of the rendered depth (--priors per frame), or sift: the
    /// reference extractor run on the rendered frames (`uwdepth priors`: SIFT grid, matching with the previous
    /// frame, LMedS inliers, depth read from the rendered depth), so the points sit where real priors would.
    #[arg(long, value_enum, default_value_t = PriorSourceArg::Random)]
    prior_source: PriorSourceArg,
    /// Relative (log-normal) noise of the prior depths, e.g. 0.02 for 2 %.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    prior_noise: f64,
    /// World points sampled per frame from the rendered surfaces, written to `map_points.csv` (`x,y,z`, metres,
    /// the poses' world frame): a SLAM-like map for `uwdepth priors --map-points` (0: no map; at most 10000).
    #[arg(long, default_value_t = 0, value_parser = parse_map_points)]
    map_points: usize,
    /// Also write the sequence as a ROS 2 bag (MCAP) for `uwdepth bag`: rgb8 images on /camera/image_raw,
    /// /camera/camera_info, the frames' priors as a PointCloud2 in the optical frame on /slam/points and the
    /// camera poses (map frame) on /slam/camera_pose, stamped with the frames' times.
    #[arg(long, value_name = "FILE")]
    bag: Option<PathBuf>,
    #[arg(long, value_name = "FILE.rrd", help = crate::recording::RERUN_HELP)]
    rerun: Option<PathBuf>,
    /// Vehicle lamps beside the camera.
    #[arg(long)]
    lights: bool,
    /// Sunlight caustics on the seafloor.
    #[arg(long)]
    caustics: bool,
    /// No sensor noise.
    #[arg(long)]
    no_sensor_noise: bool,
    /// Vignetting strength (0 = none).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.3)]
    vignetting: f64,
    /// Optical blur sigma in pixels (0 = none).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.5)]
    blur: f64,
    /// Fixed exposure gain (default: automatic from the first frame, then fixed for the sequence).
    #[arg(long, allow_negative_numbers = true)]
    exposure: Option<f64>,
    /// Vehicle speed (m/s).
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_SPEED_MPS)]
    speed: f64,
    /// Frame rate (Hz).
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_RATE_HZ)]
    rate: f64,
    /// TIFF compression: deflate (fast, small), lzw (FLSea's, slower to write), none.
    #[arg(long, value_enum, default_value_t = CompressionArg::Deflate)]
    compression: CompressionArg,
    /// Also write preview/<frame>.png (the image beside its depth, open water grey) for every N-th frame
    /// (0: none).
    #[arg(long, default_value_t = 0)]
    preview_every: usize,
    /// CPU threads (default: all cores; at most 4 per core).
    #[arg(long, value_parser = crate::compute::parse_threads)]
    threads: Option<usize>,
}

/// `--compression` values.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum CompressionArg {
    /// Deflate, fastest level.
    Deflate,
    /// LZW with the horizontal predictor for RGB, as FLSea.
    Lzw,
    /// Uncompressed.
    None,
}

/// `--prior-source` values.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PriorSourceArg {
    /// Pixels of the rendered depth drawn at random (seeded).
    Random,
    /// The reference extractor on the rendered frames.
    Sift,
}

/// `--motion` values.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionArg {
    /// Forward-looking, pitched 10-40° down, smooth yaw.
    Forward,
    /// Downward-looking lawnmower lanes.
    Lanes,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or("expected WIDTHxHEIGHT, e.g. 968x608")?;
    let w: usize = w.trim().parse().map_err(|_| format!("bad width {w:?}"))?;
    let h: usize = h.trim().parse().map_err(|_| format!("bad height {h:?}"))?;
    if !(2..=16384).contains(&w) || !(2..=16384).contains(&h) {
        return Err(format!("need 2..16384 pixels per side, got {w}x{h}"));
    }
    Ok((w, h))
}

/// Runs `uwdepth synth`.
pub fn run(args: &Args) -> Result<()> {
    crate::compute::set_threads(args.threads)?;
    let kind = SceneKind::from_name(&args.scene)?;
    let water_name = args.water.clone().unwrap_or_else(|| DEFAULT_WATER.into());
    if !(0.0..=1.0).contains(&args.prior_noise) {
        bail!("--prior-noise {} is outside 0..=1", args.prior_noise);
    }
    if args.prior_source == PriorSourceArg::Sift && args.prior_noise > 0.0 {
        bail!("--prior-noise applies to --prior-source random; the extractor reads the exact rendered depth");
    }
    if let Some(g) = args.exposure
        && !(g.is_finite() && g > 0.0)
    {
        bail!("--exposure {g} must be a positive number");
    }
    let mut render = RenderConfig::new(Water::preset(&water_name)?);
    render.max_range_m = args.max_range;
    render.caustics = args.caustics.then(Caustics::default);
    render.lights = args.lights.then(Lights::default);
    if args.no_sensor_noise {
        render.noise = None;
    }
    render.vignetting = args.vignetting;
    render.blur_sigma_px = args.blur;
    let config = SequenceConfig {
        scene: SceneConfig {
            kind,
            seed: args.seed,
            water_depth_m: args.water_depth,
            grid_spacing_m: args.grid_spacing,
            max_range_m: args.max_range,
        },
        motion: match args.motion {
            MotionArg::Forward => Motion::Forward,
            MotionArg::Lanes => Motion::Lanes,
        },
        frames: args.frames,
        speed_mps: args.speed,
        rate_hz: args.rate,
        intrinsics: CameraIntrinsics::from_hfov(args.size.0, args.size.1, args.hfov)?,
        render,
        priors_per_frame: if args.prior_source == PriorSourceArg::Random { args.priors } else { 0 },
        prior_noise: args.prior_noise,
        map_points_per_frame: args.map_points,
        exposure: args.exposure,
        seed: args.seed,
        compression: match args.compression {
            CompressionArg::Lzw => Compression::Lzw,
            CompressionArg::Deflate => Compression::Deflate,
            CompressionArg::None => Compression::None,
        },
    };
    check_out_dir(&args.out, args.overwrite)?;
    let recorder = Recorder::open(args.rerun.as_deref(), "uwdepth synth")?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let start = Instant::now();
    let bar = progress::bar(args.frames, "rendering");
    let mut preview_failure = None;
    let summary = write_sequence(&config, &args.out, |frame| {
        bar.inc(1);
        if args.preview_every > 0 && frame % args.preview_every == 0 && preview_failure.is_none() {
            preview_failure = write_preview(&args.out, frame).err();
        }
    })
    .with_context(|| format!("writing the sequence into {}", args.out.display()))?;
    bar.finish_and_clear();
    if let Some(e) = preview_failure {
        return Err(e.context("writing a preview"));
    }
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "{} frames of {}x{} ({} scene, {} water, {:?} motion) in {:.1} s: {:.2} frames/s",
        summary.frames,
        args.size.0,
        args.size.1,
        args.scene,
        water_name,
        args.motion,
        seconds,
        summary.frames as f64 / seconds
    );
    println!(
        "depth {:.2}..{:.2} m, {:.1} % of pixels with depth on average, exposure gain {:.3}",
        summary.depth_range_m.0,
        summary.depth_range_m.1,
        100.0 * summary.mean_valid_fraction,
        summary.exposure
    );
    if args.prior_source == PriorSourceArg::Sift {
        add_extracted_priors(&args.out, &summary.index)?;
    }
    println!("index: {}", summary.index.display());
    if let Some(bag) = &args.bag {
        let frames = write_bag(&args.out, &summary.index, &config.intrinsics, bag)?;
        println!("bag: {} ({frames} frames)", bag.display());
    }
    if let Some(recorder) = recorder {
        record_sequence(recorder, &args.out, &summary.index, &config.intrinsics)?;
    }
    Ok(())
}

/// The written sequence as the network sees it, into a recording: each frame's image (640x480), priors, S1/S2,
/// its exact depth at the prior grid (320x240) with a coloured cloud of it in the world frame, and its pose.
fn record_sequence(mut recorder: Recorder, out: &Path, index: &Path, camera: &CameraIntrinsics) -> Result<()> {
    let frames = written_frames(out, index)?;
    let options = uwdepth_data::LoadOptions::default();
    let bar = progress::bar(frames.len(), "recording");
    for (i, (files, _, pose)) in frames.iter().enumerate() {
        let sample = uwdepth_data::load_sample(files, i, &options)?;
        let depth_m = sample.target.as_ref().map(|t| t.masked_depth_m());
        let k_input = camera.resized(sample.rgb.width(), sample.rgb.height());
        let cloud_options = uwdepth_pipeline::CloudOptions { pose: Some(*pose), ..Default::default() };
        let cloud = depth_m
            .as_ref()
            .map(|d| uwdepth_pipeline::unproject(d, None, &sample.rgb, &k_input, &cloud_options))
            .transpose()?;
        let frame = Frame {
            index: i,
            camera: Some(*camera),
            pose: Some(*pose),
            depth_m: depth_m.as_ref(),
            cloud: cloud.as_ref().map(recording::cloud),
            ..network_inputs(&sample.stem, &sample.rgb, &sample.priors, &sample.prior_maps)
        };
        recorder.log(&frame)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    recorder.finish()?;
    Ok(())
}

/// The written sequence's frames (from its index), each with its time (seconds) and camera-to-world pose.
fn written_frames(out: &Path, index: &Path) -> Result<Vec<(SampleFiles, f64, Pose)>> {
    let samples = uwdepth_data::index::read_index_csv(index)?.samples;
    let poses = uwdepth_synth::sequence::read_tum_poses(&out.join("poses.txt"))?;
    if poses.len() != samples.len() {
        bail!("{} poses for {} frames in {}", poses.len(), samples.len(), out.display());
    }
    Ok(samples.into_iter().zip(poses).map(|(files, (time_s, pose))| (files, time_s, pose)).collect())
}

/// The written sequence (index, priors, poses) as a ROS 2 bag; returns the frames written.
fn write_bag(out: &Path, index: &Path, camera: &CameraIntrinsics, bag: &Path) -> Result<usize> {
    use uwdepth_ros::msg::Time;
    use uwdepth_ros::sequence::{SequenceFrame, SequenceTopics, write_frame};
    let frames = written_frames(out, index)?;
    let topics = SequenceTopics::default();
    let mut writer = uwdepth_ros::BagWriter::create(bag)?;
    for (sample, time_s, pose) in &frames {
        let image = read_rgb(&sample.rgb)?;
        let grid = match &sample.features {
            Some(csv) => uwdepth_core::io::prior_csv::read_sparse_priors(csv)?.points,
            None => Vec::new(),
        };
        let grid_size = (uwdepth_synth::priors::PRIOR_GRID_COLS, uwdepth_synth::priors::PRIOR_GRID_ROWS);
        let priors_xyz = uwdepth_ros::sequence::grid_priors_in_optical_frame(&grid, camera, grid_size);
        let stamp = Time::from_nanos((time_s * 1e9).round() as i64).context("a frame time beyond 2038")?;
        let frame = SequenceFrame { stamp, image: &image, camera, priors_xyz: &priors_xyz, pose: Some(pose) };
        write_frame(&mut writer, &topics, &frame)?;
    }
    writer.finish()?;
    Ok(frames.len())
}

/// `--prior-source sift`: the reference extractor over the written frames into `features/`, and the index's
/// features column filled in for every frame that got a file.
fn add_extracted_priors(out: &Path, index: &Path) -> Result<()> {
    let frames = priors::folder_frames(&out.join("imgs"), &out.join("depth"), Some(&out.join("features")))?;
    priors::run_ground_truth(&frames, true, &SelectOptions::default())?;
    let text = std::fs::read_to_string(index).with_context(|| format!("reading {}", index.display()))?;
    let mut rewritten = String::with_capacity(text.len() * 2);
    for line in text.lines() {
        let mut fields: Vec<String> = line.split(',').map(str::to_string).collect();
        let features = format!("features/{}{FEATURES_SUFFIX}", file_stem(Path::new(&fields[0])));
        if fields.len() == 3 && out.join(&features).exists() {
            fields[2] = features;
        }
        rewritten += &fields.join(",");
        rewritten.push('\n');
    }
    write_bytes_atomic(index, rewritten.as_bytes())?;
    Ok(())
}

/// Grey for pixels without depth (open water) in previews.
const OPEN_WATER_GREY: [u8; 3] = [128, 128, 128];

/// `preview/<stem>.png`: the written image beside its depth (inferno_r over the frame's depth range).
fn write_preview(out: &Path, frame: usize) -> Result<()> {
    let stem = frame_stem(frame);
    let rgb = read_rgb(&out.join("imgs").join(format!("{stem}.tiff")))?;
    let depth = read_depth(&out.join("depth").join(format!("{stem}{DEPTH_SUFFIX}")))?;
    let valid = depth.as_slice().iter().copied().filter(|&d| is_valid_depth(d));
    let (near_m, far_m) = valid.fold((f32::INFINITY, 0.0f32), |(lo, hi), d| (lo.min(d), hi.max(d)));
    let norm = if far_m > near_m { Normalisation::Fixed { near_m, far_m } } else { Normalisation::MinMax };
    let colours = heatmap(&depth, Colormap::InfernoR, norm)?;
    let (w, h) = (rgb.width(), rgb.height());
    let mut data = Vec::with_capacity(w * h * 6);
    for row in 0..h {
        data.extend_from_slice(&rgb.as_raw()[row * w * 3..(row + 1) * w * 3]);
        for col in 0..w {
            let valid = is_valid_depth(depth.as_slice()[row * w + col]);
            let i = (row * w + col) * 3;
            data.extend_from_slice(if valid { &colours.as_raw()[i..i + 3] } else { &OPEN_WATER_GREY });
        }
    }
    let dir = out.join("preview");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    write_rgb_png(&dir.join(format!("{stem}.png")), &RgbImage::new(2 * w, h, data)?)?;
    Ok(())
}

/// Refuses to mix a new sequence into a folder with other files, unless asked to.
fn check_out_dir(out: &std::path::Path, overwrite: bool) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        bail!("--out {} exists and is not a folder", out.display());
    }
    let busy = std::fs::read_dir(out).with_context(|| format!("reading {}", out.display()))?.next().is_some();
    if busy && !overwrite {
        bail!("--out {} already holds files; pass --overwrite to write into it anyway", out.display());
    }
    Ok(())
}

/// The most map points per frame `--map-points` takes (the map is held in memory until it is written).
const MAX_MAP_POINTS_PER_FRAME: usize = 10_000;

fn parse_map_points(value: &str) -> std::result::Result<usize, String> {
    crate::counts::whole_number_in(value, 0..=MAX_MAP_POINTS_PER_FRAME)
        .ok_or_else(|| format!("expected a whole number of points per frame from 0 to {MAX_MAP_POINTS_PER_FRAME}"))
}
