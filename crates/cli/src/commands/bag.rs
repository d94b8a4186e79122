//! `uwdepth bag`: depth for every image of a ROS 2 bag (MCAP), written as a new bag; `--list` prints a bag's
//! topics.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use uwdepth_core::camera::CameraIntrinsics;
use uwdepth_data::LoadOptions;
use uwdepth_dense_priors::DEFAULT_MAX_PRIORS;
use uwdepth_pipeline::bag::{
    BagOptions, FrameEvent, FrameOutcome, InputTopics, OutputTopics, process_bag, resolve_topics,
};
use uwdepth_pipeline::ros_frame::{FrameDetails, FrameOptions};
use uwdepth_pipeline::{CloudOptions, DepthEstimator, EstimatorOptions};
use uwdepth_ros::list_topics;

use crate::compute::{ComputeArgs, load_model};
use crate::progress;
use crate::recording::{self, Recorder, network_inputs};
use uwdepth_rerun::Frame;

/// Arguments of `uwdepth bag`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The input bag (MCAP: `ros2 bag record -s mcap`, the default storage since Iron).
    #[arg(long = "in", value_name = "BAG")]
    input: PathBuf,
    /// Print the bag's topics, types and message counts, and stop.
    #[arg(long)]
    list: bool,
    /// The output bag (MCAP, written atomically).
    #[arg(long, value_name = "BAG", required_unless_present = "list")]
    out: Option<PathBuf>,
    /// UDFNet weights: the authors' `.pth` or a `.safetensors` export;
    /// default: the default model (`$UWDEPTH_MODEL`, then the places `docs/cli.md` lists).
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// Image topic (sensor_msgs/Image: rgb8, bgr8, rgba8, bgra8, mono8, bayer_*8; or CompressedImage: jpeg,
    /// png) [default: the bag's only one].
    #[arg(long, value_name = "TOPIC")]
    image_topic: Option<String>,
    /// sensor_msgs/CameraInfo topic [default: the bag's only one].
    #[arg(long, value_name = "TOPIC")]
    camera_info_topic: Option<String>,
    /// sensor_msgs/PointCloud2 topic of sparse priors (x, y, z; in the camera's optical frame, or in another frame
    /// with --pose-topic) [default: the bag's only one; none: no priors].
    #[arg(long, value_name = "TOPIC")]
    priors_topic: Option<String>,
    /// geometry_msgs/PoseStamped topic: the camera's pose in the priors' frame [default: the bag's only one].
    #[arg(long, value_name = "TOPIC")]
    pose_topic: Option<String>,
    #[command(flatten)]
    outputs: OutputTopicArgs,
    /// Do not write σ.
    #[arg(long)]
    no_sigma: bool,
    /// Do not write point clouds.
    #[arg(long)]
    no_cloud: bool,
    /// Camera intrinsics (our JSON or a camera_info YAML) instead of the bag's CameraInfo.
    #[arg(long, value_name = "FILE")]
    intrinsics: Option<PathBuf>,
    /// Header stamps match within this (seconds).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.01, value_parser = parse_seconds)]
    max_stamp_diff: f64,
    /// How long (bag time, seconds) an image waits for its priors to be recorded.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0, value_parser = parse_seconds)]
    wait: f64,
    /// Point clouds: leave out points deeper than this (metres).
    #[arg(long, value_name = "METRES", value_parser = crate::counts::parse_positive_m)]
    max_depth: Option<f32>,
    /// Point clouds: leave out points whose σ is above this (metres).
    #[arg(long, value_name = "METRES", value_parser = crate::counts::parse_positive_m)]
    max_sigma: Option<f32>,
    /// At most this many priors per image (seeded subset).
    #[arg(long, default_value_t = DEFAULT_MAX_PRIORS, value_parser = crate::counts::parse_count)]
    max_priors: usize,
    #[arg(long, help = super::FUSE_PRIORS_HELP)]
    fuse_priors: bool,
    #[arg(long, value_name = "FILE.rrd", help = crate::recording::RERUN_HELP)]
    rerun: Option<PathBuf>,
    #[command(flatten)]
    compute: ComputeArgs,
}

/// The output topics of `bag` and `ros2`.
#[derive(clap::Args, Debug)]
pub struct OutputTopicArgs {
    /// Output depth topic (sensor_msgs/Image 32FC1, metres, NaN where there is none).
    #[arg(long, value_name = "TOPIC", default_value = "/uwdepth/depth")]
    depth_topic: String,
    /// Output σ topic (32FC1, metres).
    #[arg(long, value_name = "TOPIC", default_value = "/uwdepth/depth_sigma")]
    sigma_topic: String,
    /// Output point cloud topic (PointCloud2: x, y, z, rgb, sigma in the camera's optical frame).
    #[arg(long, value_name = "TOPIC", default_value = "/uwdepth/points")]
    cloud_topic: String,
}

impl OutputTopicArgs {
    /// The topics.
    pub fn topics(&self) -> OutputTopics {
        OutputTopics {
            depth: self.depth_topic.clone(),
            sigma: self.sigma_topic.clone(),
            cloud: self.cloud_topic.clone(),
        }
    }
}

/// The longest stamp tolerance or wait (seconds): an hour.
const MAX_SECONDS: f64 = 3600.0;

