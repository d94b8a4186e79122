//! [`Frame`]: what one frame's recording holds; every part but the index and name is optional.

use uwdepth_core::camera::{CameraIntrinsics, Pose};
use uwdepth_core::io::ply::CloudPoint;
use uwdepth_core::{DepthMap, Grid, RgbImage, SparsePoint};

/// Sparse priors in a prior grid (as the prior CSVs hold them) that covers the frame's image.
#[derive(Clone, Copy, Debug)]
pub struct Priors<'a> {
    /// The points (`row`, `col` in the grid, depth in metres).
    pub points: &'a [SparsePoint],
    /// The grid's size (width, height): 320x240 for the reference.
    pub grid_size: (usize, usize),
}

/// A point cloud and the frame it is in.
#[derive(Clone, Copy, Debug)]
pub struct Cloud<'a> {
    /// The points (metres, coloured).
    pub points: &'a [CloudPoint],
    /// In the world frame (else the camera's optical frame).
    pub in_world_frame: bool,
}

/// One frame to record. Maps of any resolution cover the whole image (grid pixel `(row, col)` as
/// [`uwdepth_core::camera::grid_to_image`] maps it).
#[derive(Clone, Copy, Debug, Default)]
pub struct Frame<'a> {
    /// The frame's index on the `frame` timeline.
    pub index: usize,
    /// Its name (the image's file stem), for the log line.
    pub name: &'a str,
    /// Its time stamp in nanoseconds since the epoch (a ROS header stamp), for the `stamp` timeline.
    pub stamp_ns: Option<i64>,
    /// The image (the camera's, or the network's input).
    pub rgb: Option<&'a RgbImage>,
    /// The camera intrinsics at the camera's resolution, which are resized to the image and the depth.
    pub camera: Option<CameraIntrinsics>,
    /// The camera-to-world pose.
    pub pose: Option<Pose>,
    /// The sparse priors.
    pub priors: Option<Priors<'a>>,
    /// S1, metres.
    pub s1_depth_m: Option<&'a Grid<f32>>,
    /// S2, proximity in [0, 1].
    pub s2_proximity: Option<&'a Grid<f32>>,
    /// The estimated (or, for a synthetic sequence, exact) depth, metres.
    pub depth_m: Option<&'a DepthMap>,
    /// Its uncertainty σ, metres.
    pub sigma_m: Option<&'a DepthMap>,
    /// Ground truth, metres (0 or NaN where there is none).
    pub ground_truth_m: Option<&'a DepthMap>,
    /// A point cloud.
    pub cloud: Option<Cloud<'a>>,
}
