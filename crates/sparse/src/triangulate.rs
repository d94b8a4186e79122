//! Sparse depth without ground truth: two-view linear triangulation with cheirality, reprojection and parallax
//! filters, and metric depth from the disparity of a rectified stereo pair.
//!
//! Camera conventions (OpenCV's, [`uwdepth_core::camera`]): x right, y down, z forward; pixel centres at integer
//! coordinates. The two views are related by a [`Pose`] of the first camera in the second's frame: a point `X1`
//! in the first camera's frame is `X2 = pose.camera_to_world(X1) = R · X1 + t` in the second's.

use uwdepth_core::camera::{CameraIntrinsics, Pose};
use uwdepth_core::geometry::Vec3;

use crate::SparseError;
use crate::fundamental::{Method, estimate};
use crate::linalg::{eigenvectors_ascending, gram};
use crate::matching::mutual_matches;
use crate::sift::Features;

/// Which triangulated points to keep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangulationFilter {
    /// Largest reprojection error in either image (pixels).
    pub max_reprojection_px: f64,
    /// Smallest angle between the two viewing rays (degrees): below it depth is ill-conditioned.
    pub min_parallax_deg: f64,
}

impl Default for TriangulationFilter {
    fn default() -> Self {
        Self { max_reprojection_px: 1.0, min_parallax_deg: 0.5 }
    }
}

/// Matching error assumed for the depth uncertainty (pixels).
pub const MATCH_SIGMA_PX: f64 = 0.5;

/// A triangulated point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangulated {
    /// The point in the first camera's frame (metres).
    pub point: [f64; 3],
    /// Its depth (z) in the first camera (metres).
    pub depth_m: f64,
    /// Larger reprojection error of the two views (pixels).
    pub reprojection_px: f64,
    /// Angle between the viewing rays (degrees).
    pub parallax_deg: f64,
    /// One-sigma depth error for a [`MATCH_SIGMA_PX`] matching error: `z · σ / (f · parallax)` (metres).
    pub uncertainty_m: f64,
}

fn apply(r: &[f64; 9], p: [f64; 3]) -> [f64; 3] {
    [
        r[0] * p[0] + r[1] * p[1] + r[2] * p[2],
        r[3] * p[0] + r[4] * p[1] + r[5] * p[2],
        r[6] * p[0] + r[7] * p[1] + r[8] * p[2],
    ]
}

fn project(k: &CameraIntrinsics, p: [f64; 3]) -> (f64, f64) {
    k.project(Vec3::new(p[0], p[1], p[2]))
}

/// A pose's rotation (row-major) and translation as arrays.
fn rotation_translation(pose: &Pose) -> ([f64; 9], [f64; 3]) {
    let [a, b, c] = pose.rotation.rows;
    let t = pose.position;
    ([a.x, a.y, a.z, b.x, b.y, b.z, c.x, c.y, c.z], [t.x, t.y, t.z])
}

fn norm(p: [f64; 3]) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
}

/// Triangulates the match `p1` (first image) ↔ `p2` (second) by the linear (DLT) method; `None` when the point
/// is behind either camera or fails `filter`. `pose` is the first camera's pose in the second's frame (`X2 = R ·
/// X1 + t`).
pub fn triangulate(
    k1: &CameraIntrinsics,
    k2: &CameraIntrinsics,
    pose: &Pose,
    p1: (f64, f64),
    p2: (f64, f64),
    filter: &TriangulationFilter,
) -> Option<Triangulated> {
    // Rows of P1 = K1 [I | 0] and P2 = K2 [R | t].
    let p1m = [[k1.fx, 0.0, k1.cx, 0.0], [0.0, k1.fy, k1.cy, 0.0], [0.0, 0.0, 1.0, 0.0]];
    let (r, t) = rotation_translation(pose);
    let (r, t) = (&r, &t);
    let rt = [[r[0], r[1], r[2], t[0]], [r[3], r[4], r[5], t[1]], [r[6], r[7], r[8], t[2]]];
    let k2m = [[k2.fx, 0.0, k2.cx], [0.0, k2.fy, k2.cy], [0.0, 0.0, 1.0]];
    let p2m: [[f64; 4]; 3] =
        std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| k2m[i][k] * rt[k][j]).sum()));
    let row = |p: &[[f64; 4]; 3], a: f64, i: usize| -> [f64; 4] { std::array::from_fn(|j| a * p[2][j] - p[i][j]) };
    let rows = [row(&p1m, p1.0, 0), row(&p1m, p1.1, 1), row(&p2m, p2.0, 0), row(&p2m, p2.1, 1)];
    let h = *eigenvectors_ascending(gram(rows)).first()?;
    let w = h[3];
    if w.abs() < 1e-12 {
        return None;
    }
    let x1 = [h[0] / w, h[1] / w, h[2] / w];
    let x2 = apply(r, x1);
    let x2 = [x2[0] + t[0], x2[1] + t[1], x2[2] + t[2]];
    if x1[2] <= 0.0 || x2[2] <= 0.0 {
        return None;
    }
    let (u1, v1) = project(k1, x1);
    let (u2, v2) = project(k2, x2);
    let reprojection_px = ((u1 - p1.0).hypot(v1 - p1.1)).max((u2 - p2.0).hypot(v2 - p2.1));
    // The rays from both centres to the point, in the first camera's frame.
    let centre2 = {
        // C2 = -Rᵀ t
        let rt_t = [
            r[0] * t[0] + r[3] * t[1] + r[6] * t[2],
            r[1] * t[0] + r[4] * t[1] + r[7] * t[2],
            r[2] * t[0] + r[5] * t[1] + r[8] * t[2],
        ];
        [-rt_t[0], -rt_t[1], -rt_t[2]]
    };
    let ray2 = [x1[0] - centre2[0], x1[1] - centre2[1], x1[2] - centre2[2]];
    let cos = (x1[0] * ray2[0] + x1[1] * ray2[1] + x1[2] * ray2[2]) / (norm(x1) * norm(ray2));
    let parallax = cos.clamp(-1.0, 1.0).acos();
    let parallax_deg = parallax.to_degrees();
    if reprojection_px > filter.max_reprojection_px || parallax_deg < filter.min_parallax_deg {
        return None;
    }
    let uncertainty_m = x1[2] * MATCH_SIGMA_PX / (k1.fx * parallax.max(1e-9));
    Some(Triangulated { point: x1, depth_m: x1[2], reprojection_px, parallax_deg, uncertainty_m })
}

