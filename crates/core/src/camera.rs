//! The camera model shared by every crate: pinhole [`CameraIntrinsics`] and camera-to-world [`Pose`]s.
//!
//! Conventions (OpenCV's and ROS's optical frame): camera axes x right, y down, z forward along the optical axis.
//! Pixel `(row, col)` has its centre at image coordinates `(u, v) = (col, row)`, so the principal point of a
//! centred camera is `((width - 1) / 2, (height - 1) / 2)`, and the image spans `u` from -0.5 to `width - 0.5`.
//! Poses map camera coordinates to world coordinates (metres).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::CoreError;
use crate::geometry::{Mat3, Ray, Vec3};

mod camera_info;
pub mod distortion;

pub use distortion::PlumbBob;

/// The largest focal length an intrinsics file may give (pixels): a 0.1° field of view across 16384 pixels.
pub const MAX_FOCAL_PX: f64 = 1.0e7;
/// The largest image side an intrinsics file may give (pixels).
pub const MAX_IMAGE_SIDE: usize = 16384;
/// FLSea's image width.
pub const FLSEA_WIDTH: usize = 968;
/// FLSea's image height.
pub const FLSEA_HEIGHT: usize = 608;
/// Default horizontal field of view in degrees (a typical wide underwater housing; FLSea's exact intrinsics are
/// not part of our data).
pub const DEFAULT_HFOV_DEG: f64 = 70.0;

/// Pinhole intrinsics in pixels of a `width x height` image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    /// Image width (columns).
    pub width: usize,
    /// Image height (rows).
    pub height: usize,
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point column (`u`).
    pub cx: f64,
    /// Principal point row (`v`).
    pub cy: f64,
}

impl CameraIntrinsics {
    /// A centred camera of square pixels with horizontal field of view `hfov_deg`.
    pub fn from_hfov(width: usize, height: usize, hfov_deg: f64) -> Result<Self, CoreError> {
        let bad = |reason: String| CoreError::Camera { source_name: "camera".into(), reason };
        if width < 2 || height < 2 {
            return Err(bad(format!("image size {width}x{height}: expected at least 2x2 pixels")));
        }
        if !(1.0..179.0).contains(&hfov_deg) {
            return Err(bad(format!("horizontal field of view {hfov_deg}: expected 1 to 179 degrees")));
        }
        let f = (width as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        let k = Self { width, height, fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 };
        k.check().map_err(bad)?;
        Ok(k)
    }

    /// FLSea's 968x608 with the default field of view.
    pub fn flsea_like() -> Self {
        let f = (FLSEA_WIDTH as f64 / 2.0) / (DEFAULT_HFOV_DEG.to_radians() / 2.0).tan();
        Self {
            width: FLSEA_WIDTH,
            height: FLSEA_HEIGHT,
            fx: f,
            fy: f,
            cx: (FLSEA_WIDTH as f64 - 1.0) / 2.0,
            cy: (FLSEA_HEIGHT as f64 - 1.0) / 2.0,
        }
    }

    /// Reads intrinsics from our JSON (`.json`: `{"width", "height", "fx", "fy", "cx", "cy"}`, as `uwdepth synth`
    /// writes `intrinsics.json`) or a ROS `camera_info` YAML (`.yaml`/`.yml`, the `camera_calibration` format:
    /// `image_width`, `image_height`, `camera_matrix`), and checks the values ([`CameraIntrinsics::check`]).
    /// Non-zero distortion coefficients are refused: these intrinsics are for undistorted (rectified) images;
    /// [`CameraIntrinsics::read_calibration`] returns them.
    pub fn read(path: &Path) -> Result<Self, CoreError> {
        match Self::read_calibration(path)? {
            (k, None) => Ok(k),
            (_, Some(d)) => Err(Self::file_error(
                path,
                format!(
                    "plumb_bob distortion {:?} is not zero: rectify the images first (e.g. with ROS image_proc or \
                     OpenCV undistort), or give the file where undistortion is offered (infer --intrinsics)",
                    [d.k1, d.k2, d.p1, d.p2, d.k3]
                ),
            )),
        }
    }

    /// Reads our intrinsics JSON ([`CameraIntrinsics::read`]).
    pub fn read_json(path: &Path) -> Result<Self, CoreError> {
        let bytes = std::fs::read(path).map_err(|e| CoreError::io(path, "read", e))?;
        let k: Self = serde_json::from_slice(&bytes).map_err(|e| {
            Self::file_error(path, format!("expected {{\"width\", \"height\", \"fx\", \"fy\", \"cx\", \"cy\"}}: {e}"))
        })?;
        k.check().map_err(|reason| Self::file_error(path, reason))?;
        Ok(k)
    }

    /// Reads intrinsics with their lens distortion: a ROS `camera_info` YAML (`.yaml`/`.yml`) with a `plumb_bob`
    /// (or zero) distortion, or our JSON (no distortion). `None` when the coefficients are all zero.
    pub fn read_calibration(path: &Path) -> Result<(Self, Option<PlumbBob>), CoreError> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if !matches!(ext.as_deref(), Some("yaml" | "yml")) {
            return Ok((Self::read_json(path)?, None));
        }
        let bytes = std::fs::read(path).map_err(|e| CoreError::io(path, "read", e))?;
        let text = String::from_utf8(bytes).map_err(|_| Self::file_error(path, "not UTF-8 text".into()))?;
        let (k, d) = camera_info::parse(&text).map_err(|reason| Self::file_error(path, reason))?;
        k.check().map_err(|reason| Self::file_error(path, reason))?;
        Ok((k, d))
    }

