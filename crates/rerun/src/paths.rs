//! The entity paths of a uwdepth recording (the table in the crate's documentation). The 2-D maps are roots of
//! their own, so that the viewer gives each its own view.

/// The world frame.
pub const WORLD: &str = "world";
/// The camera's pose.
pub const CAMERA: &str = "world/camera";
/// The image and its pinhole model.
pub const IMAGE: &str = "world/camera/image";
/// The sparse priors, in the image's pixels.
pub const PRIORS: &str = "world/camera/image/priors";
/// The depth and its pinhole model.
pub const DEPTH: &str = "world/camera/depth";
/// A point cloud in the camera's optical frame.
pub const CAMERA_POINTS: &str = "world/camera/points";
/// A point cloud in the world frame.
pub const WORLD_POINTS: &str = "world/points";
/// The camera centres so far.
pub const TRAJECTORY: &str = "world/trajectory";
/// S1, metres.
pub const S1: &str = "s1";
/// S2, proximity in [0, 1].
pub const S2: &str = "s2";
/// σ, metres.
pub const SIGMA: &str = "sigma";
/// Ground-truth depth, metres.
pub const GROUND_TRUTH: &str = "ground_truth";
/// |depth - ground truth|, metres, where both are valid.
pub const ABS_ERROR: &str = "abs_error";
/// One line per frame.
pub const LOG: &str = "log";

/// The sequence timeline: the frame's index.
pub const FRAME_TIMELINE: &str = "frame";
/// The time-stamp timeline (nanoseconds since the epoch), for frames with a stamp (ROS 2 bags).
pub const STAMP_TIMELINE: &str = "stamp";
