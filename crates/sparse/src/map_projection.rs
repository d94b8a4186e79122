//! Priors from a SLAM map: 3-D map points (world frame) projected into a frame with its camera-to-world pose, as
//! a deployed vehicle has them (the paper's Lizard Island evaluation projects a SLAM feature map into each
//! frame).
//!
//! A point is kept when it is in front of the camera (z > [`ZBufferOptions::min_depth_m`]), projects inside the
//! image, and is not hidden. The hidden test is a splatted z-buffer: every point covers the square of
//! `2 · splat_radius_px + 1` pixels around its projection with its depth, and a point is hidden when a point
//! nearer by more than `relative_tolerance` covers its pixel. A sparse map cannot show every occlusion (a
//! surface with no map point near the hidden one's pixel hides nothing), and two points of one slanted surface a
//! few pixels apart differ by less than the tolerance, so visible points are rarely dropped.

use uwdepth_core::SparsePoint;
use uwdepth_core::camera::{CameraIntrinsics, Pose, image_to_grid};
use uwdepth_core::io::map_points::MapPoint;

/// The z-buffer test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ZBufferOptions {
    /// How far (pixels, in rows and columns) a point covers the image around its projection.
    pub splat_radius_px: usize,
    /// A point is hidden when it is deeper than `(1 + relative_tolerance)` times a point covering its pixel.
    pub relative_tolerance: f64,
    /// Points nearer than this (metres, z in the camera frame) count as behind the camera.
    pub min_depth_m: f64,
}

impl Default for ZBufferOptions {
    /// 4 px splats (9x9 pixels), 20 % tolerance, 5 cm minimum depth.
    fn default() -> Self {
        Self { splat_radius_px: 4, relative_tolerance: 0.2, min_depth_m: 0.05 }
    }
}

/// A map point seen in a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectedPoint {
    /// Image column (`u`).
    pub u: f64,
    /// Image row (`v`).
    pub v: f64,
    /// Depth: z in the camera frame (metres).
    pub depth_m: f64,
    /// The map point's uncertainty (metres), if it has one.
    pub uncertainty_m: Option<f64>,
}

/// The points of a frame and what was left out.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Projection {
    /// The visible points, in map order.
    pub points: Vec<ProjectedPoint>,
    /// Points behind (or too near) the camera.
    pub behind: usize,
    /// Points in front but outside the image.
    pub outside: usize,
    /// Points hidden behind nearer ones (the z-buffer).
    pub hidden: usize,
}

/// Projects `map` into the frame of camera-to-world `pose` with intrinsics `k`.
pub fn project_map_points(map: &[MapPoint], pose: &Pose, k: &CameraIntrinsics, options: &ZBufferOptions) -> Projection {
    let (w, h) = (k.width, k.height);
    let r = options.splat_radius_px;
    let mut out = Projection::default();
    let mut candidates = Vec::new();
    for p in map {
        let c = pose.world_to_camera(p.position_m);
        if c.z.is_nan() || c.z <= options.min_depth_m {
            out.behind += 1;
            continue;
        }
        let (u, v) = k.project(c);
        let inside = (-0.5..w as f64 - 0.5).contains(&u) && (-0.5..h as f64 - 0.5).contains(&v);
        if !inside {
            out.outside += 1;
            continue;
        }
        let (col, row) = (((u + 0.5) as usize).min(w - 1), ((v + 0.5) as usize).min(h - 1));
        candidates.push((row, col, ProjectedPoint { u, v, depth_m: c.z, uncertainty_m: p.uncertainty_m }));
    }
    // The nearest depth covering each pixel.
    let mut nearest = vec![f64::INFINITY; w * h];
    for &(row, col, p) in &candidates {
        for y in row.saturating_sub(r)..(row + r + 1).min(h) {
            for d in &mut nearest[y * w + col.saturating_sub(r)..y * w + (col + r + 1).min(w)] {
                *d = d.min(p.depth_m);
            }
        }
    }
    for (row, col, p) in candidates {
        if p.depth_m <= nearest[row * w + col] * (1.0 + options.relative_tolerance) {
            out.points.push(p);
        } else {
            out.hidden += 1;
        }
    }
    out
}

/// Time stamps of frames from their file stems, when every stem is a number: seconds, or nanoseconds when above
/// 1e12 (EuRoC and ROS bag exports name frames by their nanosecond stamps). `None` otherwise.
pub fn frame_times_from_stems(stems: &[String]) -> Option<Vec<f64>> {
    const NANOSECONDS_ABOVE: f64 = 1e12;
    stems
        .iter()
        .map(|s| {
            s.parse::<f64>().ok().filter(|t| t.is_finite()).map(|t| if t > NANOSECONDS_ABOVE { t * 1e-9 } else { t })
        })
        .collect()
}

/// The pose of each frame: the pose with the nearest time stamp, which must be within `max_diff_s`. Errors name
/// the first frame without one.
pub fn poses_for_frames(poses: &[(f64, Pose)], frame_times_s: &[f64], max_diff_s: f64) -> Result<Vec<Pose>, String> {
    let mut sorted: Vec<&(f64, Pose)> = poses.iter().collect();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    frame_times_s
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let at = sorted.partition_point(|p| p.0 < t);
            let best = [at.checked_sub(1), Some(at)]
                .into_iter()
                .flatten()
                .filter_map(|j| sorted.get(j))
                .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()));
            match best {
                Some(p) if (p.0 - t).abs() <= max_diff_s => Ok(p.1),
                Some(p) => Err(format!(
                    "frame {i} (time {t}) has no pose within {max_diff_s} s (nearest: {} at {} s from it)",
                    p.0,
                    (p.0 - t).abs()
                )),
                None => Err("the trajectory has no pose".into()),
            }
        })
        .collect()
}

