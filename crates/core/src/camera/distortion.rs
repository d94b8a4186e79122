//! Lens distortion of the OpenCV / ROS `plumb_bob` model (radial k1, k2, k3 and tangential p1, p2), and
//! undistortion of images and points the way OpenCV's `undistort` and `undistortPoints` do it, so the network and
//! the point clouds see an ideal pinhole camera with the same intrinsics.

use serde::{Deserialize, Serialize};

use super::CameraIntrinsics;
use crate::error::CoreError;
use crate::image::RgbImage;

/// Iterations of the fixed-point undistortion of a point (OpenCV's `undistortPoints` uses 5 by default; more
/// converge to the exact inverse for strong distortion).
pub const UNDISTORT_ITERATIONS: usize = 20;

/// `plumb_bob` coefficients (OpenCV's order: k1, k2, p1, p2, k3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlumbBob {
    /// Radial, r².
    pub k1: f64,
    /// Radial, r⁴.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
    /// Radial, r⁶.
    pub k3: f64,
}

impl PlumbBob {
    /// From the 5 coefficients `[k1, k2, p1, p2, k3]` (4 are taken with k3 = 0); every one must be finite.
    pub fn from_coefficients(c: &[f64]) -> Result<Self, String> {
        if !(4..=5).contains(&c.len()) || c.iter().any(|v| !v.is_finite()) {
            return Err(format!("plumb_bob needs 4 or 5 finite coefficients [k1, k2, p1, p2, k3], got {c:?}"));
        }
        Ok(Self { k1: c[0], k2: c[1], p1: c[2], p2: c[3], k3: c.get(4).copied().unwrap_or(0.0) })
    }

    /// Whether every coefficient is 0 (no distortion).
    pub fn is_zero(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3].iter().all(|&c| c == 0.0)
    }

    /// The distorted normalised image point of the ideal one `(x, y)` (z = 1).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// The ideal normalised point whose distortion is `(xd, yd)`: OpenCV's fixed-point iteration
    /// (`undistortPoints`), [`UNDISTORT_ITERATIONS`] times.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..UNDISTORT_ITERATIONS {
            let r2 = x * x + y * y;
            let icdist = 1.0 / (1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3)));
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            x = (xd - dx) * icdist;
            y = (yd - dy) * icdist;
        }
        (x, y)
    }
}

/// The pixel `(u, v)` of the undistorted image (same intrinsics `k`) that shows what distorted pixel `(u, v)`
/// shows (`cv2.undistortPoints(p, K, D, P=K)`).
pub fn undistort_point(u: f64, v: f64, k: &CameraIntrinsics, d: &PlumbBob) -> (f64, f64) {
    let (x, y) = d.undistort((u - k.cx) / k.fx, (v - k.cy) / k.fy);
    (k.fx * x + k.cx, k.fy * y + k.cy)
}

/// The image as the ideal pinhole camera `k` would see it (`cv2.undistort(image, K, D)`, new camera matrix = K):
/// each output pixel samples the input bilinearly at its distorted position; outside the input it is black.
pub fn undistort_image(image: &RgbImage, k: &CameraIntrinsics, d: &PlumbBob) -> Result<RgbImage, CoreError> {
    k.check_image_size(image.width(), image.height(), "the image to undistort")?;
    let (w, h) = (image.width(), image.height());
    let src = image.as_raw();
    let mut out = vec![0u8; w * h * 3];
    for row in 0..h {
        for col in 0..w {
            let (xd, yd) = d.distort((col as f64 - k.cx) / k.fx, (row as f64 - k.cy) / k.fy);
            let (u, v) = (k.fx * xd + k.cx, k.fy * yd + k.cy);
            let (u0, v0) = (u.floor(), v.floor());
            let (fu, fv) = (u - u0, v - v0);
            let dst = &mut out[(row * w + col) * 3..][..3];
            for (c, value) in dst.iter_mut().enumerate() {
                let at = |x: f64, y: f64| -> f64 {
                    if x < 0.0 || y < 0.0 || x >= w as f64 || y >= h as f64 {
                        0.0
                    } else {
                        f64::from(src[(y as usize * w + x as usize) * 3 + c])
                    }
                };
                let top = at(u0, v0) * (1.0 - fu) + at(u0 + 1.0, v0) * fu;
                let bottom = at(u0, v0 + 1.0) * (1.0 - fu) + at(u0 + 1.0, v0 + 1.0) * fu;
                *value = (top * (1.0 - fv) + bottom * fv).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    RgbImage::new(w, h, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistortion_inverts_distortion() {
        let d = PlumbBob { k1: -0.28, k2: 0.09, p1: 0.001, p2: -0.0007, k3: -0.01 };
        for (x, y) in [(0.0, 0.0), (0.3, -0.2), (-0.55, 0.4), (0.6, 0.35)] {
            let (xd, yd) = d.distort(x, y);
            let (xu, yu) = d.undistort(xd, yd);
            assert!((xu - x).abs() < 1e-9 && (yu - y).abs() < 1e-9, "({x}, {y}) -> ({xu}, {yu})");
        }
        assert!(PlumbBob::from_coefficients(&[0.1, f64::NAN, 0.0, 0.0]).is_err());
        assert_eq!(PlumbBob::from_coefficients(&[0.1, 0.2, 0.0, 0.0]).unwrap().k3, 0.0);
    }
}
