//! # uwdepth-rerun
//!
//! Rerun recordings (`.rrd`) of uwdepth's frames, written without a viewer: `Recording` takes one [`Frame`]
//! at a time (the RGB image, the sparse priors as 2-D points, S1/S2, the depth as a depth image under the
//! camera's pinhole model, σ, ground truth, the point cloud, the camera pose) and logs it on the `frame` timeline
//! (and `stamp`, when the frame has a time stamp). Open the file with `rerun depth.rrd` (the viewer from
//! `pip install rerun-sdk`, the version in [`RERUN_VERSION`]).
//!
//! Entity paths ([`paths`]):
//!
//! | path | what | archetype |
//! |---|---|---|
//! | `world` | the world frame: right-handed z up when poses are known, else the camera's optical frame (x right, y down, z forward) | ViewCoordinates (static) |
//! | `world/camera` | the camera-to-world pose | Transform3D |
//! | `world/camera/image` | the camera intrinsics at the image's resolution, and the image | Pinhole, Image |
//! | `world/camera/image/priors` | the sparse priors, coloured by depth (inferno_r, near = bright) | Points2D |
//! | `world/camera/depth` | the intrinsics at the depth's resolution, and the depth in metres | Pinhole, DepthImage |
//! | `world/camera/points`, `world/points` | the point cloud in the camera's or the world frame | Points3D |
//! | `world/trajectory` | the camera centres so far | LineStrips3D |
//! | `s1`, `s2` | S1 (metres) and S2 (proximity, 0-1) | DepthImage, Image |
//! | `sigma`, `ground_truth`, `abs_error` | σ, ground truth and the absolute error, metres | DepthImage |
//! | `log` | one line per frame: its name and prior count | TextLog |
//!
//! Pixel coordinates: uwdepth puts pixel centres at whole numbers (column `u`, row `v`, 0 = the centre of the
//! first pixel); Rerun puts the top-left corner of the first pixel at 0, so principal points and 2-D points are
//! logged at `u + 0.5`, `v + 0.5`.
//!
//! The file is written beside its target under a hidden temporary name and renamed over it by
//! `Recording::finish`; a run that fails or is killed leaves the target as it was.
//!
//! The writer is behind this crate's feature `sdk` (and `uwdepth`'s feature `rerun`), so that the workspace builds
//! without the Rerun SDK by default; the frame type and the entity paths are always there.

mod error;
mod frame;
pub mod paths;
#[cfg(feature = "sdk")]
pub mod read;
#[cfg(feature = "sdk")]
mod recording;

pub use error::{RerunError, Result};
pub use frame::{Cloud, Frame, Priors};
#[cfg(feature = "sdk")]
pub use recording::Recording;

/// The Rerun version whose SDK writes the files (a viewer of the same minor version reads them).
pub const RERUN_VERSION: &str = "0.36";
