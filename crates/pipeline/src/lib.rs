//! # uwdepth-pipeline
//!
//! uwdepth as a library: [`DepthEstimator`] loads UDFNet once, then turns one camera image and its sparse depth
//! priors into metric depth, a per-pixel uncertainty σ and a validity mask ([`DepthEstimate`]), one frame or a
//! batch at a time; [`cloud`] turns depth into coloured point clouds; [`evaluation`] runs `uwdepth eval`'s methods,
//! protocols, σ scores and prior sweep over frames with ground truth; [`ros_frame`] matches ROS 2 camera, camera
//! info, prior and pose messages by stamp and makes the depth, σ and cloud messages, and [`bag`] runs that over a
//! ROS 2 bag. `uwdepth infer`, `eval`, `bag` and `ros2` are built on it, so a robot node or a user's program
//! computes exactly what the command line does.
//!
//! ## Coordinates
//!
//! * The camera image is `W x H` pixels; pixel `(row, col)` has its centre at image point `(u, v) = (col, row)`.
//! * The network sees the image **stretched** to 640x480 (Pillow bicubic, as the authors trained it) and returns
//!   depth on the prior grid, 320x240 (columns x rows). Grid pixel `(row, col)` covers the image around
//!   `u = (col + 0.5) · W / 320 − 0.5`, `v = (row + 0.5) · H / 240 − 0.5`
//!   ([`uwdepth_core::camera::grid_to_image`]; the inverse is [`uwdepth_core::camera::image_to_grid`]).
//! * Priors come in grid coordinates ([`Priors::Grid`], as the priors CSVs hold them) or in camera pixels
//!   ([`Priors::Image`], mapped with `image_to_grid`).
//! * [`DepthEstimate::depth_at_camera_m`] resamples the depth to `W x H` bilinearly with those pixel centres;
//!   the outer half grid pixel holds the edge value.
//!
//! ## Example
//!
//! ```
//! use uwdepth_core::io::prior_csv::read_sparse_priors;
//! use uwdepth_core::io::rgb::read_rgb;
//! use uwdepth_pipeline::{DepthEstimator, EstimatorOptions, Priors, default_device};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # if !uwdepth_testkit::shared_available("uwdepth_pipeline (crate example)") { return Ok(()); }
//! # let weights = uwdepth_testkit::reference_path("uw_1.pth");
//! # let frames = uwdepth_testkit::examples_dir();
//! // Once: the weights (the authors' .pth or a .safetensors checkpoint) on the CPU.
//! let (estimator, _unused_keys) = DepthEstimator::load(&weights, &default_device(), EstimatorOptions::default())?;
//!
//! // Per frame: the image and its priors (here an example frame and its prior CSV, grid coordinates).
//! let image = read_rgb(&frames.join("rgb/0000.tiff"))?;
//! let priors = Priors::Grid(read_sparse_priors(&frames.join("features/0000_features.csv"))?.points);
//! let estimate = estimator.estimate(&image, &priors, None)?;
//!
//! assert_eq!((estimate.depth_m.width(), estimate.depth_m.height()), (320, 240));
//! let sigma_m = estimate.sigma_m.as_ref().expect("σ is computed by default");
//! assert!(sigma_m.as_slice().iter().all(|s| s.is_finite() && *s >= 0.0));
//! let full_m = estimate.depth_at_camera_m()?; // 968x608, the camera's resolution
//! assert_eq!((full_m.width(), full_m.height()), (image.width(), image.height()));
//! # Ok(())
//! # }
//! ```

pub mod bag;
pub mod cloud;
pub mod default_model;
pub mod error;
pub mod estimator;
pub mod evaluation;
pub mod ros_frame;

pub use cloud::{CloudOptions, PointCloud, unproject};
pub use default_model::resolve_weights;
pub use error::{PipelineError, Result};
pub use estimator::{
    DepthEstimate, DepthEstimator, EstimatorOptions, ImagePoint, InputRef, NetworkInput, Priors, undistort_frame,
    undistort_grid_points, undistort_priors,
};
pub use uwdepth_core::camera::PlumbBob;
pub use uwdepth_core::camera::{CameraIntrinsics, Pose};
pub use uwdepth_model::{Device, LoadReport, default_device, device_from_name};
