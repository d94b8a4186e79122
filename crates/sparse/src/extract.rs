//! The reference extractor (spec §6), frame by frame: detect on the 640x480 image, match with the previous frame
//! of the same sequence, keep the epipolar inliers, or fall back to standalone keypoints.

use uwdepth_core::RgbImage;
use uwdepth_core::resize::opencv::resize_linear_rgb;

use crate::error::SparseError;
use crate::fundamental::{Method, estimate};
use crate::gray::GrayImage;
use crate::matching::mutual_matches;
use crate::sift::{Features, MATCH_KEYPOINTS, STANDALONE_KEYPOINTS, detect_grid, per_patch};

/// The detection image size (spec §6).
pub const DETECTION_WIDTH: usize = 640;
/// The detection image height.
pub const DETECTION_HEIGHT: usize = 480;
/// Fewer epipolar inliers than this and the frame falls back to standalone keypoints (spec §6).
pub const MIN_INLIERS: usize = 200;
/// Fewest matches the fundamental matrix is estimated from.
pub const MIN_MATCHES: usize = 8;

/// Both keypoint sets of one frame.
#[derive(Clone, Debug)]
pub struct FrameFeatures {
    /// Original image size `(width, height)`.
    pub original_size: (usize, usize),
    /// 62 per patch, for matching with the next frame.
    pub matching: Features,
    /// 25 per patch, for the fallback.
    pub standalone: Features,
}

impl FrameFeatures {
    /// Resizes to 640x480 (OpenCV `INTER_LINEAR`), converts to grey (OpenCV's weights) and detects both sets.
    pub fn detect(rgb: &RgbImage) -> Result<Self, SparseError> {
        let small = resize_linear_rgb(rgb, DETECTION_WIDTH, DETECTION_HEIGHT)?;
        let gray = GrayImage::from_rgb(&small);
        let matching = detect_grid(&gray, per_patch(MATCH_KEYPOINTS))?;
        let standalone = matching.retain_best_per_patch(per_patch(STANDALONE_KEYPOINTS));
        Ok(Self { original_size: (rgb.width(), rgb.height()), matching, standalone })
    }
}

/// How the points of a frame were chosen.
#[derive(Clone, Debug, PartialEq)]
pub enum PointSource {
    /// Epipolar inliers of the matches with the previous frame.
    Matched {
        /// Mutual matches.
        matches: usize,
        /// Of them, inliers.
        inliers: usize,
    },
    /// The standalone keypoints, and why.
    Standalone {
        /// Why matching was not used.
        reason: String,
    },
}

/// Options of the point selection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SelectOptions {
    /// The epipolar filter.
    pub method: Method,
    /// Fewest inliers kept before falling back.
    pub min_inliers: usize,
    /// Seed of the robust estimator's sampling.
    pub seed: u64,
}

impl Default for SelectOptions {
    /// The reference: LMedS, at least 200 inliers.
    fn default() -> Self {
        Self { method: Method::LMedS, min_inliers: MIN_INLIERS, seed: 0 }
    }
}

/// The chosen points `(x, y)` in 640x480 coordinates, in the reference's order, and how they were chosen.
#[derive(Clone, Debug, PartialEq)]
pub struct FramePoints {
    /// Points (column, row).
    pub points_xy: Vec<(f32, f32)>,
    /// Matched or standalone.
    pub source: PointSource,
}

fn standalone(current: &FrameFeatures, reason: String) -> FramePoints {
    let points_xy = current.standalone.keypoints.iter().map(|k| (k.x, k.y)).collect();
    FramePoints { points_xy, source: PointSource::Standalone { reason } }
}

/// The points of `current` given the previous frame of its sequence (`None` for a sequence's first frame).
pub fn select_points(
    current: &FrameFeatures,
    previous: Option<&FrameFeatures>,
    options: &SelectOptions,
) -> FramePoints {
    let Some(previous) = previous else {
        return standalone(current, "first frame of its sequence".into());
    };
    if previous.original_size != current.original_size {
        let ((w0, h0), (w1, h1)) = (previous.original_size, current.original_size);
        return standalone(current, format!("the previous frame is {w0}x{h0}, this one {w1}x{h1}: not one camera"));
    }
    let matches = mutual_matches(&current.matching.descriptors, &previous.matching.descriptors);
    if matches.len() < MIN_MATCHES {
        return standalone(current, format!("{} matches, fewer than {MIN_MATCHES}", matches.len()));
    }
    let point = |f: &Features, i: usize| (f64::from(f.keypoints[i].x), f64::from(f.keypoints[i].y));
    let p_cur: Vec<(f64, f64)> = matches.iter().map(|m| point(&current.matching, m.0)).collect();
    let p_prev: Vec<(f64, f64)> = matches.iter().map(|m| point(&previous.matching, m.1)).collect();
    let Some(fit) = estimate(&p_cur, &p_prev, options.method, options.seed) else {
        return standalone(current, "no fundamental matrix fits the matches (degenerate geometry)".into());
    };
    let inliers = fit.inlier_count();
    if inliers < options.min_inliers {
        return standalone(current, format!("{inliers} epipolar inliers, fewer than {}", options.min_inliers));
    }
    let points_xy = matches
        .iter()
        .zip(&fit.inliers)
        .filter(|(_, inlier)| **inlier)
        .map(|(m, _)| {
            let k = &current.matching.keypoints[m.0];
            (k.x, k.y)
        })
        .collect();
    FramePoints { points_xy, source: PointSource::Matched { matches: matches.len(), inliers } }
}
