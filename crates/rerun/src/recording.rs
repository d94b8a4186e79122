//! [`Recording`]: a `.rrd` file written frame by frame.

use std::path::{Path, PathBuf};

use rerun::{
    Color, DepthImage, Image, LineStrips3D, Pinhole, Points2D, Points3D, RecordingStream, RecordingStreamBuilder,
    TextLog, Transform3D, ViewCoordinates, datatypes::ChannelDatatype,
};
use uwdepth_core::camera::{CameraIntrinsics, Pose, grid_to_image};
use uwdepth_core::io::atomic::AtomicPath;
use uwdepth_core::{DepthMap, Grid};
use uwdepth_viz::{Colormap, quantise};

use crate::error::{RerunError, Result};
use crate::frame::{Frame, Priors};
use crate::paths;

/// Radius of a prior point in the image, in the image's pixels.
const PRIOR_RADIUS_PX: f32 = 3.0;
/// Radius of a cloud point in the 3-D view, in screen points (a negative radius is in UI points for Rerun).
const CLOUD_RADIUS_UI: f32 = -1.5;
/// Rerun's pixel coordinates start at the top-left corner of the first pixel; uwdepth's at its centre.
const PIXEL_CENTRE: f64 = 0.5;

/// A Rerun recording being written. Log frames with [`log_frame`](Self::log_frame), then call
/// [`finish`](Self::finish): only then does the file appear under its name.
pub struct Recording {
    stream: RecordingStream,
    target: AtomicPath,
    trajectory: Vec<[f32; 3]>,
    world_logged: bool,
    frames: usize,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording").field("path", &self.target.path()).field("frames", &self.frames).finish()
    }
}

impl Recording {
    /// Starts a recording for `path` (written to a hidden temporary file beside it). `application` names the
    /// recording in the viewer (e.g. `uwdepth infer`).
    pub fn create(path: &Path, application: &'static str) -> Result<Self> {
        let target = AtomicPath::new(path);
        let stream = RecordingStreamBuilder::new(application)
            .save(target.temporary())
            .map_err(|e| sdk_error(path, "creating the recording", e))?;
        Ok(Self { stream, target, trajectory: Vec::new(), world_logged: false, frames: 0 })
    }

    /// The target path.
    pub fn path(&self) -> &Path {
        self.target.path()
    }

    /// How many frames were logged.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Logs one frame at its index on the `frame` timeline (and its stamp on `stamp`).
    pub fn log_frame(&mut self, frame: &Frame<'_>) -> Result<()> {
        self.check(frame)?;
        if !self.world_logged {
            // The first frame decides: with a pose the world is the poses' frame (z up, as synth's and most
            // SLAM maps), without one the camera's optical frame is the world.
            let world = if frame.pose.is_some() { ViewCoordinates::RIGHT_HAND_Z_UP() } else { ViewCoordinates::RDF() };
            self.log_static(paths::WORLD, &world)?;
            self.world_logged = true;
        }
        self.stream.set_time_sequence(paths::FRAME_TIMELINE, frame.index as i64);
        if let Some(ns) = frame.stamp_ns {
            self.stream.set_timestamp_nanos_since_epoch(paths::STAMP_TIMELINE, ns);
        }
        if let Some(pose) = &frame.pose {
            self.log(paths::CAMERA, &camera_transform(pose))?;
            let p = pose.position;
            self.trajectory.push([p.x as f32, p.y as f32, p.z as f32]);
            self.log(paths::TRAJECTORY, &LineStrips3D::new([self.trajectory.clone()]))?;
        }
        if let Some(rgb) = frame.rgb {
            let size = (rgb.width(), rgb.height());
            if let Some(k) = &frame.camera {
                self.log(paths::IMAGE, &pinhole(&k.resized(size.0, size.1)))?;
            }
            self.log(paths::IMAGE, &Image::from_rgb24(rgb.as_raw().to_vec(), resolution(size)))?;
            if let Some(priors) = &frame.priors {
                self.log(paths::PRIORS, &prior_points(priors, size))?;
            }
        }
        if let Some(depth) = frame.depth_m {
            if let Some(k) = &frame.camera {
                self.log(paths::DEPTH, &pinhole(&k.resized(depth.width(), depth.height())))?;
            }
            self.log(paths::DEPTH, &depth_image(depth))?;
        }
        if let Some(s1) = frame.s1_depth_m {
            self.log(paths::S1, &depth_image(s1))?;
        }
        if let Some(s2) = frame.s2_proximity {
            let image =
                Image::from_elements(s2.as_slice(), resolution((s2.width(), s2.height())), rerun::ColorModel::L);
            self.log(paths::S2, &image)?;
        }
        if let Some(sigma) = frame.sigma_m {
            self.log(paths::SIGMA, &depth_image(sigma))?;
        }
        if let Some(truth) = frame.ground_truth_m {
            self.log(paths::GROUND_TRUTH, &depth_image(truth))?;
            if let Some(depth) = frame.depth_m.filter(|d| d.width() == truth.width() && d.height() == truth.height()) {
                self.log(paths::ABS_ERROR, &depth_image(&abs_error(depth, truth)?))?;
            }
        }
        if let Some(cloud) = &frame.cloud {
            let path = if cloud.in_world_frame { paths::WORLD_POINTS } else { paths::CAMERA_POINTS };
            let points = Points3D::new(cloud.points.iter().map(|p| p.xyz_m))
                .with_colors(cloud.points.iter().map(|p| Color::from_rgb(p.rgb[0], p.rgb[1], p.rgb[2])))
                .with_radii([CLOUD_RADIUS_UI]);
            self.log(path, &points)?;
        }
        let priors = frame.priors.map_or(0, |p| p.points.len());
        self.log(paths::LOG, &TextLog::new(format!("{}: {priors} priors", frame.name)))?;
        self.frames += 1;
        Ok(())
    }

