//! # uwdepth-core
//!
//! The framework-free base of uwdepth: the types every other crate exchanges and the file formats they come in.
//!
//! * [`image`]: [`RgbImage`] (8-bit interleaved RGB) and [`Grid`] (single channel: [`DepthMap`] in metres,
//!   [`Mask`]). Pixel coordinates are `(row, col)`, row-major.
//! * [`io`]: RGB (TIFF/PNG/JPEG), depth (float32 TIFF m, 16-bit PNG mm, `.npy` m), sparse-prior CSVs, and atomic
//!   writes. Errors name the file and what is wrong.
//! * [`resize`]: Pillow- and OpenCV-exact resizes, so inputs are bit-identical to the authors' PyTorch pipeline.
//! * [`camera`]: the camera model ([`CameraIntrinsics`], [`Pose`]) on the 3-D types of [`geometry`].
//! * [`validity`]: the validity rule (`depth > 0`, finite) and the reference's `ReplaceInvalid("max")`.
//! * [`rng`]: a seeded, version-stable RNG for reproducible prior subsets.
//! * [`malloc`]: glibc's malloc thresholds for per-frame buffers (the program restarts itself with them).
//!
//! Dense prior maps live in `uwdepth-dense-priors`, datasets in `uwdepth-data`, metrics in `uwdepth-metrics`,
//! colour maps in `uwdepth-viz`; none of them depends on a deep-learning framework.

pub mod camera;
pub mod error;
pub mod geometry;
pub mod image;
pub mod io;
pub mod kill_points;
pub mod malloc;
pub mod resize;
pub mod rng;
pub mod validity;

pub use camera::{CameraIntrinsics, Pose};
pub use error::{CoreError, Result};
pub use image::{DepthMap, Grid, Mask, RgbImage, RgbPlanes};
pub use io::prior_csv::{SparsePoint, SparsePriors};
