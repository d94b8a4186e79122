//! A camera sequence as a ROS 2 bag, as a robot would record it: `sensor_msgs/Image` (rgb8), `CameraInfo`,
//! the frame's sparse priors as a `PointCloud2` in the optical frame (a SLAM node's tracked points) and the
//! camera's `PoseStamped` in the map frame. `uwdepth synth --bag` writes its synthetic dives this way.

use uwdepth_core::camera::{CameraIntrinsics, Pose, grid_to_image};
use uwdepth_core::{RgbImage, SparsePoint};

use crate::bag::BagWriter;
use crate::camera::camera_info;
use crate::error::Result;
use crate::msg::{self, Header, Image, PoseStamped, Quaternion, Time};
use crate::points::xyz_cloud;

/// Topic and frame names of a written sequence.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SequenceTopics {
    /// Images.
    pub image: String,
    /// Camera info.
    pub camera_info: String,
    /// Prior points (optical frame).
    pub priors: String,
    /// Camera poses (map frame).
    pub pose: String,
    /// The camera's optical frame id.
    pub camera_frame: String,
    /// The poses' frame id.
    pub map_frame: String,
}

impl Default for SequenceTopics {
    /// `/camera/image_raw`, `/camera/camera_info`, `/slam/points`, `/slam/camera_pose`; frames
    /// `camera_optical` and `map`.
    fn default() -> Self {
        Self {
            image: "/camera/image_raw".into(),
            camera_info: "/camera/camera_info".into(),
            priors: "/slam/points".into(),
            pose: "/slam/camera_pose".into(),
            camera_frame: "camera_optical".into(),
            map_frame: "map".into(),
        }
    }
}

/// One frame of a sequence.
#[derive(Clone, Copy, Debug)]
pub struct SequenceFrame<'a> {
    /// Capture time.
    pub stamp: Time,
    /// The image.
    pub image: &'a RgbImage,
    /// Its camera.
    pub camera: &'a CameraIntrinsics,
    /// Sparse priors in the optical frame (metres).
    pub priors_xyz: &'a [[f32; 3]],
    /// The camera-to-map pose, if known.
    pub pose: Option<&'a Pose>,
}

/// Grid priors (`row`, `col` in a `grid_size` (width, height) grid over the image of `camera`, with their depth)
/// as points in the camera's optical frame (metres), as a SLAM node publishes its tracked points; points without
/// a usable depth are left out.
pub fn grid_priors_in_optical_frame(
    priors: &[SparsePoint],
    camera: &CameraIntrinsics,
    grid_size: (usize, usize),
) -> Vec<[f32; 3]> {
    let size = (camera.width, camera.height);
    priors
        .iter()
        .filter(|p| p.has_usable_depth())
        .map(|p| {
            let (u, v) = grid_to_image(p.row, p.col, size, grid_size);
            let ray = camera.unproject(u, v);
            [ray.x, ray.y, ray.z].map(|c| (c * p.depth_m) as f32)
        })
        .collect()
}

/// Writes one frame's messages, logged at its stamp.
pub fn write_frame(writer: &mut BagWriter, topics: &SequenceTopics, frame: &SequenceFrame<'_>) -> Result<()> {
    let log_time = u64::try_from(frame.stamp.as_nanos()).unwrap_or(0);
    let header = Header { stamp: frame.stamp, frame_id: topics.camera_frame.clone() };
    let (w, h) = (frame.image.width(), frame.image.height());
    let image = Image {
        header: header.clone(),
        height: h as u32,
        width: w as u32,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: (3 * w) as u32,
        data: frame.image.as_raw().to_vec(),
    };
    writer.write(&topics.image, log_time, &image)?;
    writer.write(&topics.camera_info, log_time, &camera_info(&header, frame.camera, None))?;
    writer.write(&topics.priors, log_time, &xyz_cloud(&header, frame.priors_xyz))?;
    if let Some(pose) = frame.pose {
        let [w, x, y, z] = pose.rotation.to_quaternion();
        let p = pose.position;
        let stamped = PoseStamped {
            header: Header { stamp: frame.stamp, frame_id: topics.map_frame.clone() },
            pose: msg::Pose { position: msg::Point { x: p.x, y: p.y, z: p.z }, orientation: Quaternion { x, y, z, w } },
        };
        writer.write(&topics.pose, log_time, &stamped)?;
    }
    Ok(())
}
