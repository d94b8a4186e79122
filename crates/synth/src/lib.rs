//! # uwdepth-synth
//!
//! Synthetic underwater sequences with exact depth, camera poses and intrinsics, for training demos,
//! pre-training, ground-truth pairs for the prior pipeline and tests with known answers. Framework-free and
//! CPU-only: every pixel is ray cast on all cores with rayon.
//!
//! How the parts fit:
//!
//! 1. [`trajectory`] plans the camera's horizontal path: a forward-looking meandering transect (pitch 10–40°
//!    down, smooth yaw, ~0.3 m/s at 10 Hz) or downward-looking lawnmower lanes.
//! 2. [`scene`] builds a seeded procedural scene around it: a [`heightfield`] seafloor (relief, sand ripples,
//!    boulders, canyon walls) and analytic [`shapes`] (cubes, pyramids, tables, pipes, pier pillars), kept clear
//!    of the cameras, and gives each frame its camera-to-world [`Pose`] at 1–3 m altitude.
//! 3. [`render`] casts a ray through every pixel centre: the hit's ray parameter is the exact z-depth. Surface
//!    radiance is albedo ([`material`], procedural textures fixed to the world) times downwelling light
//!    attenuated with water depth (plus optional caustics and vehicle lights); the water column between surface
//!    and camera follows the revised image formation model ([`water`]). Then the camera: exposure, vignetting,
//!    blur, sensor noise, gamma, 8 bits.
//! 4. [`sequence`] writes frames in the FLSea layout with an index CSV, TUM-format poses, intrinsics and,
//!    optionally, sparse priors sampled from the depth ([`priors`]).
//!
//! Everything is a pure function of the seeds: the same configuration writes identical files on any number of
//! threads.

pub mod error;
pub mod heightfield;
pub mod material;
pub mod math;
pub mod noise;
pub mod priors;
pub mod render;
pub mod scene;
pub mod sequence;
pub mod shapes;
pub mod trajectory;
pub mod water;

pub use error::SynthError;
pub use render::{Frame, RenderConfig, Shot, render};
pub use scene::{Scene, SceneConfig, SceneKind};
pub use sequence::{SequenceConfig, SequenceSummary, read_tum_poses, write_sequence};
pub use trajectory::Motion;
pub use uwdepth_core::camera::{CameraIntrinsics, Pose};
pub use water::Water;
