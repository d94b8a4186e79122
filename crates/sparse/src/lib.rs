//! # uwdepth-sparse
//!
//! Sparse metric depth points for UDFNet's priors, framework-free.
//!
//! * [`gray`] and [`sift`]: the reference extractor's front end (spec §6): OpenCV's grey conversion and SIFT on
//!   a 4x4 patch grid of the 640x480 image.
//! * [`matching`]: brute-force L2 mutual nearest neighbours, and [`fundamental`]: the epipolar filter
//!   (7-point solver in LMedS, as the reference, or RANSAC with a pixel threshold).
//! * [`lookup`]: the depth of keypoints in the ground truth, as the reference reads it.
//! * [`triangulate`]: priors without ground truth, from a rectified stereo pair's disparity or from two
//!   views with a known relative pose (cheirality, reprojection and parallax filters, per-point uncertainty).
//! * [`extract`]: the whole reference extractor for one frame and its predecessor, with its fallback to
//!   standalone keypoints.

pub mod error;
pub mod extract;
pub mod fundamental;
pub mod gray;
pub mod ground_truth;
pub mod linalg;
pub mod lookup;
pub mod map_projection;
pub mod matching;
pub mod sift;
pub mod sources;
pub mod triangulate;

pub use error::SparseError;
pub use extract::{FrameFeatures, FramePoints, PointSource, SelectOptions, select_points};
pub use gray::GrayImage;
pub use sift::{Features, Keypoint, detect_grid};
