//! Depth for camera frames that arrive as ROS 2 messages, from a bag or live: [`FrameMatcher`] keeps the
//! latest `CameraInfo`, `PointCloud2` priors and `PoseStamped` poses, matches each image to them by header
//! stamp, runs the network and returns the depth, σ and cloud messages with the image's header.

use std::collections::VecDeque;

use uwdepth_core::DepthMap;
use uwdepth_core::RgbImage;
use uwdepth_core::camera::{CameraIntrinsics, PlumbBob, Pose};
use uwdepth_core::geometry::Vec3;
use uwdepth_core::io::map_points::MapPoint;
use uwdepth_ros::camera::intrinsics_from_camera_info;
use uwdepth_ros::image::float_image;
use uwdepth_ros::msg::{CameraInfo, Header, Image, PointCloud2, PoseStamped};
use uwdepth_ros::points::{read_xyz, xyz_rgb_cloud};
use uwdepth_sparse::map_projection::{ZBufferOptions, project_map_points};

use crate::cloud::{CloudOptions, PointCloud, unproject};
use crate::error::{PipelineError, Result};
use crate::estimator::{DepthEstimate, DepthEstimator, ImagePoint, NetworkInput, Priors};

/// Camera info and prior messages kept for matching (the newest).
const KEPT_MESSAGES: usize = 64;
/// Poses kept for matching (a pose topic is often faster than the camera).
const KEPT_POSES: usize = 1024;

/// How frames are matched and what is made of them.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOptions {
    /// Header stamps match within this (nanoseconds).
    pub max_stamp_diff_ns: u64,
    /// Intrinsics (and distortion) to use instead of the `CameraInfo` messages.
    pub intrinsics: Option<(CameraIntrinsics, Option<PlumbBob>)>,
    /// Make σ (the estimator must compute it).
    pub sigma: bool,
    /// Make the point cloud, with these limits (needs intrinsics).
    pub cloud: Option<CloudOptions>,
    /// The hidden-point test for priors in another frame than the camera's (map points); points in the
    /// camera's optical frame (tracked in the image) are all kept.
    pub zbuffer: ZBufferOptions,
    /// Keep what each frame's depth was made from in [`DepthMessages::details`] (for recordings).
    pub keep_details: bool,
}

impl Default for FrameOptions {
    /// Stamps within 10 ms, σ and clouds made.
    fn default() -> Self {
        Self {
            max_stamp_diff_ns: 10_000_000,
            intrinsics: None,
            sigma: true,
            cloud: Some(CloudOptions::default()),
            zbuffer: ZBufferOptions::default(),
            keep_details: false,
        }
    }
}

/// What happened to the frames so far.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FrameCounts {
    /// Frames with depth made.
    pub written: usize,
    /// Frames made without priors (no prior cloud matched, or no prior topic).
    pub without_priors: usize,
    /// Frames skipped: the image did not decode or did not fit its camera.
    pub bad_images: usize,
    /// Frames skipped: no camera info matched (clouds and priors need one).
    pub without_camera_info: usize,
    /// Frames skipped: priors outside the optical frame and no pose matched.
    pub without_pose: usize,
    /// Camera info, prior or pose messages that could not be used (skipped).
    pub bad_messages: usize,
    /// Invalid (NaN) points dropped from the prior clouds.
    pub invalid_prior_points: usize,
}

/// What one frame's depth was made from ([`FrameOptions::keep_details`]), for recordings.
#[derive(Clone, Debug)]
pub struct FrameDetails {
    /// The network's inputs: the (undistorted) image at the input size, the priors in the grid, S1/S2.
    pub input: NetworkInput,
    /// The depth and σ at the network's resolution.
    pub estimate: DepthEstimate,
    /// The camera (after undistortion: the ideal pinhole camera), if known.
    pub camera: Option<CameraIntrinsics>,
    /// The camera's pose in the priors' frame, when the priors came in another frame than the camera's.
    pub pose: Option<Pose>,
    /// The coloured cloud in the camera's optical frame.
    pub cloud: Option<PointCloud>,
}

