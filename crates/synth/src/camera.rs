//! Pinhole camera: intrinsics, camera-to-world poses, pixel rays and projection.
//!
//! Conventions (OpenCV's): camera axes x right, y down, z forward along the optical axis. Pixel `(row, col)` has
//! its centre at image coordinates `(u, v) = (col, row)`, so the principal point of a centred camera is
//! `((width - 1) / 2, (height - 1) / 2)`. World frame: x east, y north, z up, metres, the sea surface at z = 0.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::SynthError;
use crate::math::{Mat3, Ray, Vec3};

/// FLSea's image width.
pub const FLSEA_WIDTH: usize = 968;
/// FLSea's image height.
pub const FLSEA_HEIGHT: usize = 608;
/// Default horizontal field of view in degrees (a typical wide underwater housing; FLSea's exact intrinsics are
/// not part of our data).
pub const DEFAULT_HFOV_DEG: f64 = 70.0;

/// The largest focal length an intrinsics file may give (pixels): a 0.1° field of view across 16384 pixels.
pub const MAX_FOCAL_PX: f64 = 1.0e7;
/// The largest image side an intrinsics file may give (pixels).
pub const MAX_IMAGE_SIDE: usize = 16384;

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width (columns).
    pub width: usize,
    /// Image height (rows).
    pub height: usize,
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point column.
    pub cx: f64,
    /// Principal point row.
    pub cy: f64,
}

impl Intrinsics {
    /// A centred camera of square pixels with horizontal field of view `hfov_deg`.
    pub fn from_hfov(width: usize, height: usize, hfov_deg: f64) -> Result<Self, SynthError> {
        if width < 2 || height < 2 {
            return Err(SynthError::InvalidParameter {
                name: "image size",
                value: format!("{width}x{height}"),
                expected: "at least 2x2 pixels".into(),
            });
        }
        if !(1.0..179.0).contains(&hfov_deg) {
            return Err(SynthError::InvalidParameter {
                name: "horizontal field of view",
                value: format!("{hfov_deg}"),
                expected: "1 to 179 degrees".into(),
            });
        }
        let f = (width as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        Ok(Self { width, height, fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 })
    }

    /// Reads intrinsics JSON (`{"width", "height", "fx", "fy", "cx", "cy"}`, pixels, as `uwdepth synth` writes
    /// `intrinsics.json`) and checks the values ([`Intrinsics::check`]).
    pub fn read_json(path: &Path) -> Result<Self, SynthError> {
        let bad = |reason: String| SynthError::BadIntrinsicsFile { path: path.to_path_buf(), reason };
        let bytes = std::fs::read(path).map_err(|source| SynthError::Read { path: path.to_path_buf(), source })?;
        let k: Self = serde_json::from_slice(&bytes)
            .map_err(|e| bad(format!("expected {{\"width\", \"height\", \"fx\", \"fy\", \"cx\", \"cy\"}}: {e}")))?;
        k.check().map_err(bad)?;
        Ok(k)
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

    /// The camera-frame direction through image point `(u, v)`, scaled to z = 1.
    pub fn unproject(&self, u: f64, v: f64) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// The image point `(u, v)` of a camera-frame point (z > 0 assumed by the caller).
    pub fn project(&self, p: Vec3) -> (f64, f64) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }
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
    /// The pose of a camera at `position` looking along `forward`, with its image x axis horizontal
    /// (no roll). `forward` must not be vertical; use [`Pose::looking_down`] for that.
    pub fn looking(position: Vec3, forward: Vec3) -> Self {
        let z = forward.normalized();
        let x = z.cross(Vec3::UP).normalized();
        let y = z.cross(x);
        Self { rotation: Mat3::from_columns(x, y, z), position }
    }

    /// A camera looking straight down, the top of its image towards `heading_rad` (the horizontal direction
    /// `(cos, sin)`, counter-clockwise from +x, east).
    pub fn looking_down(position: Vec3, heading_rad: f64) -> Self {
        let top = Vec3::new(heading_rad.cos(), heading_rad.sin(), 0.0);
        let y = -top;
        let z = Vec3::new(0.0, 0.0, -1.0);
        let x = y.cross(z);
        Self { rotation: Mat3::from_columns(x, y, z), position }
    }

    /// The ray through image point `(u, v)`. Its direction has camera-frame z = 1, so the ray parameter `t` of a
    /// hit is its z-depth in metres.
    pub fn ray(&self, intrinsics: &Intrinsics, u: f64, v: f64) -> Ray {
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intrinsics_files_with_unusable_values_are_refused() {
        let dir = uwdepth_testkit::ScratchDir::new("synth-intrinsics");
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let good =
            write("k.json", r#"{"width": 968, "height": 608, "fx": 691.2, "fy": 691.2, "cx": 483.5, "cy": 303.5}"#);
        assert_eq!(Intrinsics::read_json(&good).unwrap().fx, 691.2);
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
            let err = Intrinsics::read_json(&path).unwrap_err().to_string();
            assert!(err.contains(&format!("bad{k}.json")) && err.contains(message), "{text}: {err}");
        }
    }

    #[test]
    fn ray_parameter_is_z_depth_and_projection_inverts_it() {
        let k = Intrinsics::flsea_like();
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
}
