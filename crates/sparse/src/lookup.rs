//! Depth of keypoints from a ground-truth map, as the reference extractor reads it (spec §6).
//!
//! The GT (968x608 for FLSea) is resized to the 320x240 prior grid with OpenCV's `INTER_NEAREST`
//! (source index `floor(i · in / out)`), keypoints found on the 640x480 image are scaled by 0.5, and the depth is
//! read at `(round(row), round(col))` with numpy's round-half-to-even. Points whose depth is ≤ 0 (or not finite)
//! are dropped.

use uwdepth_core::resize::opencv::resize_nearest;
use uwdepth_core::validity::is_valid_depth;
use uwdepth_core::{DepthMap, SparsePoint};

use crate::error::SparseError;

/// Rows of the prior grid.
pub const PRIOR_ROWS: usize = 240;
/// Columns of the prior grid.
pub const PRIOR_COLS: usize = 320;
/// Scale from the 640x480 detection image to the prior grid.
pub const DETECTION_TO_PRIOR: f64 = 0.5;

/// A ground-truth map resized to the prior grid once, for looking up many points.
#[derive(Clone, Debug)]
pub struct GroundTruthGrid {
    depth: DepthMap,
}

impl GroundTruthGrid {
    /// The GT at 320x240 (OpenCV nearest).
    pub fn new(depth_m: &DepthMap) -> Result<Self, SparseError> {
        Ok(Self { depth: resize_nearest(depth_m, PRIOR_COLS, PRIOR_ROWS)? })
    }

    /// Priors in the 240x320 grid for keypoints `(x, y)` of the 640x480 image, in order; points without a
    /// valid depth (or off the grid) are left out.
    pub fn priors(&self, points_xy: &[(f32, f32)]) -> Vec<SparsePoint> {
        points_xy
            .iter()
            .filter_map(|&(x, y)| {
                let row = f64::from(y) * DETECTION_TO_PRIOR;
                let col = f64::from(x) * DETECTION_TO_PRIOR;
                let (r, c) = (row.round_ties_even(), col.round_ties_even());
                if r < 0.0 || c < 0.0 || r as usize >= PRIOR_ROWS || c as usize >= PRIOR_COLS {
                    return None;
                }
                let d = self.depth.as_slice()[r as usize * PRIOR_COLS + c as usize];
                is_valid_depth(d).then_some(SparsePoint { row, col, depth_m: f64::from(d) })
            })
            .collect()
    }
}