    /// The intrinsics and distortion of ROS's calibration fields, as a `sensor_msgs/CameraInfo` message holds
    /// them (`k` the 3x3 camera matrix row-major; `model` and `coefficients` its `distortion_model` and `d`),
    /// checked as [`check`](Self::check) does; `source` names them in errors. The distortion is `None` when its
    /// coefficients are all zero.
    pub fn from_ros(
        width: usize,
        height: usize,
        k: &[f64],
        model: &str,
        coefficients: &[f64],
        source: &str,
    ) -> Result<(Self, Option<PlumbBob>), CoreError> {
        let bad = |reason: String| CoreError::Camera { source_name: source.to_string(), reason };
        let (k, d) = camera_info::from_ros(width, height, k, model, coefficients).map_err(bad)?;
        k.check().map_err(bad)?;
        Ok((k, d))
    }

    /// Writes our intrinsics JSON atomically.
    pub fn write_json(&self, path: &Path) -> Result<(), CoreError> {
        let json = serde_json::to_string_pretty(self).map_err(|e| Self::file_error(path, e.to_string()))?;
        crate::io::atomic::write_bytes_atomic(path, json.as_bytes())
    }

    fn file_error(path: &Path, reason: String) -> CoreError {
        CoreError::Camera { source_name: path.display().to_string(), reason }
    }

    /// Why these intrinsics cannot be used, if they cannot: sides of 1 to [`MAX_IMAGE_SIDE`] pixels, focal lengths
    /// in (0, [`MAX_FOCAL_PX`]] (`fx = 0` or `1e160` gave NaN depths), a finite principal point within ten image
    /// sizes of the image.
    pub fn check(&self) -> Result<(), String> {
        for (name, side) in [("width", self.width), ("height", self.height)] {
            if !(1..=MAX_IMAGE_SIDE).contains(&side) {
                return Err(format!("{name} {side} is outside 1 to {MAX_IMAGE_SIDE} pixels"));
            }
        }
        for (name, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(f.is_finite() && f > 0.0 && f <= MAX_FOCAL_PX) {
                return Err(format!("{name} {f} must be a focal length in pixels, > 0 and at most {MAX_FOCAL_PX:e}"));
            }
        }
        for (name, c, side) in [("cx", self.cx, self.width), ("cy", self.cy, self.height)] {
            let reach = 10.0 * side as f64;
            if !(c.is_finite() && c.abs() <= reach) {
                return Err(format!("{name} {c} must be a principal point in pixels, within ±{reach}"));
            }
        }
        Ok(())
    }

    /// An error naming `what` unless an image of `width x height` is the size these intrinsics are for.
    pub fn check_image_size(&self, width: usize, height: usize, what: &str) -> Result<(), CoreError> {
        if (width, height) == (self.width, self.height) {
            return Ok(());
        }
        Err(CoreError::Camera {
            source_name: what.to_string(),
            reason: format!(
                "the image is {width}x{height} but the intrinsics are for {}x{} (give the intrinsics of this image)",
                self.width, self.height
            ),
        })
    }

    /// The intrinsics of the same camera with its image resized (stretched) to `width x height`: pixel centres
    /// map as `u' = (u + 0.5) · width' / width − 0.5`, so `fx' = fx · sx` and `cx' = (cx + 0.5) · sx − 0.5`.
    pub fn resized(&self, width: usize, height: usize) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
        }
    }

    /// The camera-frame direction through image point `(u, v)`, scaled to z = 1.
    pub fn unproject(&self, u: f64, v: f64) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// The image point `(u, v)` of a camera-frame point (z > 0 assumed by the caller).
    pub fn project(&self, p: Vec3) -> (f64, f64) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }
}