/// The messages made for one frame, each with the image's header.
#[derive(Clone, Debug)]
pub struct DepthMessages {
    /// Depth at the camera's resolution, `32FC1` metres, NaN where there is none.
    pub depth: Image,
    /// σ, `32FC1` metres.
    pub sigma: Option<Image>,
    /// The coloured cloud in the optical frame (x, y, z, rgb, sigma).
    pub cloud: Option<PointCloud2>,
    /// Priors given to the network (before its subset).
    pub priors: usize,
    /// What the depth was made from, with [`FrameOptions::keep_details`].
    pub details: Option<Box<FrameDetails>>,
}

/// A frame's result.
#[derive(Clone, Debug)]
pub enum FrameResult {
    /// Depth made.
    Depth(Box<DepthMessages>),
    /// Skipped, and why.
    Skipped(String),
}

/// A prior cloud: its frame and points.
struct PriorCloud {
    frame_id: String,
    points: Vec<MapPoint>,
}

/// Matches images to camera info, priors and poses by stamp and makes their depth messages.
pub struct FrameMatcher {
    options: FrameOptions,
    infos: VecDeque<(i64, (CameraIntrinsics, Option<PlumbBob>))>,
    clouds: VecDeque<(i64, PriorCloud)>,
    poses: VecDeque<(i64, Pose)>,
    /// What happened so far.
    pub counts: FrameCounts,
}

impl std::fmt::Debug for FrameMatcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameMatcher").field("options", &self.options).field("counts", &self.counts).finish()
    }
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

impl FrameMatcher {
    /// A matcher with nothing received yet.
    pub fn new(options: FrameOptions) -> Self {
        Self {
            options,
            infos: VecDeque::new(),
            clouds: VecDeque::new(),
            poses: VecDeque::new(),
            counts: FrameCounts::default(),
        }
    }

    /// Keeps a camera info; one that cannot be used is counted in [`FrameCounts::bad_messages`] and returned
    /// as the error. `name` names the message in errors.
    pub fn take_camera_info(&mut self, info: &CameraInfo, name: &str) -> Result<()> {
        let k = intrinsics_from_camera_info(info, name).inspect_err(|_| self.counts.bad_messages += 1)?;
        keep(&mut self.infos, stamp_ns(&info.header), k, KEPT_MESSAGES);
        Ok(())
    }

    /// Keeps a prior cloud (x, y, z); one without them is counted and returned as the error.
    pub fn take_priors(&mut self, cloud: &PointCloud2, name: &str) -> Result<()> {
        let (xyz, invalid) = read_xyz(cloud, name).inspect_err(|_| self.counts.bad_messages += 1)?;
        self.counts.invalid_prior_points += invalid;
        let points =
            xyz.into_iter().map(|[x, y, z]| MapPoint { position_m: Vec3::new(x, y, z), uncertainty_m: None }).collect();
        keep(
            &mut self.clouds,
            stamp_ns(&cloud.header),
            PriorCloud { frame_id: cloud.header.frame_id.clone(), points },
            KEPT_MESSAGES,
        );
        Ok(())
    }

    /// Keeps a camera pose (camera to the priors' frame).
    pub fn take_pose(&mut self, pose: &PoseStamped) {
        let (p, q) = (pose.pose.position, pose.pose.orientation);
        let camera_to_frame = Pose::from_tum([p.x, p.y, p.z], [q.x, q.y, q.z, q.w]);
        keep(&mut self.poses, stamp_ns(&pose.header), camera_to_frame, KEPT_POSES);
    }

    /// Whether a prior cloud within the stamp tolerance of `stamp_ns` has been taken.
    pub fn has_priors_near(&self, stamp_ns: i64) -> bool {
        nearest(&self.clouds, stamp_ns, self.options.max_stamp_diff_ns).is_some()
    }

    /// Counts an image that did not decode.
    pub fn count_bad_image(&mut self) {
        self.counts.bad_images += 1;
    }

