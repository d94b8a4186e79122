//! Depth → point cloud: every usable pixel unprojected through the camera model, coloured from the image.

use uwdepth_core::camera::{CameraIntrinsics, Pose, grid_to_image};
use uwdepth_core::geometry::Vec3;
use uwdepth_core::io::ply::CloudPoint;
use uwdepth_core::{DepthMap, RgbImage};

use crate::error::{PipelineError, Result};

/// Which pixels become points, and in which frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct CloudOptions {
    /// Drop pixels deeper than this (metres).
    pub max_depth_m: Option<f32>,
    /// Drop pixels whose uncertainty σ is above this (metres); needs σ.
    pub max_sigma_m: Option<f32>,
    /// The camera-to-world pose: points in the world frame; `None`: the camera's optical frame (x right, y
    /// down, z forward).
    pub pose: Option<Pose>,
}

/// A coloured point cloud.
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloud {
    /// The points, in row-major pixel order.
    pub points: Vec<CloudPoint>,
    /// Whether the points carry σ.
    pub has_sigma: bool,
    /// Whether the points are in the world frame (else the camera's optical frame).
    pub in_world_frame: bool,
}

impl PointCloud {
    /// The frame, for a file's header.
    pub fn frame_comment(&self) -> &'static str {
        if self.in_world_frame {
            "frame world (camera-to-world pose applied), metres"
        } else {
            "frame camera optical (x right, y down, z forward), metres"
        }
    }

    /// Writes the cloud as binary little-endian PLY ([`uwdepth_core::io::ply::write_ply`]).
    pub fn write_ply(&self, path: &std::path::Path) -> Result<()> {
        Ok(uwdepth_core::io::ply::write_ply(path, &self.points, self.has_sigma, self.frame_comment())?)
    }
}

/// The points of a depth map of any resolution (the network's 320x240 or the camera's) with intrinsics `camera`
/// of the camera image `image`: pixel `(row, col)` of the depth map is the image point [`grid_to_image`] maps it
/// to, unprojected at its z-depth through `camera` resized to the map ([`CameraIntrinsics::resized`]), and
/// coloured by the image pixel nearest to that point. Pixels without a usable depth (not finite, ≤ 0) are left
/// out, as are those beyond `options`' limits.
pub fn unproject(
    depth_m: &DepthMap,
    sigma_m: Option<&DepthMap>,
    image: &RgbImage,
    camera: &CameraIntrinsics,
    options: &CloudOptions,
) -> Result<PointCloud> {
    camera.check_image_size(image.width(), image.height(), "the image of the point cloud")?;
    let (w, h) = (depth_m.width(), depth_m.height());
    if let Some(s) = sigma_m.filter(|s| (s.width(), s.height()) != (w, h)) {
        return Err(PipelineError::Input(format!("σ is {}x{}, the depth {w}x{h}", s.width(), s.height())));
    }
    if options.max_sigma_m.is_some() && sigma_m.is_none() {
        return Err(PipelineError::Input("a σ limit needs the uncertainty (σ was not computed)".into()));
    }
    let k = camera.resized(w, h);
    let image_size = (image.width(), image.height());
    let nearest = |x: f64, n: usize| (x.round().max(0.0) as usize).min(n - 1);
    let mut points = Vec::new();
    for row in 0..h {
        for col in 0..w {
            let i = row * w + col;
            let z = depth_m.as_slice()[i];
            let sigma = sigma_m.map_or(0.0, |s| s.as_slice()[i]);
            let usable = z.is_finite()
                && z > 0.0
                && options.max_depth_m.is_none_or(|max| z <= max)
                && options.max_sigma_m.is_none_or(|max| sigma <= max);
            if !usable {
                continue;
            }
            let p = k.unproject(col as f64, row as f64) * f64::from(z);
            let p: Vec3 = options.pose.map_or(p, |pose| pose.camera_to_world(p));
            let (u, v) = grid_to_image(row as f64, col as f64, image_size, (w, h));
            let rgb = image.pixel(nearest(v, image.height()), nearest(u, image.width())).unwrap_or([0; 3]);
            points.push(CloudPoint { xyz_m: [p.x as f32, p.y as f32, p.z as f32], rgb, sigma_m: sigma });
        }
    }
    Ok(PointCloud { points, has_sigma: sigma_m.is_some(), in_world_frame: options.pose.is_some() })
}