/// The position in a `grid_width x grid_height` grid (the 240x320 prior grid) of image point `(u, v)` of a
/// `width x height` image, pixel centres aligned: `row = (v + 0.5) · grid_height / height − 0.5`, likewise the
/// column. Returns `(row, col)`.
pub fn image_to_grid(
    u: f64,
    v: f64,
    (width, height): (usize, usize),
    (grid_width, grid_height): (usize, usize),
) -> (f64, f64) {
    let row = (v + 0.5) * grid_height as f64 / height as f64 - 0.5;
    let col = (u + 0.5) * grid_width as f64 / width as f64 - 0.5;
    (row, col)
}

/// The inverse of [`image_to_grid`]: grid `(row, col)` to image `(u, v)`.
pub fn grid_to_image(
    row: f64,
    col: f64,
    (width, height): (usize, usize),
    (grid_width, grid_height): (usize, usize),
) -> (f64, f64) {
    let u = (col + 0.5) * width as f64 / grid_width as f64 - 0.5;
    let v = (row + 0.5) * height as f64 / grid_height as f64 - 0.5;
    (u, v)
}

/// A camera-to-world pose: `world = rotation · camera + position`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Columns are the camera's x (right), y (down) and z (forward) axes in world coordinates.
    pub rotation: Mat3,
    /// Camera centre in world coordinates (metres).
    pub position: Vec3,
}

impl Pose {
    /// The identity: camera frame = world frame.
    pub const IDENTITY: Self = Self { rotation: Mat3::IDENTITY, position: Vec3::ZERO };

    /// The pose of a camera at `position` looking along `forward`, with its image x axis horizontal
    /// (no roll; world z up). `forward` must not be vertical; use [`Pose::looking_down`] for that.
    pub fn looking(position: Vec3, forward: Vec3) -> Self {
        let z = forward.normalized();
        let x = z.cross(Vec3::UP).normalized();
        let y = z.cross(x);
        Self { rotation: Mat3::from_columns(x, y, z), position }
    }

    /// A camera looking straight down (world z up), the top of its image towards `heading_rad` (the horizontal
    /// direction `(cos, sin)`, counter-clockwise from +x).
    pub fn looking_down(position: Vec3, heading_rad: f64) -> Self {
        let top = Vec3::new(heading_rad.cos(), heading_rad.sin(), 0.0);
        let y = -top;
        let z = Vec3::new(0.0, 0.0, -1.0);
        let x = y.cross(z);
        Self { rotation: Mat3::from_columns(x, y, z), position }
    }

    /// From a TUM trajectory line's translation `tx ty tz` and unit quaternion `qx qy qz qw` (Hamilton, as
    /// ORB-SLAM3's `CameraTrajectory.txt` writes them).
    pub fn from_tum(translation: [f64; 3], quaternion_xyzw: [f64; 4]) -> Self {
        let [qx, qy, qz, qw] = quaternion_xyzw;
        let [x, y, z] = translation;
        Self { rotation: Mat3::from_quaternion([qw, qx, qy, qz]), position: Vec3::new(x, y, z) }
    }

    /// The ray through image point `(u, v)`. Its direction has camera-frame z = 1, so the ray parameter `t` of a
    /// hit is its z-depth in metres.
    pub fn ray(&self, intrinsics: &CameraIntrinsics, u: f64, v: f64) -> Ray {
        Ray { origin: self.position, dir: self.rotation.apply(intrinsics.unproject(u, v)) }
    }

    /// A world point in camera coordinates.
    pub fn world_to_camera(&self, p: Vec3) -> Vec3 {
        self.rotation.transpose().apply(p - self.position)
    }

    /// A camera point in world coordinates.
    pub fn camera_to_world(&self, p: Vec3) -> Vec3 {
        self.rotation.apply(p) + self.position
    }

