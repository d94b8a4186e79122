//! A ROS 2 bag in, a bag of depth out: `uwdepth bag`'s engine.
//!
//! The input bag is read once, in file order. Camera images (`sensor_msgs/Image` or `CompressedImage`) wait
//! until the bag's log time has passed them by [`BagOptions::wait_ns`] (a SLAM node publishes its points after
//! the image they were tracked in) or [`MAX_PENDING_FRAMES`] newer images have arrived; then each is matched by
//! header stamp, within [`BagOptions::max_stamp_diff_ns`], to a `CameraInfo`, a `PointCloud2` of priors and,
//! for priors outside the camera's optical frame, a `PoseStamped` of the camera in the priors' frame. Depth (and
//! σ) at the camera's resolution and the coloured point cloud are written with the image's header (stamp,
//! frame_id) at its log time.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use uwdepth_core::camera::{CameraIntrinsics, PlumbBob, Pose};
use uwdepth_core::geometry::Vec3;
use uwdepth_core::io::map_points::MapPoint;
use uwdepth_core::{DepthMap, RgbImage};
use uwdepth_ros::bag::{BagMessage, BagReader, BagWriter, TopicInfo, list_topics};
use uwdepth_ros::camera::intrinsics_from_camera_info;
use uwdepth_ros::image::{decode_compressed, decode_image, float_image};
use uwdepth_ros::msg::{CameraInfo, CompressedImage, Header, Image, PointCloud2, PoseStamped, RosMessage};
use uwdepth_ros::points::{read_xyz, xyz_rgb_cloud};
use uwdepth_sparse::map_projection::{ZBufferOptions, project_map_points};

use crate::cloud::{CloudOptions, unproject};
use crate::error::{PipelineError, Result};
use crate::estimator::{DepthEstimator, ImagePoint, Priors};

/// Images held back waiting for their priors, at most.
pub const MAX_PENDING_FRAMES: usize = 8;
/// Messages of each other kind kept for matching (the newest).
const KEPT_MESSAGES: usize = 64;
/// Poses kept for matching (a pose topic is often faster than the camera).
const KEPT_POSES: usize = 1024;

/// Input topics; `None` picks the bag's only topic of the type (an error if it has several).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct InputTopics {
    /// `sensor_msgs/Image` or `sensor_msgs/CompressedImage`.
    pub image: Option<String>,
    /// `sensor_msgs/CameraInfo`.
    pub camera_info: Option<String>,
    /// `sensor_msgs/PointCloud2` of sparse priors (x, y, z).
    pub priors: Option<String>,
    /// `geometry_msgs/PoseStamped`: the camera's pose in the priors' frame, for priors not in its optical frame.
    pub pose: Option<String>,
}

/// Output topics.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OutputTopics {
    /// Depth, `sensor_msgs/Image` `32FC1` (metres).
    pub depth: String,
    /// σ, `32FC1` (metres).
    pub sigma: String,
    /// The coloured cloud, `sensor_msgs/PointCloud2` (x, y, z, rgb, sigma).
    pub cloud: String,
}

impl Default for OutputTopics {
    /// `/uwdepth/depth`, `/uwdepth/depth_sigma`, `/uwdepth/points`.
    fn default() -> Self {
        Self { depth: "/uwdepth/depth".into(), sigma: "/uwdepth/depth_sigma".into(), cloud: "/uwdepth/points".into() }
    }
}

/// How a bag is processed.
#[derive(Clone, Debug, PartialEq)]
pub struct BagOptions {
    /// Input topics.
    pub inputs: InputTopics,
    /// Output topics.
    pub outputs: OutputTopics,
    /// Header stamps match within this (nanoseconds).
    pub max_stamp_diff_ns: u64,
    /// How long (bag log time, nanoseconds) an image waits for its priors.
    pub wait_ns: u64,
    /// Intrinsics (and distortion) to use instead of the bag's `CameraInfo`.
    pub intrinsics: Option<(CameraIntrinsics, Option<PlumbBob>)>,
    /// Write σ (the estimator must compute it).
    pub sigma: bool,
    /// Write the point cloud, with these limits (needs intrinsics).
    pub cloud: Option<CloudOptions>,
    /// The hidden-point test for priors in another frame than the camera's (map points); points in the
    /// camera's optical frame (tracked in the image) are all kept.
    pub zbuffer: ZBufferOptions,
}

