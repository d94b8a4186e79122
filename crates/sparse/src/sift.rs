//! SIFT on the reference's 4x4 patch grid (spec §6), with kornia-imgproc's OpenCV-compatible detector.
//!
//! The image (640x480 for the reference) is cut into a 4x4 grid of patches with row edges `int(i·H/4)` and
//! column edges `int(j·W/4)`. Each patch is an image of its own for SIFT (OpenCV converts the numpy slice it is
//! given to grey, so nothing outside the patch is seen), with OpenCV's parameters: `nfeatures = n` (all keypoints
//! tied with the n-th response kept), `contrastThreshold = 0`, 3 octave layers, edge threshold 10, σ = 1.6, the
//! image doubled first. Keypoints are shifted by the patch origin.

use kornia_imgproc::features::{FirstOctave, SiftConfig, SiftWorkspace, sift_detect_and_compute};
use rayon::prelude::*;

use crate::error::SparseError;
use crate::gray::GrayImage;

/// Patches per side of the grid.
pub const GRID: usize = 4;
/// Keypoints per frame for matching (spec §6: 1000, so 62 per patch).
pub const MATCH_KEYPOINTS: usize = 1000;
/// Keypoints per frame without matching (spec §6: 400, so 25 per patch).
pub const STANDALONE_KEYPOINTS: usize = 400;
/// SIFT descriptor length.
pub const DESCRIPTOR_LEN: usize = 128;

/// The reference's per-patch budget for a frame budget (`int(n / 16)`).
pub fn per_patch(frame_budget: usize) -> usize {
    frame_budget / (GRID * GRID)
}

/// One keypoint in image coordinates (`x` = column, `y` = row, pixel centres at integers as in OpenCV).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Column (sub-pixel).
    pub x: f32,
    /// Row (sub-pixel).
    pub y: f32,
    /// Diameter of the neighbourhood (pixels).
    pub size: f32,
    /// Orientation in degrees.
    pub angle: f32,
    /// Contrast response.
    pub response: f32,
    /// OpenCV's packed octave.
    pub octave: i32,
    /// Patch index `row · 4 + col` of the grid.
    pub patch: usize,
}

/// Keypoints and their descriptors (`keypoints.len() · 128` values, row-major).
#[derive(Clone, Debug, Default)]
pub struct Features {
    /// Keypoints, patch by patch in the detector's order.
    pub keypoints: Vec<Keypoint>,
    /// Descriptors.
    pub descriptors: Vec<f32>,
}

impl Features {
    /// The best `n` keypoints of every patch by response, with all those tied with the n-th kept, in the same
    /// order: what the detector returns with a budget of `n` (OpenCV's `retainBest`), when `self` came from a
    /// budget of at least `n`. Saves detecting twice.
    pub fn retain_best_per_patch(&self, n: usize) -> Self {
        let mut keep = vec![false; self.keypoints.len()];
        for patch in 0..GRID * GRID {
            let members: Vec<usize> = (0..self.keypoints.len()).filter(|&i| self.keypoints[i].patch == patch).collect();
            if members.len() <= n || n == 0 {
                for &i in &members {
                    keep[i] = true;
                }
                continue;
            }
            let mut responses: Vec<f32> = members.iter().map(|&i| self.keypoints[i].response).collect();
            responses.sort_by(|a, b| b.total_cmp(a));
            let cutoff = responses[n - 1];
            for &i in &members {
                keep[i] = self.keypoints[i].response >= cutoff;
            }
        }
        let mut out = Self::default();
        for (i, k) in self.keypoints.iter().enumerate().filter(|(i, _)| keep[*i]) {
            out.keypoints.push(*k);
            out.descriptors.extend_from_slice(self.descriptor(i));
        }
        out
    }

    /// Descriptor `i`.
    pub fn descriptor(&self, i: usize) -> &[f32] {
        &self.descriptors[i * DESCRIPTOR_LEN..(i + 1) * DESCRIPTOR_LEN]
    }
}

/// SIFT on every patch of the grid, `n_per_patch` keypoints each (patches run in parallel).
pub fn detect_grid(gray: &GrayImage, n_per_patch: usize) -> Result<Features, SparseError> {
    let config = SiftConfig { n_features: n_per_patch, contrast_threshold: 0.0, ..SiftConfig::default() };
    let patches: Vec<(usize, usize, usize, usize, usize)> = (0..GRID * GRID)
        .map(|k| {
            let (i, j) = (k / GRID, k % GRID);
            let (r0, r1) = (i * gray.height / GRID, (i + 1) * gray.height / GRID);
            let (c0, c1) = (j * gray.width / GRID, (j + 1) * gray.width / GRID);
            (k, r0, c0, c1 - c0, r1 - r0)
        })
        .collect();
    let per_patch: Result<Vec<Features>, SparseError> = patches
        .par_iter()
        .map_init(SiftWorkspace::new, |workspace, &(k, r0, c0, w, h)| {
            let pixels = gray.crop_f32(r0, c0, w, h);
            let found =
                sift_detect_and_compute(workspace, &pixels, w, h, &config, FirstOctave::Double, usize::MAX, false)
                    .map_err(|e| SparseError::Sift { width: w, height: h, reason: e.to_string() })?;
            let keypoints = found
                .keypoints
                .iter()
                .map(|kp| Keypoint {
                    x: kp.x + c0 as f32,
                    y: kp.y + r0 as f32,
                    size: kp.size,
                    angle: kp.angle,
                    response: kp.response,
                    octave: kp.octave,
                    patch: k,
                })
                .collect();
            Ok(Features { keypoints, descriptors: found.descriptors })
        })
        .collect();
    let mut all = Features::default();
    for f in per_patch? {
        all.keypoints.extend(f.keypoints);
        all.descriptors.extend(f.descriptors);
    }
    Ok(all)
}
