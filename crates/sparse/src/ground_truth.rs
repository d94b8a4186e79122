//! The reference extractor over a sequence of frames with ground truth (spec §6): per frame the SIFT grid, matching
//! with the previous frame of the same sequence, epipolar inliers (or standalone keypoints), and the depth read from
//! the ground truth at those points, written as the frame's prior CSV.

use std::path::PathBuf;

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::prior_csv::write_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_data::check_depth_fits_image;

use crate::SparseError;
use crate::extract::{FrameFeatures, PointSource, SelectOptions, select_points};
use crate::lookup::GroundTruthGrid;

/// One frame.
#[derive(Clone, Debug)]
pub struct GroundTruthFrame {
    /// The image.
    pub rgb: PathBuf,
    /// Its ground-truth depth map, or why it has none (the frame is then skipped with that reason).
    pub depth: Result<PathBuf, String>,
    /// Frames match with the previous frame only within one sequence.
    pub sequence: PathBuf,
    /// Where its prior file goes; `None`: only matched against (`--pair`'s first frame).
    pub target: Option<PathBuf>,
}

/// What happened to a frame.
#[derive(Debug)]
pub enum FrameOutcome<'a> {
    /// Its prior file was written with `priors` points chosen as `source` says.
    Written {
        /// Points written (keypoints with a valid depth).
        priors: usize,
        /// How the keypoints were chosen.
        source: &'a PointSource,
    },
    /// It has no ground truth to read depths from.
    NoDepth {
        /// Why.
        why: &'a str,
    },
    /// Reading it failed (the frame is skipped; the next frame starts a new match chain if its image failed).
    Failed {
        /// The error.
        error: &'a SparseError,
    },
    /// It was only matched against.
    MatchedOnly,
}

/// Counts over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GroundTruthSummary {
    /// Prior files written.
    pub written: usize,
    /// Frames that fell back to standalone keypoints.
    pub fallbacks: usize,
    /// Frames skipped.
    pub skipped: usize,
    /// Priors written in all.
    pub points: usize,
}

/// Runs the extractor over `frames` in order, calling `report` once per frame. A failing frame is reported and
/// skipped; a prior file that cannot be written stops the run with that error.
pub fn ground_truth_priors(
    frames: &[GroundTruthFrame],
    options: &SelectOptions,
    mut report: impl FnMut(&GroundTruthFrame, FrameOutcome<'_>),
) -> Result<GroundTruthSummary, SparseError> {
    let mut summary = GroundTruthSummary::default();
    let mut previous: Option<(PathBuf, FrameFeatures)> = None;
    for frame in frames {
        let detected = read_rgb(&frame.rgb)
            .map_err(SparseError::from)
            .and_then(|rgb| Ok(((rgb.width(), rgb.height()), FrameFeatures::detect(&rgb)?)));
        let (rgb_size, features) = match detected {
            Ok(f) => f,
            Err(error) => {
                report(frame, FrameOutcome::Failed { error: &error });
                summary.skipped += 1;
                previous = None;
                continue;
            }
        };
        let prev = previous.as_ref().filter(|(seq, _)| *seq == frame.sequence).map(|(_, f)| f);
        let chosen = select_points(&features, prev, options);
        previous = Some((frame.sequence.clone(), features));
        let Some(target) = &frame.target else {
            report(frame, FrameOutcome::MatchedOnly);
            continue;
        };
        let depth_path = match &frame.depth {
            Ok(path) => path,
            Err(why) => {
                report(frame, FrameOutcome::NoDepth { why });
                summary.skipped += 1;
                continue;
            }
        };
        let grid = read_depth(depth_path).map_err(SparseError::from).and_then(|d| {
            check_depth_fits_image(depth_path, (d.width(), d.height()), &frame.rgb, rgb_size)?;
            GroundTruthGrid::new(&d)
        });
        let grid = match grid {
            Ok(g) => g,
            Err(error) => {
                report(frame, FrameOutcome::Failed { error: &error });
                summary.skipped += 1;
                continue;
            }
        };
        let priors = grid.priors(&chosen.points_xy);
        if let Some(dir) = target.parent() {
            std::fs::create_dir_all(dir).map_err(|e| uwdepth_core::CoreError::io(dir, "create", e))?;
        }
        write_sparse_priors(target, &priors)?;
        summary.written += 1;
        summary.points += priors.len();
        if matches!(chosen.source, PointSource::Standalone { .. }) {
            summary.fallbacks += 1;
        }
        report(frame, FrameOutcome::Written { priors: priors.len(), source: &chosen.source });
    }
    Ok(summary)
}