    /// Depth of an image with `header`, frame `number` of its stream (the seed index of the prior subset, as
    /// `uwdepth infer` numbers frames); a frame that cannot be used is skipped and counted. `name` names the
    /// image in the reasons.
    pub fn estimate(
        &mut self,
        estimator: &DepthEstimator,
        image: RgbImage,
        header: &Header,
        number: usize,
        name: &str,
    ) -> Result<FrameResult> {
        let stamp = stamp_ns(header);
        let tolerance = self.options.max_stamp_diff_ns;
        let camera = self.options.intrinsics.or_else(|| nearest(&self.infos, stamp, tolerance).copied());
        let cloud = nearest(&self.clouds, stamp, tolerance);
        if camera.is_none() && (cloud.is_some() || self.options.cloud.is_some()) {
            self.counts.without_camera_info += 1;
            return Ok(FrameResult::Skipped(format!("{name}: no camera info within {tolerance} ns of its stamp")));
        }
        if let Some((k, _)) = &camera
            && let Err(e) = k.check_image_size(image.width(), image.height(), name)
        {
            self.counts.bad_images += 1;
            return Ok(FrameResult::Skipped(e.to_string()));
        }
        let image = match &camera {
            Some((k, Some(d))) => uwdepth_core::camera::distortion::undistort_image(&image, k, d)?,
            _ => image,
        };
        let mut frame_pose = None;
        let priors = match (cloud, &camera) {
            (Some(cloud), Some((k, _))) => {
                let in_optical_frame = cloud.frame_id.is_empty() || cloud.frame_id == header.frame_id;
                let pose = if in_optical_frame {
                    Some(Pose::IDENTITY)
                } else {
                    nearest(&self.poses, stamp, tolerance).copied()
                };
                let Some(pose) = pose else {
                    self.counts.without_pose += 1;
                    return Ok(FrameResult::Skipped(format!(
                        "{name}: priors in frame {:?} and no camera pose within {tolerance} ns",
                        cloud.frame_id
                    )));
                };
                // Points tracked in this very image are all visible in it: the hidden-point test is for map
                // points (another frame's).
                let zbuffer = if in_optical_frame {
                    ZBufferOptions { splat_radius_px: 0, relative_tolerance: f64::INFINITY, ..self.options.zbuffer }
                } else {
                    self.options.zbuffer
                };
                if !in_optical_frame {
                    frame_pose = Some(pose);
                }
                let seen = project_map_points(&cloud.points, &pose, k, &zbuffer);
                Priors::Image(seen.points.iter().map(|p| ImagePoint { u: p.u, v: p.v, depth_m: p.depth_m }).collect())
            }
            _ => Priors::None,
        };
        let prior_count = if let Priors::Image(points) = &priors { points.len() } else { 0 };
        if prior_count == 0 {
            self.counts.without_priors += 1;
        }
        let input = estimator.prepare(&image, &priors, number)?;
        let mut estimates = estimator.estimate_inputs(&[input.as_input()])?;
        let estimate = estimates.pop().ok_or_else(|| PipelineError::Input("the network returned no depth".into()))?;
        let depth = estimate.depth_at_camera_m()?;
        let usable = |m: &DepthMap| m.as_slice().iter().map(|v| v.is_finite() && *v > 0.0).collect::<Vec<bool>>();
        let valid = usable(&depth);
        let sigma =
            estimate.sigma_at_camera_m()?.filter(|_| self.options.sigma).map(|s| float_image(header, &s, Some(&valid)));
        let points = match (&self.options.cloud, &camera) {
            (Some(cloud_options), Some((k, _))) => {
                Some(unproject(&estimate.depth_m, estimate.sigma_m.as_ref(), &image, k, cloud_options)?)
            }
            _ => None,
        };
        let cloud = points.as_ref().map(|c| xyz_rgb_cloud(header, &c.points, c.has_sigma));
        self.counts.written += 1;
        let depth = float_image(header, &depth, Some(&valid));
        let details = self.options.keep_details.then(|| {
            let camera = camera.map(|(k, _)| k);
            Box::new(FrameDetails { input, estimate, camera, pose: frame_pose, cloud: points })
        });
        Ok(FrameResult::Depth(Box::new(DepthMessages { depth, sigma, cloud, priors: prior_count, details })))
    }
}