/// The pose of each of `stems.len()` frames from a trajectory: by `timestamps` (one per frame) when given, else
/// by the stems when they are time stamps ([`frame_times_from_stems`]), else one pose per frame in order. Errors
/// say what does not match.
pub fn match_frame_poses(
    trajectory: &[(f64, Pose)],
    stems: &[String],
    timestamps: Option<&[f64]>,
    max_diff_s: f64,
) -> Result<Vec<Pose>, String> {
    if let Some(t) = timestamps.filter(|t| t.len() != stems.len()) {
        return Err(format!("{} time stamps for {} frames", t.len(), stems.len()));
    }
    let times = timestamps.map(<[f64]>::to_vec).or_else(|| frame_times_from_stems(stems));
    match times {
        Some(t) => poses_for_frames(trajectory, &t, max_diff_s),
        None if trajectory.len() == stems.len() => Ok(trajectory.iter().map(|p| p.1).collect()),
        None => Err(format!(
            "{} poses for {} images, and the image names are not time stamps: give time stamps (one per image, \
             in name order) or one pose per image",
            trajectory.len(),
            stems.len()
        )),
    }
}

/// A prior in the grid and its map point's uncertainty (metres), if the map has one.
pub type GridPrior = (SparsePoint, Option<f64>);

/// A SLAM map as a prior source for a sequence: the map, each frame's pose and the camera.
#[derive(Clone, Debug)]
pub struct MapPriors {
    /// The map points (world frame).
    pub map: Vec<MapPoint>,
    /// Camera-to-world pose of each frame.
    pub poses: Vec<Pose>,
    /// The camera of every frame.
    pub camera: CameraIntrinsics,
    /// The hidden-point test.
    pub zbuffer: ZBufferOptions,
}

impl MapPriors {
    /// The visible map points of frame `frame` in a `grid_size` (width, height) prior grid, and the projection's
    /// counts; `None` for a frame without a pose.
    pub fn frame(&self, frame: usize, grid_size: (usize, usize)) -> Option<(Vec<GridPrior>, Projection)> {
        let pose = self.poses.get(frame)?;
        let seen = project_map_points(&self.map, pose, &self.camera, &self.zbuffer);
        let size = (self.camera.width, self.camera.height);
        let points = seen
            .points
            .iter()
            .map(|p| {
                let (row, col) = image_to_grid(p.u, p.v, size, grid_size);
                (SparsePoint { row, col, depth_m: p.depth_m }, p.uncertainty_m)
            })
            .collect();
        Some((points, seen))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use uwdepth_core::geometry::Vec3;

    fn point(x: f64, y: f64, z: f64) -> MapPoint {
        MapPoint { position_m: Vec3::new(x, y, z), uncertainty_m: Some(0.01) }
    }

    #[test]
    fn behind_outside_and_hidden_points_are_dropped_and_counted() {
        let k = CameraIntrinsics { width: 64, height: 48, fx: 50.0, fy: 50.0, cx: 31.5, cy: 23.5 };
        let map = [
            point(0.0, 0.0, 2.0),   // on the axis, 2 m
            point(0.01, 0.0, 4.0),  // 0.25 px beside it, twice as deep: hidden
            point(0.02, 0.0, 2.35), // within 20 %: kept
            point(0.0, 0.0, -1.0),  // behind
            point(5.0, 0.0, 1.0),   // outside
            point(0.5, 0.3, 3.0),   // elsewhere, kept
        ];
        let out = project_map_points(&map, &Pose::IDENTITY, &k, &ZBufferOptions::default());
        assert_eq!((out.points.len(), out.behind, out.outside, out.hidden), (3, 1, 1, 1));
        assert_eq!((out.points[0].u, out.points[0].v, out.points[0].depth_m), (31.5, 23.5, 2.0));
        assert_eq!(out.points[0].uncertainty_m, Some(0.01));
        // 5 px from the near point, the deep one is outside its splat and kept.
        let apart = [point(0.0, 0.0, 2.0), point(0.4, 0.0, 4.0)];
        assert_eq!(project_map_points(&apart, &Pose::IDENTITY, &k, &ZBufferOptions::default()).hidden, 0);
    }

    #[test]
    fn poses_are_matched_by_nearest_time_within_the_tolerance() {
        let pose = |x: f64| Pose { position: Vec3::new(x, 0.0, 0.0), ..Pose::IDENTITY };
        let traj = [(0.2, pose(2.0)), (0.0, pose(0.0)), (0.1, pose(1.0))];
        let got = poses_for_frames(&traj, &[0.09, 0.0, 0.21], 0.02).unwrap();
        assert_eq!(got.iter().map(|p| p.position.x).collect::<Vec<_>>(), vec![1.0, 0.0, 2.0]);
        let err = poses_for_frames(&traj, &[0.05], 0.02).unwrap_err();
        assert!(err.contains("frame 0 (time 0.05) has no pose within 0.02 s"), "{err}");
        let names = ["1403636579763555584".to_string(), "1403636579813555456".to_string()];
        let t = frame_times_from_stems(&names).unwrap();
        assert!((t[1] - t[0] - 0.05).abs() < 1e-6, "{t:?}");
        assert!(frame_times_from_stems(&["frame_000001".to_string()]).is_none());
    }
}
