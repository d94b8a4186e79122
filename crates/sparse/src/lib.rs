//! # uwdepth-sparse
//!
//! Sparse metric depth points for UDFNet's priors, framework-free.
//!
//! * [`gray`] and [`sift`]: the reference extractor's front end (spec §6): OpenCV's grey conversion and SIFT on
//!   a 4x4 patch grid of the 640x480 image.
//! * [`lookup`]: the depth of keypoints in the ground truth, as the reference reads it.

pub mod error;
pub mod gray;
pub mod lookup;
pub mod sift;

pub use error::SparseError;
pub use gray::GrayImage;
pub use sift::{Features, Keypoint, detect_grid};