impl Default for BagOptions {
    /// Topics picked automatically, stamps within 10 ms, a 1 s wait, σ and clouds written.
    fn default() -> Self {
        Self {
            inputs: InputTopics::default(),
            outputs: OutputTopics::default(),
            max_stamp_diff_ns: 10_000_000,
            wait_ns: 1_000_000_000,
            intrinsics: None,
            sigma: true,
            cloud: Some(CloudOptions::default()),
            zbuffer: ZBufferOptions::default(),
        }
    }
}

/// The input topics a bag was read with.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResolvedTopics {
    /// The image topic.
    pub image: String,
    /// Whether it carries `CompressedImage`.
    pub compressed: bool,
    /// The camera info topic, if any.
    pub camera_info: Option<String>,
    /// The prior cloud topic, if any.
    pub priors: Option<String>,
    /// The camera pose topic, if any.
    pub pose: Option<String>,
}

/// What a frame got.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameOutcome {
    /// Depth written, from this many priors.
    Written {
        /// Priors given to the network (before its subset of 200).
        priors: usize,
    },
    /// Skipped, and why.
    Skipped(String),
}

/// One processed image, for progress reports.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameEvent {
    /// The image's header stamp (nanoseconds).
    pub stamp_ns: i64,
    /// What happened.
    pub outcome: FrameOutcome,
}

/// A processed bag.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BagReport {
    /// Images on the image topic.
    pub images: usize,
    /// Frames with depth written.
    pub written: usize,
    /// Frames written without priors (no prior cloud matched, or no prior topic).
    pub without_priors: usize,
    /// Frames skipped: the image did not decode.
    pub bad_images: usize,
    /// Frames skipped: no camera info matched (clouds and priors need one).
    pub without_camera_info: usize,
    /// Frames skipped: priors outside the optical frame and no pose matched.
    pub without_pose: usize,
    /// Camera info, prior or pose messages that did not decode (skipped).
    pub bad_messages: usize,
    /// Invalid (NaN) points dropped from the prior clouds.
    pub invalid_prior_points: usize,
    /// Why the input ended early, when it was truncated or corrupt: the output holds the frames before.
    pub input_error: Option<String>,
}

fn pick(topics: &[TopicInfo], types: &[&str], asked: Option<&str>, what: &str, bag: &Path) -> Result<Option<String>> {
    let listing = || topics.iter().map(|t| format!("{} ({})", t.topic, t.type_name)).collect::<Vec<_>>().join(", ");
    let topic_err = |reason: String| PipelineError::Ros(uwdepth_ros::RosError::Topics { path: bag.into(), reason });
    if let Some(asked) = asked {
        let Some(found) = topics.iter().find(|t| t.topic == asked) else {
            return Err(topic_err(format!("no topic {asked} (topics: {})", listing())));
        };
        if !types.contains(&found.type_name.as_str()) {
            return Err(topic_err(format!(
                "{asked} carries {}, the {what} topic must carry {}",
                found.type_name,
                types.join(" or ")
            )));
        }
        return Ok(Some(asked.to_string()));
    }
    let candidates: Vec<&TopicInfo> = topics.iter().filter(|t| types.contains(&t.type_name.as_str())).collect();
    match candidates.as_slice() {
        [] => Ok(None),
        [one] => Ok(Some(one.topic.clone())),
        several => Err(topic_err(format!(
            "{} topics carry {}: name the {what} topic ({})",
            several.len(),
            types.join(" or "),
            several.iter().map(|t| t.topic.as_str()).collect::<Vec<_>>().join(", ")
        ))),
    }
}

