//! Sparse depth priors sampled from a rendered depth map, in the reference's CSV convention (spec §2.4):
//! sub-pixel `(row, column)` in the 240x320 prior grid, depth in metres.

use uwdepth_core::camera::{CameraIntrinsics, Pose};
use uwdepth_core::io::map_points::MapPoint;
use uwdepth_core::rng::SplitMix64;
use uwdepth_core::validity::is_valid_depth;
use uwdepth_core::{DepthMap, SparsePoint};

/// Rows of the model's prior grid (spec §2.4).
pub const PRIOR_GRID_ROWS: usize = 240;
/// Columns of the model's prior grid (spec §2.4).
pub const PRIOR_GRID_COLS: usize = 320;

/// `count` distinct valid pixels of `depth_m`, chosen with `seed`, in random order.
///
/// The position is the pixel centre mapped to the prior grid (`(row + 0.5) · 240 / height − 0.5`, likewise for
/// columns), the depth is the rendered depth of that pixel, multiplied by `exp(relative_noise · n)` with `n`
/// standard normal when `relative_noise > 0` (a log-normal error: relative standard deviation ≈
/// `relative_noise`, and depths stay positive). Fewer points come back when fewer pixels are valid.
pub fn sample_depth_priors(depth_m: &DepthMap, count: usize, relative_noise: f64, seed: u64) -> Vec<SparsePoint> {
    let valid: Vec<usize> =
        depth_m.as_slice().iter().enumerate().filter(|(_, d)| is_valid_depth(**d)).map(|(i, _)| i).collect();
    let mut rng = SplitMix64::new(seed);
    let picks = rng.sample_indices(valid.len(), count);
    let (width, height) = (depth_m.width(), depth_m.height());
    let row_scale = PRIOR_GRID_ROWS as f64 / height as f64;
    let col_scale = PRIOR_GRID_COLS as f64 / width as f64;
    picks
        .into_iter()
        .map(|k| {
            let i = valid[k];
            let (row, col) = (i / width, i % width);
            let mut depth = f64::from(depth_m.as_slice()[i]);
            if relative_noise > 0.0 {
                depth *= (relative_noise * standard_normal(&mut rng)).exp();
            }
            SparsePoint {
                row: (row as f64 + 0.5) * row_scale - 0.5,
                col: (col as f64 + 0.5) * col_scale - 0.5,
                depth_m: depth,
            }
        })
        .collect()
}

/// `count` distinct valid pixels of `depth_m` (seeded) as world points: the pixel centre unprojected at its exact
/// z-depth through `k` and `pose`: points on the rendered surfaces, as a SLAM map holds them (no uncertainty).
pub fn sample_map_points(
    depth_m: &DepthMap,
    k: &CameraIntrinsics,
    pose: &Pose,
    count: usize,
    seed: u64,
) -> Vec<MapPoint> {
    let valid: Vec<usize> =
        depth_m.as_slice().iter().enumerate().filter(|(_, d)| is_valid_depth(**d)).map(|(i, _)| i).collect();
    let mut rng = SplitMix64::new(seed);
    let width = depth_m.width();
    rng.sample_indices(valid.len(), count)
        .into_iter()
        .map(|j| {
            let i = valid[j];
            let z = f64::from(depth_m.as_slice()[i]);
            let camera = k.unproject((i % width) as f64, (i / width) as f64) * z;
            MapPoint { position_m: pose.camera_to_world(camera), uncertainty_m: None }
        })
        .collect()
}

fn standard_normal(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.next_f64().max(1e-300);
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priors_are_distinct_valid_pixels_in_the_prior_grid() {
        let mut values = vec![0.0f32; 968 * 608];
        for (i, v) in values.iter_mut().enumerate() {
            if i % 3 == 0 {
                *v = 1.0 + (i % 7) as f32;
            }
        }
        let depth = DepthMap::new(968, 608, values).unwrap();
        let points = sample_depth_priors(&depth, 300, 0.0, 9);
        assert_eq!(points.len(), 300);
        for p in &points {
            assert!((-0.5..239.5).contains(&p.row) && (-0.5..319.5).contains(&p.col));
            let row = ((p.row + 0.5) * 608.0 / 240.0 - 0.5).round() as usize;
            let col = ((p.col + 0.5) * 968.0 / 320.0 - 0.5).round() as usize;
            assert_eq!(f64::from(depth.as_slice()[row * 968 + col]), p.depth_m);
        }
        let noisy = sample_depth_priors(&depth, 300, 0.05, 9);
        let rel: Vec<f64> = noisy.iter().zip(&points).map(|(n, p)| n.depth_m / p.depth_m - 1.0).collect();
        let sd = (rel.iter().map(|r| r * r).sum::<f64>() / rel.len() as f64).sqrt();
        assert!((0.035..0.065).contains(&sd), "relative sd {sd}");
        let sparse = DepthMap::new(4, 2, vec![0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0]).unwrap();
        assert_eq!(sample_depth_priors(&sparse, 10, 0.0, 1).len(), 2);
    }
}
