//! `uwdepth ros2` (cargo feature `ros2`): the live node: camera, camera info and SLAM priors in; depth, σ and
//! clouds out.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use uwdepth_core::camera::CameraIntrinsics;
use uwdepth_data::LoadOptions;
use uwdepth_dense_priors::DEFAULT_MAX_PRIORS;
use uwdepth_pipeline::ros_frame::{FrameOptions, FrameResult};
use uwdepth_pipeline::{CloudOptions, DepthEstimator, EstimatorOptions};
use uwdepth_ros2::{NodeOptions, run_node};

use crate::compute::{ComputeArgs, load_model};

/// Arguments of `uwdepth ros2`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// UDFNet weights: the authors' `.pth` or a `.safetensors` export;
    /// default: the default model (`$UWDEPTH_MODEL`, then the places `docs/cli.md` lists).
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// Node name.
    #[arg(long, default_value = "uwdepth")]
    node_name: String,
    /// Node namespace.
    #[arg(long, default_value = "/")]
    namespace: String,
    /// DDS domain (as ROS_DOMAIN_ID, 0 to 232).
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0, value_parser = clap::value_parser!(u16).range(0..=MAX_DOMAIN_ID))]
    domain_id: u16,
    /// Image topic (sensor_msgs/Image; with --compressed, CompressedImage).
    #[arg(long, value_name = "TOPIC", default_value = "/camera/image_raw")]
    image_topic: String,
    /// The image topic carries sensor_msgs/CompressedImage (jpeg, png).
    #[arg(long)]
    compressed: bool,
    /// sensor_msgs/CameraInfo topic.
    #[arg(long, value_name = "TOPIC", default_value = "/camera/camera_info")]
    camera_info_topic: String,
    /// Camera intrinsics (our JSON or a camera_info YAML) instead of the CameraInfo topic.
    #[arg(long, value_name = "FILE")]
    intrinsics: Option<PathBuf>,
    /// sensor_msgs/PointCloud2 topic of sparse priors (x, y, z).
    #[arg(long, value_name = "TOPIC", default_value = "/slam/points")]
    priors_topic: String,
    /// Run without priors (no prior subscription).
    #[arg(long)]
    no_priors: bool,
    /// geometry_msgs/PoseStamped topic of the camera in the priors' frame (for map-frame priors).
    #[arg(long, value_name = "TOPIC")]
    pose_topic: Option<String>,
    #[command(flatten)]
    outputs: crate::commands::bag::OutputTopicArgs,
    /// Do not publish point clouds.
    #[arg(long)]
    no_cloud: bool,
    /// Header stamps match within this (seconds).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.01, value_parser = crate::commands::bag::parse_seconds)]
    max_stamp_diff: f64,
    /// How long an image waits for its priors (seconds).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.1, value_parser = crate::commands::bag::parse_seconds)]
    wait: f64,
    /// Stop after this many frames with depth (default: run until Ctrl-C).
    #[arg(long, value_parser = crate::counts::parse_count)]
    max_frames: Option<usize>,
    /// At most this many priors per image (seeded subset).
    #[arg(long, default_value_t = DEFAULT_MAX_PRIORS, value_parser = crate::counts::parse_count)]
    max_priors: usize,
    #[arg(long, help = super::FUSE_PRIORS_HELP)]
    fuse_priors: bool,
    #[command(flatten)]
    compute: ComputeArgs,
}

/// The largest DDS domain id ROS 2 allows (its port mapping ends there).
const MAX_DOMAIN_ID: i64 = 232;

/// Seconds between status lines.
const STATUS_EVERY: Duration = Duration::from_secs(5);

/// Runs the node until Ctrl-C or --max-frames.
pub fn run(args: &Args) -> Result<()> {
    let device = args.compute.device()?;
    let intrinsics = args.intrinsics.as_deref().map(CameraIntrinsics::read_calibration).transpose()?;
    let options = NodeOptions {
        node_name: args.node_name.clone(),
        namespace: args.namespace.clone(),
        domain_id: args.domain_id,
        image: args.image_topic.clone(),
        compressed: args.compressed,
        camera_info: intrinsics.is_none().then(|| args.camera_info_topic.clone()),
        priors: (!args.no_priors).then(|| args.priors_topic.clone()),
        pose: args.pose_topic.clone(),
        outputs: args.outputs.topics(),
        frame: FrameOptions {
            max_stamp_diff_ns: crate::commands::bag::nanos(args.max_stamp_diff),
            intrinsics,
            cloud: (!args.no_cloud).then(CloudOptions::default),
            ..FrameOptions::default()
        },
        wait_for_priors: Duration::from_secs_f64(args.wait),
        max_frames: args.max_frames,
    };
    let model = load_model(&crate::weights::resolve(args.weights.as_deref())?, &device, false)?;
    let load = LoadOptions { max_priors: args.max_priors, ..LoadOptions::default() };
    let estimator =
        DepthEstimator::new(model, device, EstimatorOptions { load, uncertainty: true, fuse_priors: args.fuse_priors });
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)).context("installing the Ctrl-C handler")?;
    let out = &options.outputs;
    println!(
        "uwdepth node {}/{} on {} → {}, {}, {}; Ctrl-C stops it",
        args.namespace.trim_end_matches('/'),
        args.node_name,
        args.image_topic,
        out.depth,
        out.sigma,
        out.cloud
    );
    let start = Instant::now();
    let mut last_status = Instant::now();
    let report = run_node(&estimator, &options, &stop, |report, result| {
        if let FrameResult::Skipped(reason) = result {
            eprintln!("warning: skipped a frame: {reason}");
        }
        if last_status.elapsed() >= STATUS_EVERY {
            last_status = Instant::now();
            println!(
                "{} images received, {} with depth ({:.2} frames/s), {} dropped (the network was busy)",
                report.received,
                report.counts.written,
                report.counts.written as f64 / start.elapsed().as_secs_f64(),
                report.dropped
            );
        }
    })?;
    println!(
        "stopped: {} images received, {} with depth, {} dropped, {} without priors, {} skipped",
        report.received,
        report.counts.written,
        report.dropped,
        report.counts.without_priors,
        report.counts.bad_images + report.counts.without_camera_info + report.counts.without_pose
    );
    Ok(())
}
