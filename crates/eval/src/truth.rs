//! The ground truth of one frame, at the two resolutions the protocols use.

use uwdepth_core::validity::{Target, valid_mask};
use uwdepth_core::{DepthMap, Grid, Mask};

use crate::EvalError;

/// Ground truth of one frame.
#[derive(Clone, Debug)]
pub struct GroundTruth {
    /// At the network's output size (240x320): Pillow-nearest resized, invalid pixels replaced by the max, and
    /// the mask of the valid ones; what `test.py` pools (spec §2.3, §7).
    pub target: Target,
    /// At the file's own resolution (FLSea: 968x608), metres, invalid = 0 (or NaN/negative); what the per-image
    /// protocol compares the bilinearly upsampled prediction with.
    pub full_depth_m: DepthMap,
    /// Valid pixels of `full_depth_m` (derived once here; every method evaluated on the frame reads it).
    pub full_mask: Mask,
}

impl GroundTruth {
    /// The pair, checking that the full-resolution map has at least one valid pixel.
    pub fn new(target: Target, full_depth_m: DepthMap, origin: &str) -> Result<Self, EvalError> {
        let full_mask = valid_mask(&full_depth_m);
        if !full_mask.as_slice().iter().any(|&v| v) {
            return Err(EvalError::NoValidDepth { origin: origin.to_string() });
        }
        Ok(Self { target, full_depth_m, full_mask })
    }

    /// The 240x320 target with invalid pixels set to 0 (for drawing: invalid pixels show in the "bad" colour).
    pub fn target_with_invalid_zero(&self) -> Grid<f32> {
        let mut depth = self.target.depth_m.clone();
        for (d, &valid) in depth.as_mut_slice().iter_mut().zip(self.target.mask.as_slice()) {
            if !valid {
                *d = 0.0;
            }
        }
        depth
    }
}