/// Metric depth of a rectified stereo match: `Z = f · B / (d + doffs)` with disparity `d = x_left − x_right`
/// (pixels) and `doffs` the principal points' column difference (`cx_right − cx_left`); `None` for a
/// non-positive denominator. Also returns the one-sigma depth error for a [`MATCH_SIGMA_PX`] disparity error,
/// `Z² · σ / (f · B)`.
pub fn stereo_depth(focal_px: f64, baseline_m: f64, doffs_px: f64, x_left: f64, x_right: f64) -> Option<(f64, f64)> {
    let denominator = x_left - x_right + doffs_px;
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !positive(denominator) || !positive(focal_px) || !positive(baseline_m) {
        return None;
    }
    let z = focal_px * baseline_m / denominator;
    Some((z, z * z * MATCH_SIGMA_PX / (focal_px * baseline_m)))
}

/// A measured point of an image: position (column `x`, row `y`, pixels of that image) and metric depth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthPoint {
    /// Column.
    pub x: f64,
    /// Row.
    pub y: f64,
    /// Depth (z) in metres.
    pub depth_m: f64,
    /// One-sigma depth error (metres), see [`MATCH_SIGMA_PX`].
    pub uncertainty_m: f64,
}

/// Fewest same-row matches from which [`stereo_points`] judges whether a pair is the same image twice or swapped.
pub const MIN_MATCHES_TO_JUDGE: usize = 20;
/// Median |disparity| (pixels) below which the two images of a pair are taken to be one image twice: a real pair
/// has parallax, and `f · B / doffs` at zero disparity would give every point the same false depth.
pub const MIN_MEDIAN_DISPARITY_PX: f64 = 0.5;
/// Largest share of same-row matches with a negative disparity (`x_left < x_right`) in a LEFT RIGHT pair: in a
/// rectified pair only mismatches have one, so a majority means the images were given the wrong way round.
pub const MAX_NEGATIVE_DISPARITY_SHARE: f64 = 0.5;