    /// Flushes the recording, closes the file and renames it over the target.
    pub fn finish(self) -> Result<PathBuf> {
        let Self { stream, target, .. } = self;
        stream.flush_blocking().map_err(|e| sdk_error(target.path(), "flushing the recording", e))?;
        // Dropping the last handle closes the file sink (its writer thread ends with the stream).
        drop(stream);
        let path = target.path().to_path_buf();
        target.commit()?;
        Ok(path)
    }

    fn check(&self, frame: &Frame<'_>) -> Result<()> {
        let bad = |reason: String| RerunError::Frame {
            path: self.target.path().to_path_buf(),
            frame: frame.name.to_string(),
            reason,
        };
        if let Some(k) = &frame.camera {
            let finite = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite());
            if !finite || k.fx <= 0.0 || k.fy <= 0.0 || k.width == 0 || k.height == 0 {
                return Err(bad(format!("unusable intrinsics {k:?}")));
            }
        }
        if let Some(priors) = &frame.priors
            && (priors.grid_size.0 == 0 || priors.grid_size.1 == 0)
        {
            return Err(bad("the prior grid is empty".into()));
        }
        Ok(())
    }

    fn log(&self, path: &str, what: &impl rerun::AsComponents) -> Result<()> {
        self.stream.log(path, what).map_err(|e| sdk_error(self.target.path(), "logging", e))
    }

    fn log_static(&self, path: &str, what: &impl rerun::AsComponents) -> Result<()> {
        self.stream.log_static(path, what).map_err(|e| sdk_error(self.target.path(), "logging", e))
    }
}

fn sdk_error(path: &Path, what: &'static str, e: impl std::fmt::Display) -> RerunError {
    RerunError::Sdk { path: path.to_path_buf(), what, reason: e.to_string() }
}

fn resolution((width, height): (usize, usize)) -> [u32; 2] {
    [u32::try_from(width).unwrap_or(u32::MAX), u32::try_from(height).unwrap_or(u32::MAX)]
}

/// The intrinsics as Rerun's pinhole (column-major projection, principal point in corner-origin pixels).
fn pinhole(k: &CameraIntrinsics) -> Pinhole {
    let (fx, fy) = (k.fx as f32, k.fy as f32);
    let (cx, cy) = ((k.cx + PIXEL_CENTRE) as f32, (k.cy + PIXEL_CENTRE) as f32);
    Pinhole::new([[fx, 0.0, 0.0], [0.0, fy, 0.0], [cx, cy, 1.0]]).with_resolution([k.width as f32, k.height as f32])
}

/// The camera-to-world pose: the rotation's columns are the camera axes in the world.
fn camera_transform(pose: &Pose) -> Transform3D {
    let r = &pose.rotation.rows;
    let column = |j: usize| {
        let pick = |row: &uwdepth_core::geometry::Vec3| [row.x, row.y, row.z][j] as f32;
        [pick(&r[0]), pick(&r[1]), pick(&r[2])]
    };
    let p = pose.position;
    Transform3D::from_translation_mat3x3([p.x as f32, p.y as f32, p.z as f32], [column(0), column(1), column(2)])
}

/// Metres, 1 unit = 1 m, as a depth image (Rerun unprojects it under a pinhole).
fn depth_image(depth: &DepthMap) -> DepthImage {
    let bytes: Vec<u8> = depth.as_slice().iter().flat_map(|v| v.to_le_bytes()).collect();
    DepthImage::from_data_type_and_bytes(bytes, resolution((depth.width(), depth.height())), ChannelDatatype::F32)
        .with_meter(1.0)
}

/// |depth - truth| where both are finite and > 0, NaN elsewhere.
fn abs_error(depth: &DepthMap, truth: &DepthMap) -> Result<Grid<f32>> {
    let usable = |v: f32| v.is_finite() && v > 0.0;
    let values = depth
        .as_slice()
        .iter()
        .zip(truth.as_slice())
        .map(|(&d, &t)| if usable(d) && usable(t) { (d - t).abs() } else { f32::NAN })
        .collect();
    Ok(Grid::new(depth.width(), depth.height(), values)?)
}

/// The priors at their positions in an image of `image_size`, coloured by depth over the frame's range.
fn prior_points(priors: &Priors<'_>, image_size: (usize, usize)) -> Points2D {
    let depths = priors.points.iter().map(|p| p.depth_m).filter(|d| d.is_finite());
    let (near, far) = depths.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| (lo.min(d), hi.max(d)));
    let span = if far > near { far - near } else { 1.0 };
    let colour = |depth_m: f64| {
        let rgb = Colormap::InfernoR.lookup(((depth_m - near) / span) as f32).unwrap_or([0.0; 3]);
        Color::from_rgb(quantise(rgb[0]), quantise(rgb[1]), quantise(rgb[2]))
    };
    let positions = priors.points.iter().map(|p| {
        let (u, v) = grid_to_image(p.row, p.col, image_size, priors.grid_size);
        [(u + PIXEL_CENTRE) as f32, (v + PIXEL_CENTRE) as f32]
    });
    Points2D::new(positions).with_colors(priors.points.iter().map(|p| colour(p.depth_m))).with_radii([PRIOR_RADIUS_PX])
}