/// The input topics of `bag` for `asked` (an error naming the bag's topics when one is missing or ambiguous).
pub fn resolve_topics(bag: &Path, asked: &InputTopics) -> Result<ResolvedTopics> {
    let topics = list_topics(bag)?;
    let raw = pick(&topics, &[Image::TYPE_NAME], asked.image.as_deref(), "image", bag);
    let image_types = [Image::TYPE_NAME, CompressedImage::TYPE_NAME];
    let (image, compressed) = match raw {
        Ok(Some(topic)) => (topic, false),
        // Without a raw image topic, or with an asked topic that carries compressed images.
        _ => match pick(&topics, &image_types, asked.image.as_deref(), "image", bag)? {
            Some(topic) => {
                let compressed = topics.iter().any(|t| t.topic == topic && t.type_name == CompressedImage::TYPE_NAME);
                (topic, compressed)
            }
            None => {
                let listing =
                    topics.iter().map(|t| format!("{} ({})", t.topic, t.type_name)).collect::<Vec<_>>().join(", ");
                return Err(PipelineError::Ros(uwdepth_ros::RosError::Topics {
                    path: bag.into(),
                    reason: format!("no sensor_msgs/msg/Image or CompressedImage topic (topics: {listing})"),
                }));
            }
        },
    };
    Ok(ResolvedTopics {
        image,
        compressed,
        camera_info: pick(&topics, &[CameraInfo::TYPE_NAME], asked.camera_info.as_deref(), "camera info", bag)?,
        priors: pick(&topics, &[PointCloud2::TYPE_NAME], asked.priors.as_deref(), "priors", bag)?,
        pose: pick(&topics, &[PoseStamped::TYPE_NAME], asked.pose.as_deref(), "pose", bag)?,
    })
}

fn stamp_ns(header: &Header) -> i64 {
    header.stamp.as_nanos()
}

/// The entry of `items` nearest to `stamp` within `max_diff` nanoseconds.
fn nearest<T>(items: &VecDeque<(i64, T)>, stamp: i64, max_diff: u64) -> Option<&T> {
    items
        .iter()
        .map(|(s, item)| (s.abs_diff(stamp), item))
        .filter(|(d, _)| *d <= max_diff)
        .min_by_key(|(d, _)| *d)
        .map(|(_, item)| item)
}

fn keep<T>(items: &mut VecDeque<(i64, T)>, stamp: i64, item: T, cap: usize) {
    items.push_back((stamp, item));
    while items.len() > cap {
        items.pop_front();
    }
}

/// A prior cloud: its frame and points.
struct PriorCloud {
    frame_id: String,
    points: Vec<MapPoint>,
}

/// Runs `estimator` over every image of the bag `input` and writes `output` (atomically: it appears complete or
/// not at all). A truncated or corrupt input ends the run early with [`BagReport::input_error`] set and the
/// frames before it written. `progress` sees every frame.
pub fn process_bag(
    estimator: &DepthEstimator,
    input: &Path,
    output: &Path,
    options: &BagOptions,
    mut progress: impl FnMut(&FrameEvent),
) -> Result<(ResolvedTopics, BagReport)> {
    if options.sigma && !estimator.options().uncertainty {
        return Err(PipelineError::Input("σ output needs an estimator that computes the uncertainty".into()));
    }
    let topics = resolve_topics(input, &options.inputs)?;
    let mut job = Job {
        estimator,
        input: input.to_path_buf(),
        options,
        topics: topics.clone(),
        writer: BagWriter::create(output)?,
        infos: VecDeque::new(),
        clouds: VecDeque::new(),
        poses: VecDeque::new(),
        report: BagReport::default(),
    };
    // Images waiting for their priors: log time, frame number (the prior subset's seed index, as `uwdepth infer`
    // numbers frames), message.
    let mut pending: VecDeque<(u64, usize, BagMessage)> = VecDeque::new();
    let mut reader = BagReader::open(input)?;
    while let Some(message) = reader.next_message() {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                job.report.input_error = Some(e.to_string());
                break;
            }
        };
        let now = message.log_time_ns;
        if message.topic == topics.image {
            pending.push_back((now, job.report.images, message));
            job.report.images += 1;
        } else {
            job.take(&message);
        }
        while let Some((logged, _, _)) = pending.front() {
            if pending.len() <= MAX_PENDING_FRAMES && now < logged.saturating_add(options.wait_ns) {
                break;
            }
            if let Some((_, number, image)) = pending.pop_front() {
                let event = job.frame(&image, number)?;
                progress(&event);
            }
        }
    }
    while let Some((_, number, image)) = pending.pop_front() {
        let event = job.frame(&image, number)?;
        progress(&event);
    }
    job.writer.finish()?;
    Ok((topics, job.report))
}