/// Depth of the left keypoints of a rectified stereo pair: mutual matches on (nearly) the same row
/// (`max_row_diff_px`), by disparity.
///
/// A pair whose matches say it is not a LEFT RIGHT pair is an error rather than wrong priors, once there are at
/// least [`MIN_MATCHES_TO_JUDGE`] same-row matches: a median |disparity| under [`MIN_MEDIAN_DISPARITY_PX`] (the
/// same image twice), or more than [`MAX_NEGATIVE_DISPARITY_SHARE`] negative disparities (left and right swapped).
pub fn stereo_points(
    left: &Features,
    right: &Features,
    focal_px: f64,
    baseline_m: f64,
    doffs_px: f64,
    max_row_diff_px: f64,
) -> Result<Vec<DepthPoint>, SparseError> {
    let same_row: Vec<(f64, f64, f64)> = mutual_matches(&left.descriptors, &right.descriptors)
        .into_iter()
        .filter_map(|(i, j, _)| {
            let (l, r) = (&left.keypoints[i], &right.keypoints[j]);
            (f64::from((l.y - r.y).abs()) <= max_row_diff_px).then(|| (f64::from(l.x), f64::from(l.y), f64::from(r.x)))
        })
        .collect();
    if same_row.len() >= MIN_MATCHES_TO_JUDGE {
        let mut disparities: Vec<f64> = same_row.iter().map(|&(x_left, _, x_right)| x_left - x_right).collect();
        let negative = disparities.iter().filter(|&&d| d < 0.0).count();
        let median_abs = {
            disparities.iter_mut().for_each(|d| *d = d.abs());
            disparities.sort_by(f64::total_cmp);
            disparities[disparities.len() / 2]
        };
        let n = same_row.len();
        if median_abs < MIN_MEDIAN_DISPARITY_PX {
            return Err(SparseError::StereoPair {
                reason: format!("the median disparity of {n} matches is {median_abs:.2} px: the same image twice?"),
            });
        }
        if negative as f64 > MAX_NEGATIVE_DISPARITY_SHARE * n as f64 {
            return Err(SparseError::StereoPair {
                reason: format!(
                    "{negative} of {n} matches lie further right in the left image than in the right one: are LEFT \
                     and RIGHT swapped?"
                ),
            });
        }
    }
    Ok(same_row
        .into_iter()
        .filter_map(|(x, y, x_right)| {
            let (z, sigma) = stereo_depth(focal_px, baseline_m, doffs_px, x, x_right)?;
            Some(DepthPoint { x, y, depth_m: z, uncertainty_m: sigma })
        })
        .collect())
}

/// Depth of the keypoints of `current` triangulated with `previous`, whose pose relative to it is `pose`
/// (`X_previous = R · X_current + t`): mutual matches, the epipolar filter `method` against gross mismatches,
/// then [`triangulate`] with `filter`. Both frames have intrinsics `k`.
pub fn triangulated_points(
    current: &Features,
    previous: &Features,
    k: &CameraIntrinsics,
    pose: &Pose,
    method: Method,
    filter: &TriangulationFilter,
    seed: u64,
) -> Vec<DepthPoint> {
    let matches = mutual_matches(&current.descriptors, &previous.descriptors);
    let point = |f: &Features, i: usize| (f64::from(f.keypoints[i].x), f64::from(f.keypoints[i].y));
    let p_cur: Vec<(f64, f64)> = matches.iter().map(|m| point(current, m.0)).collect();
    let p_prev: Vec<(f64, f64)> = matches.iter().map(|m| point(previous, m.1)).collect();
    let inliers = estimate(&p_cur, &p_prev, method, seed).map(|e| e.inliers);
    (0..matches.len())
        .filter(|&i| inliers.as_ref().is_none_or(|flags| flags[i]))
        .filter_map(|i| {
            let t = triangulate(k, k, pose, p_cur[i], p_prev[i], filter)?;
            Some(DepthPoint { x: p_cur[i].0, y: p_cur[i].1, depth_m: t.depth_m, uncertainty_m: t.uncertainty_m })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_projected_point_triangulates_back() {
        let k = CameraIntrinsics { width: 640, height: 480, fx: 700.0, fy: 700.0, cx: 320.0, cy: 240.0 };
        let yaw = 0.1f64;
        let rotation = uwdepth_core::geometry::Mat3 {
            rows: [
                Vec3::new(yaw.cos(), 0.0, yaw.sin()),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(-yaw.sin(), 0.0, yaw.cos()),
            ],
        };
        let pose = Pose { rotation, position: Vec3::new(-0.3, 0.02, 0.05) };
        let (r, t) = rotation_translation(&pose);
        let x = [0.4, -0.2, 4.0];
        let x2 = apply(&r, x);
        let x2 = [x2[0] + t[0], x2[1] + t[1], x2[2] + t[2]];
        let hit = triangulate(&k, &k, &pose, project(&k, x), project(&k, x2), &TriangulationFilter::default()).unwrap();
        assert!((hit.depth_m - 4.0).abs() < 1e-9 && hit.reprojection_px < 1e-6, "{hit:?}");
        // Behind the cameras: the same rays backwards.
        let behind = [-0.4, 0.2, -4.0];
        let b2 = apply(&r, behind);
        let b2 = [b2[0] + t[0], b2[1] + t[1], b2[2] + t[2]];
        if b2[2] != 0.0 {
            let (u1, u2) = (project(&k, behind), project(&k, b2));
            assert!(
                triangulate(&k, &k, &pose, u1, u2, &TriangulationFilter::default()).is_none_or(|t| t.depth_m > 0.0)
            );
        }
        assert_eq!(stereo_depth(1000.0, 0.2, 0.0, 150.0, 50.0).unwrap().0, 2.0);
        assert!(stereo_depth(1000.0, 0.2, 0.0, 50.0, 150.0).is_none());
    }
}