/// Parses seconds from 0 to an hour (`--max-stamp-diff`, `--wait`).
pub fn parse_seconds(value: &str) -> std::result::Result<f64, String> {
    match value.trim().parse::<f64>() {
        Ok(v) if (0.0..=MAX_SECONDS).contains(&v) => Ok(v),
        _ => Err(format!("expected seconds from 0 to {MAX_SECONDS}")),
    }
}

/// Seconds as nanoseconds.
pub fn nanos(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

/// Runs `uwdepth bag`.
pub fn run(args: &Args) -> Result<()> {
    if args.list {
        let topics = list_topics(&args.input)?;
        println!("{:<40} {:<34} {:>9}", "topic", "type", "messages");
        for t in &topics {
            println!("{:<40} {:<34} {:>9}", t.topic, t.type_name, t.messages);
        }
        return Ok(());
    }
    let Some(out) = &args.out else {
        bail!("--out is needed unless --list");
    };
    let weights = &crate::weights::resolve(args.weights.as_deref())?;
    if out == &args.input {
        bail!("--out {} is the input bag: give another file", out.display());
    }
    let device = args.compute.device()?;
    let intrinsics = match &args.intrinsics {
        Some(path) => Some(CameraIntrinsics::read_calibration(path)?),
        None => None,
    };
    let options = BagOptions {
        inputs: InputTopics {
            image: args.image_topic.clone(),
            camera_info: args.camera_info_topic.clone(),
            priors: args.priors_topic.clone(),
            pose: args.pose_topic.clone(),
        },
        outputs: args.outputs.topics(),
        wait_ns: nanos(args.wait),
        frame: FrameOptions {
            max_stamp_diff_ns: nanos(args.max_stamp_diff),
            intrinsics,
            sigma: !args.no_sigma,
            cloud: (!args.no_cloud).then_some(CloudOptions {
                max_depth_m: args.max_depth,
                max_sigma_m: args.max_sigma,
                pose: None,
            }),
            keep_details: args.rerun.is_some(),
            ..FrameOptions::default()
        },
    };
    // Topics first: a bag without the needed topics fails before the model loads.
    resolve_topics(&args.input, &options.inputs)?;
    let model = load_model(weights, &device, false)?;
    let load = LoadOptions { max_priors: args.max_priors, ..LoadOptions::default() };
    let uncertainty = options.frame.sigma || options.frame.cloud.is_some();
    let estimator =
        DepthEstimator::new(model, device, EstimatorOptions { load, uncertainty, fuse_priors: args.fuse_priors });
    let mut recorder = Recorder::open(args.rerun.as_deref(), "uwdepth bag")?;
    let mut record_error = None;
    let mut recorded = 0usize;
    let start = Instant::now();
    let bar = progress::spinner("bag");
    let mut warned = 0usize;
    let (topics, report) = process_bag(&estimator, &args.input, out, &options, |event| {
        bar.inc(1);
        if let (Some(recorder), Some(details), None) = (recorder.as_mut(), &event.details, &record_error) {
            record_error = record_frame(recorder, recorded, event, details).err();
            recorded += 1;
        }
        if let FrameOutcome::Skipped(reason) = &event.outcome {
            // The first few reasons; the summary counts them all.
            if warned < MAX_WARNINGS {
                bar.suspend(|| eprintln!("warning: skipped a frame: {reason}"));
            }
            warned += 1;
        }
    })
    .with_context(|| format!("processing {}", args.input.display()))?;
    bar.finish_and_clear();
    if let Some(e) = record_error {
        return Err(e.context("writing the Rerun recording"));
    }
    if let Some(recorder) = recorder {
        recorder.finish()?;
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "read {} ({}{}{}{}{})",
        args.input.display(),
        topics.image,
        if topics.compressed { " compressed" } else { "" },
        topics.camera_info.as_deref().map(|t| format!(", {t}")).unwrap_or_default(),
        topics.priors.as_deref().map(|t| format!(", priors {t}")).unwrap_or_else(|| ", no priors topic".into()),
        topics.pose.as_deref().map(|t| format!(", pose {t}")).unwrap_or_default(),
    );
    println!(
        "wrote {}: depth for {} of {} images in {secs:.1} s ({:.2} frames/s); {} without priors, skipped: {} bad \
         images, {} without camera info, {} without a pose; {} unreadable camera info/prior/pose messages",
        out.display(),
        report.counts.written,
        report.images,
        report.counts.written as f64 / secs.max(1e-9),
        report.counts.without_priors,
        report.counts.bad_images,
        report.counts.without_camera_info,
        report.counts.without_pose,
        report.counts.bad_messages,
    );
    if let Some(e) = &report.input_error {
        eprintln!("warning: the input ended early ({e}); the output holds the frames before");
    }
    if report.counts.written == 0 {
        bail!("no depth was written ({} images on {})", report.images, topics.image);
    }
    Ok(())
}

/// One frame's details into the recording, at its stamp.
fn record_frame(recorder: &mut Recorder, index: usize, event: &FrameEvent, details: &FrameDetails) -> Result<()> {
    let input = &details.input;
    recorder.log(&Frame {
        index,
        stamp_ns: Some(event.stamp_ns),
        camera: details.camera,
        pose: details.pose,
        depth_m: Some(&details.estimate.depth_m),
        sigma_m: details.estimate.sigma_m.as_ref(),
        cloud: details.cloud.as_ref().map(recording::cloud),
        ..network_inputs(&event.name, &input.rgb, &input.priors, &input.prior_maps)
    })
}

/// Skipped frames reported one by one, at most.
const MAX_WARNINGS: usize = 5;