struct Job<'a> {
    estimator: &'a DepthEstimator,
    input: PathBuf,
    options: &'a BagOptions,
    topics: ResolvedTopics,
    writer: BagWriter,
    infos: VecDeque<(i64, (CameraIntrinsics, Option<PlumbBob>))>,
    clouds: VecDeque<(i64, PriorCloud)>,
    poses: VecDeque<(i64, Pose)>,
    report: BagReport,
}

impl Job<'_> {
    /// Keeps a camera info, prior cloud or pose message for matching; a message that does not decode is counted.
    fn take(&mut self, message: &BagMessage) {
        let topic = Some(message.topic.as_str());
        let bag = self.input.as_path();
        let taken = if topic == self.topics.camera_info.as_deref() {
            message.decode::<CameraInfo>(bag).and_then(|info| {
                let k = intrinsics_from_camera_info(&info, &message.name(bag))?;
                keep(&mut self.infos, stamp_ns(&info.header), k, KEPT_MESSAGES);
                Ok(())
            })
        } else if topic == self.topics.priors.as_deref() {
            message.decode::<PointCloud2>(bag).and_then(|cloud| {
                let (xyz, invalid) = read_xyz(&cloud, &message.name(bag))?;
                self.report.invalid_prior_points += invalid;
                let points = xyz
                    .into_iter()
                    .map(|[x, y, z]| MapPoint { position_m: Vec3::new(x, y, z), uncertainty_m: None })
                    .collect();
                let prior = PriorCloud { frame_id: cloud.header.frame_id.clone(), points };
                keep(&mut self.clouds, stamp_ns(&cloud.header), prior, KEPT_MESSAGES);
                Ok(())
            })
        } else if topic == self.topics.pose.as_deref() {
            message.decode::<PoseStamped>(bag).map(|pose| {
                let (p, q) = (pose.pose.position, pose.pose.orientation);
                let camera_to_frame = Pose::from_tum([p.x, p.y, p.z], [q.x, q.y, q.z, q.w]);
                keep(&mut self.poses, stamp_ns(&pose.header), camera_to_frame, KEPT_POSES);
            })
        } else {
            Ok(())
        };
        if taken.is_err() {
            self.report.bad_messages += 1;
        }
    }

    fn skip(&self, stamp: i64, reason: String) -> FrameEvent {
        FrameEvent { stamp_ns: stamp, outcome: FrameOutcome::Skipped(reason) }
    }

    /// Estimates and writes image `number` of the bag; a frame that cannot be used is skipped and counted.
    fn frame(&mut self, message: &BagMessage, number: usize) -> Result<FrameEvent> {
        let bag = self.input.clone();
        let name = message.name(&bag);
        let (image, header) = match decode_bag_image(message, &bag) {
            Ok(decoded) => decoded,
            Err(e) => {
                self.report.bad_images += 1;
                return Ok(self.skip(0, e.to_string()));
            }
        };
        let stamp = stamp_ns(&header);
        let tolerance = self.options.max_stamp_diff_ns;
        let camera = self.options.intrinsics.or_else(|| nearest(&self.infos, stamp, tolerance).copied());
        let cloud = nearest(&self.clouds, stamp, tolerance);
        let needs_camera = cloud.is_some() || self.options.cloud.is_some();
        if camera.is_none() && needs_camera {
            self.report.without_camera_info += 1;
            return Ok(self.skip(stamp, format!("{name}: no camera info within {tolerance} ns of its stamp")));
        }
        if let Some((k, _)) = &camera
            && let Err(e) = k.check_image_size(image.width(), image.height(), &name)
        {
            self.report.bad_images += 1;
            return Ok(self.skip(stamp, e.to_string()));
        }
        let image = match &camera {
            Some((k, Some(d))) => uwdepth_core::camera::distortion::undistort_image(&image, k, d)?,
            _ => image,
        };
        let priors = match (cloud, &camera) {
            (Some(cloud), Some((k, _))) => {
                let in_optical_frame = cloud.frame_id.is_empty() || cloud.frame_id == header.frame_id;
                let pose = if in_optical_frame {
                    Some(Pose::IDENTITY)
                } else {
                    nearest(&self.poses, stamp, tolerance).copied()
                };
                let Some(pose) = pose else {
                    self.report.without_pose += 1;
                    return Ok(self.skip(
                        stamp,
                        format!(
                            "{name}: priors in frame {:?} and no camera pose within {tolerance} ns",
                            cloud.frame_id
                        ),
                    ));
                };
                // Points tracked in this very image are all visible in it: the hidden-point test is for map
                // points (another frame's).
                let zbuffer = if in_optical_frame {
                    ZBufferOptions { splat_radius_px: 0, relative_tolerance: f64::INFINITY, ..self.options.zbuffer }
                } else {
                    self.options.zbuffer
                };
                let seen = project_map_points(&cloud.points, &pose, k, &zbuffer);
                Priors::Image(seen.points.iter().map(|p| ImagePoint { u: p.u, v: p.v, depth_m: p.depth_m }).collect())
            }
            _ => Priors::None,
        };
        let prior_count = match &priors {
            Priors::Image(points) => points.len(),
            _ => 0,
        };
        if prior_count == 0 {
            self.report.without_priors += 1;
        }
        let mut estimates = self.estimator.estimate_batch(&[(&image, &priors)], number)?;
        let estimate = estimates.pop().ok_or_else(|| PipelineError::Input("the network returned no depth".into()))?;
        let log_time = message.log_time_ns;
        let outputs = &self.options.outputs;
        let depth = estimate.depth_at_camera_m()?;
        let usable = |m: &DepthMap| m.as_slice().iter().map(|v| v.is_finite() && *v > 0.0).collect::<Vec<bool>>();
        let valid = usable(&depth);
        self.writer.write(&outputs.depth, log_time, &float_image(&header, &depth, Some(&valid)))?;
        if self.options.sigma
            && let Some(sigma) = estimate.sigma_at_camera_m()?
        {
            self.writer.write(&outputs.sigma, log_time, &float_image(&header, &sigma, Some(&valid)))?;
        }
        if let (Some(cloud_options), Some((k, _))) = (&self.options.cloud, &camera) {
            let cloud = unproject(&estimate.depth_m, estimate.sigma_m.as_ref(), &image, k, cloud_options)?;
            self.writer.write(&outputs.cloud, log_time, &xyz_rgb_cloud(&header, &cloud.points, cloud.has_sigma))?;
        }
        self.report.written += 1;
        Ok(FrameEvent { stamp_ns: stamp, outcome: FrameOutcome::Written { priors: prior_count } })
    }
}

/// The image of a bag message (raw or compressed), for tools that read bags frame by frame.
pub fn decode_bag_image(message: &BagMessage, bag: &Path) -> Result<(RgbImage, Header)> {
    let name = message.name(bag);
    if message.type_name == CompressedImage::TYPE_NAME {
        let m = message.decode::<CompressedImage>(bag)?;
        Ok((decode_compressed(&m, &name)?, m.header))
    } else {
        let m = message.decode::<Image>(bag)?;
        Ok((decode_image(&m, &name)?, m.header))
    }
}