    /// The pose of camera `b` in camera `a`'s frame, for camera-to-world poses `a` (self) and `b`:
    /// `X_a = R · X_b + t`.
    pub fn relative_to(&self, b: &Pose) -> Pose {
        let rt = self.rotation.transpose();
        let r = Mat3::from_columns(
            rt.apply(b.rotation.column(0)),
            rt.apply(b.rotation.column(1)),
            rt.apply(b.rotation.column(2)),
        );
        Pose { rotation: r, position: self.world_to_camera(b.position) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intrinsics_files_with_unusable_values_are_refused() {
        let dir = std::env::temp_dir().join(format!("uwdepth-core-camera-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let good =
            write("k.json", r#"{"width": 968, "height": 608, "fx": 691.2, "fy": 691.2, "cx": 483.5, "cy": 303.5}"#);
        assert_eq!(CameraIntrinsics::read(&good).unwrap().fx, 691.2);
        let cases = [
            (r#"{"width": 968, "height": 608, "fx": 0, "fy": 691.2, "cx": 483.5, "cy": 303.5}"#, "fx 0"),
            (
                r#"{"width": 968, "height": 608, "fx": 1e20, "fy": 691.2, "cx": 483.5, "cy": 303.5}"#,
                "fx 100000000000000000000",
            ),
            (r#"{"width": 968, "height": 608, "fx": 691.2, "fy": 1e160, "cx": 483.5, "cy": 303.5}"#, "fy 1"),
            (r#"{"width": 968, "height": 608, "fx": 691.2, "fy": 691.2, "cx": 1e12, "cy": 303.5}"#, "cx 1000000000000"),
            (r#"{"width": 0, "height": 608, "fx": 691.2, "fy": 691.2, "cx": 483.5, "cy": 303.5}"#, "width 0"),
            (r#"{"width": 968, "fx": 691.2}"#, "expected {\"width\""),
        ];
        for (k, (text, message)) in cases.iter().enumerate() {
            let path = write(&format!("bad{k}.json"), text);
            let err = CameraIntrinsics::read(&path).unwrap_err().to_string();
            assert!(err.contains(&format!("bad{k}.json")) && err.contains(message), "{text}: {err}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn ray_parameter_is_z_depth_and_projection_inverts_it() {
        let k = CameraIntrinsics::flsea_like();
        let pose = Pose::looking(Vec3::new(1.0, 2.0, -5.0), Vec3::new(0.3, 1.0, -0.4));
        let ray = pose.ray(&k, 100.5, 400.25);
        let p = ray.at(3.5);
        let pc = pose.world_to_camera(p);
        assert!((pc.z - 3.5).abs() < 1e-12);
        let (u, v) = k.project(pc);
        assert!((u - 100.5).abs() < 1e-9 && (v - 400.25).abs() < 1e-9);
        let down = Pose::looking_down(Vec3::ZERO, std::f64::consts::FRAC_PI_2);
        assert!((down.rotation.column(1) - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-12, "image down = south");
        assert!((down.rotation.column(0) - Vec3::new(1.0, 0.0, 0.0)).length() < 1e-12, "image right = east");
    }

    #[test]
    fn resizing_keeps_the_image_edges_and_the_rays() {
        let k = CameraIntrinsics::flsea_like();
        let small = k.resized(320, 240);
        // The image's corners (-0.5, -0.5) and (w - 0.5, h - 0.5) see the same rays at both sizes.
        for (u, v, us, vs) in [(-0.5, -0.5, -0.5, -0.5), (967.5, 607.5, 319.5, 239.5), (483.5, 303.5, 159.5, 119.5)] {
            let (a, b) = (k.unproject(u, v), small.unproject(us, vs));
            assert!((a - b).length() < 1e-12, "({u}, {v}): {a:?} vs {b:?}");
        }
    }

    #[test]
    fn grid_positions_align_pixel_centres_and_invert() {
        let (image, grid) = ((968, 608), (320, 240));
        assert_eq!(image_to_grid(-0.5, -0.5, image, grid), (-0.5, -0.5));
        assert_eq!(image_to_grid(967.5, 607.5, image, grid), (239.5, 319.5));
        let (row, col) = image_to_grid(100.25, 400.75, image, grid);
        let (u, v) = grid_to_image(row, col, image, grid);
        assert!((u - 100.25).abs() < 1e-12 && (v - 400.75).abs() < 1e-12);
    }

    #[test]
    fn relative_pose_maps_points_of_b_into_a() {
        let a = Pose::looking(Vec3::new(1.0, 2.0, -5.0), Vec3::new(0.3, 1.0, -0.4));
        let b = Pose::looking_down(Vec3::new(0.5, 2.5, -4.0), 0.4);
        let rel = a.relative_to(&b);
        let p_b = Vec3::new(0.2, -0.3, 2.0);
        let want = a.world_to_camera(b.camera_to_world(p_b));
        assert!((rel.camera_to_world(p_b) - want).length() < 1e-12);
    }

    #[test]
    fn tum_quaternions_are_x_y_z_w() {
        // 90° about z: camera x → world y.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let pose = Pose::from_tum([1.0, 2.0, 3.0], [0.0, 0.0, h, h]);
        let x = pose.rotation.column(0);
        assert!((x - Vec3::new(0.0, 1.0, 0.0)).length() < 1e-12, "{x:?}");
        assert_eq!(pose.position, Vec3::new(1.0, 2.0, 3.0));
    }
}
