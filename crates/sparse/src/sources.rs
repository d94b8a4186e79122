//! Per-frame prior sources for image sequences without ground truth, shared by `uwdepth priors` and
//! `uwdepth infer`: a rectified stereo rig ([`StereoRig`]) and two-view triangulation along a trajectory
//! ([`SequenceTriangulator`]). Points come back in image pixels ([`DepthPoint`]); [`to_grid`] maps them into the
//! prior grid.

use std::collections::VecDeque;

use uwdepth_core::camera::{CameraIntrinsics, Pose, image_to_grid};
use uwdepth_core::{RgbImage, SparsePoint};

use crate::SparseError;
use crate::fundamental::Method;
use crate::gray::GrayImage;
use crate::sift::{Features, MATCH_KEYPOINTS, detect_grid, per_patch};
use crate::triangulate::{DepthPoint, TriangulationFilter, stereo_points, triangulated_points};

/// The keypoints and descriptors of an image at its own resolution: SIFT on the 4x4 patch grid, 1000 in all.
pub fn image_features(rgb: &RgbImage) -> Result<Features, SparseError> {
    detect_grid(&GrayImage::from_rgb(rgb), per_patch(MATCH_KEYPOINTS))
}

/// Points of a `size` (width, height) image in a `grid` (width, height) prior grid, with their uncertainty.
pub fn to_grid(points: &[DepthPoint], size: (usize, usize), grid: (usize, usize)) -> Vec<(SparsePoint, f64)> {
    points
        .iter()
        .map(|p| {
            let (row, col) = image_to_grid(p.x, p.y, size, grid);
            (SparsePoint { row, col, depth_m: p.depth_m }, p.uncertainty_m)
        })
        .collect()
}

/// Default largest row difference of a stereo match (pixels).
pub const DEFAULT_MAX_ROW_DIFF_PX: f64 = 1.0;

/// A rectified stereo pair's geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoRig {
    /// Focal length (pixels).
    pub focal_px: f64,
    /// Baseline (metres).
    pub baseline_m: f64,
    /// Column difference of the principal points, right minus left (pixels).
    pub doffs_px: f64,
    /// Largest row difference of a match (pixels).
    pub max_row_diff_px: f64,
}

impl StereoRig {
    /// Why the values cannot be used, if they cannot.
    pub fn check(&self) -> Result<(), String> {
        let (f, b) = (self.focal_px, self.baseline_m);
        if !(f.is_finite() && f > 0.0 && b.is_finite() && b > 0.0) {
            return Err(format!("focal length {f} px and baseline {b} m must be positive"));
        }
        if !self.doffs_px.is_finite() {
            return Err(format!("doffs {} must be a number of pixels", self.doffs_px));
        }
        if !(self.max_row_diff_px.is_finite() && self.max_row_diff_px >= 0.0) {
            return Err(format!("max row difference {} must be a number of pixels, ≥ 0", self.max_row_diff_px));
        }
        Ok(())
    }

    /// Metric depth of the left image's keypoints by disparity ([`stereo_points`]); the images must have one size.
    pub fn points(&self, left: &RgbImage, right: &RgbImage) -> Result<Vec<DepthPoint>, SparseError> {
        if (left.width(), left.height()) != (right.width(), right.height()) {
            return Err(SparseError::ImageSize(format!(
                "the right image is {}x{}, the left {}x{}: not a rectified pair",
                right.width(),
                right.height(),
                left.width(),
                left.height()
            )));
        }
        let (fl, fr) = (image_features(left)?, image_features(right)?);
        stereo_points(&fl, &fr, self.focal_px, self.baseline_m, self.doffs_px, self.max_row_diff_px)
    }
}

/// Two-view triangulation along a sequence: each frame with the frame `gap` before it, through their
/// camera-to-world poses. Keeps the features of the last `gap` frames only, so memory is flat in the sequence's
/// length.
#[derive(Debug)]
pub struct SequenceTriangulator {
    camera: CameraIntrinsics,
    filter: TriangulationFilter,
    method: Method,
    seed: u64,
    gap: usize,
    history: VecDeque<(Features, Pose)>,
}

impl SequenceTriangulator {
    /// A triangulator for frames of `camera`, pairing each with the one `gap` (≥ 1) before it; `method` is the
    /// epipolar filter against gross mismatches.
    pub fn new(camera: CameraIntrinsics, filter: TriangulationFilter, method: Method, seed: u64, gap: usize) -> Self {
        let gap = gap.max(1);
        Self { camera, filter, method, seed, gap, history: VecDeque::with_capacity(gap + 1) }
    }

    /// The camera of the frames.
    pub fn camera(&self) -> &CameraIntrinsics {
        &self.camera
    }

    /// The next frame's points; `None` for the first `gap` frames (nothing to pair them with). The image must
    /// have the camera's size.
    pub fn next_frame(&mut self, image: &RgbImage, pose: &Pose) -> Result<Option<Vec<DepthPoint>>, SparseError> {
        let k = &self.camera;
        if (image.width(), image.height()) != (k.width, k.height) {
            return Err(SparseError::ImageSize(format!(
                "the image is {}x{}, the intrinsics are for {}x{}",
                image.width(),
                image.height(),
                k.width,
                k.height
            )));
        }
        let features = image_features(image)?;
        let points = match self.history.front().filter(|_| self.history.len() == self.gap) {
            Some((prev, prev_pose)) => {
                // The current camera in the previous one's frame: X_prev = R X_cur + t.
                let relative = prev_pose.relative_to(pose);
                Some(triangulated_points(&features, prev, k, &relative, self.method, &self.filter, self.seed))
            }
            None => None,
        };
        if self.history.len() == self.gap {
            self.history.pop_front();
        }
        self.history.push_back((features, *pose));
        Ok(points)
    }
}
