//! S1/S2 prior maps from sparse points (spec §2.5).

use uwdepth_core::{Grid, SparsePoint};

use crate::nearest::nearest_sites;

/// Rows of the reference's prior grid (the network's output resolution).
pub const REFERENCE_HEIGHT: usize = 240;
/// Columns of the reference's prior grid.
pub const REFERENCE_WIDTH: usize = 320;
/// σ of the S2 Gaussian in pixels of the 240x320 grid (spec §2.5 step 6).
pub const REFERENCE_SIGMA_PX: f32 = 10.0;

/// Size of the prior grid and width of the proximity Gaussian.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PriorMapConfig {
    /// Rows of the grid.
    pub height: usize,
    /// Columns of the grid.
    pub width: usize,
    /// σ of S2, in pixels of this grid.
    pub sigma_px: f32,
}

impl Default for PriorMapConfig {
    /// The reference: 240x320, σ = 10 px (spec §2.5).
    fn default() -> Self {
        Self { height: REFERENCE_HEIGHT, width: REFERENCE_WIDTH, sigma_px: REFERENCE_SIGMA_PX }
    }
}

impl PriorMapConfig {
    /// A `width` x `height` grid whose S2 σ is the reference's scaled by `height / 240`, so that S2 covers the same
    /// share of the image as in the reference grid (training at another input size). The reference size gives
    /// [`PriorMapConfig::default`] exactly.
    pub fn scaled(width: usize, height: usize) -> Self {
        let sigma_px = REFERENCE_SIGMA_PX * (height as f32 / REFERENCE_HEIGHT as f32);
        Self { height, width, sigma_px }
    }
}

/// The two prior channels.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorMaps {
    /// S1: depth of the nearest prior point, metres.
    pub s1_depth_m: Grid<f32>,
    /// S2: `exp(-d²/2σ²)` of the distance `d` (px) to the nearest prior point; 1 on a point.
    pub s2_proximity: Grid<f32>,
    /// How many points had a usable depth (finite, > 0, at most 10 km) and were used.
    pub used_points: usize,
}

impl PriorMaps {
    /// True when no point was usable: both channels are all zero, the "null prior" of the RGB-only model
    /// (spec §2.5: what the reference's crashing zero-feature branch would produce).
    pub fn is_null(&self) -> bool {
        self.used_points == 0
    }

    /// Channel-major `2 x H x W` values (S1 then S2), the layout the network takes.
    pub fn to_chw(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(2 * self.s1_depth_m.as_slice().len());
        v.extend_from_slice(self.s1_depth_m.as_slice());
        v.extend_from_slice(self.s2_proximity.as_slice());
        v
    }
}

/// Builds S1 and S2 from `points` in their given order (the order decides ties, spec §2.5 step 4).
///
/// Points without a usable depth ([`SparsePoint::has_usable_depth`]: finite, > 0, at most 10 km) or whose
/// coordinates are not finite are skipped. Coordinates are
/// rounded half to even, like `torch.round`; points off the grid are kept. With no usable point the result is the
/// all-zero null prior (check [`PriorMaps::is_null`] to warn). A zero-sized grid is an error.
pub fn prior_maps(points: &[SparsePoint], config: &PriorMapConfig) -> uwdepth_core::Result<PriorMaps> {
    let (h, w) = (config.height, config.width);
    let used: Vec<&SparsePoint> = points.iter().filter(|p| is_placeable(p)).collect();
    if used.is_empty() {
        return Ok(PriorMaps {
            s1_depth_m: Grid::filled(w, h, 0.0)?,
            s2_proximity: Grid::filled(w, h, 0.0)?,
            used_points: 0,
        });
    }
    let sites: Vec<(i64, i64)> = used.iter().map(|p| (grid_coordinate(p.row), grid_coordinate(p.col))).collect();
    let nearest = nearest_sites(&sites, h, w);
    let gaussian = ReferenceGaussian::new(config.sigma_px);
    let s1 = nearest.iter().map(|n| used[n.index as usize].depth_m as f32).collect();
    let s2 = gaussian.map_dist2(&nearest);
    Ok(PriorMaps { s1_depth_m: Grid::new(w, h, s1)?, s2_proximity: Grid::new(w, h, s2)?, used_points: used.len() })
}

/// Largest squared distance (px²) memoised by [`ReferenceGaussian::map_dist2`]: a 4 MiB table, enough for any
/// in-grid point on a 1024x1024 grid.
const MAX_MEMO_DIST2: usize = 1 << 20;

/// Coordinates are clamped to ±this many pixels so that squared distances stay far inside `i64`; a point that far
/// off the grid only matters when every point is, and then only its direction does.
pub const MAX_COORDINATE_PX: f64 = (1u64 << 24) as f64;

/// Whether a point goes into the maps: a usable depth ([`SparsePoint::has_usable_depth`]) and finite coordinates.
pub(crate) fn is_placeable(p: &SparsePoint) -> bool {
    p.has_usable_depth() && p.row.is_finite() && p.col.is_finite()
}

/// `torch.round` (half to even) of a coordinate, clamped to ±[`MAX_COORDINATE_PX`]: the pixel a point sits on.
pub(crate) fn grid_coordinate(v: f64) -> i64 {
    v.round_ties_even().clamp(-MAX_COORDINATE_PX, MAX_COORDINATE_PX) as i64
}

/// `exp(Normal(0, σ).log_prob(d)) / exp(Normal(0, σ).log_prob(0))` evaluated in float32 step by step as
/// `torch.distributions.Normal` does, with correctly rounded `sqrt` and `exp`. PyTorch itself uses MKL's kernels,
/// whose last ulp depends on the machine; this is bit-identical with the reference wherever those kernels round
/// correctly (all integer distances, most pixels) and within 2.1e-7 elsewhere.
struct ReferenceGaussian {
    two_var: f32,
    log_scale: f32,
    log_sqrt_two_pi: f32,
    peak: f32,
}

impl ReferenceGaussian {
    fn new(sigma: f32) -> Self {
        let mut g = Self {
            two_var: 2.0 * (sigma * sigma),
            log_scale: sigma.ln(),
            log_sqrt_two_pi: (2.0 * std::f64::consts::PI).sqrt().ln() as f32,
            peak: 1.0,
        };
        g.peak = g.log_prob(0.0).exp();
        g
    }

    fn log_prob(&self, d: f32) -> f32 {
        -(d * d) / self.two_var - self.log_scale - self.log_sqrt_two_pi
    }

    /// S2 of every pixel. S2 depends only on the integer squared distance, and a frame has few distinct ones,
    /// so values are memoised in a table indexed by `dist2` (when the largest one is small enough).
    fn map_dist2(&self, nearest: &[crate::nearest::Nearest]) -> Vec<f32> {
        let max = nearest.iter().map(|n| n.dist2).max().unwrap_or(0);
        match usize::try_from(max).ok().filter(|&m| m <= MAX_MEMO_DIST2) {
            Some(max) => {
                let mut memo = vec![f32::NAN; max + 1];
                nearest
                    .iter()
                    .map(|n| {
                        let slot = &mut memo[n.dist2 as usize];
                        if slot.is_nan() {
                            *slot = self.at_dist2(n.dist2);
                        }
                        *slot
                    })
                    .collect()
            }
            None => nearest.iter().map(|n| self.at_dist2(n.dist2)).collect(),
        }
    }

    fn at_dist2(&self, dist2: i64) -> f32 {
        // The reference takes the float32 square root of the integer squared distance.
        let d = (dist2 as f32).sqrt();
        self.log_prob(d).exp() / self.peak
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(row: f64, col: f64, depth_m: f64) -> SparsePoint {
        SparsePoint { row, col, depth_m }
    }

    #[test]
    fn no_usable_point_gives_the_null_prior() {
        let cfg = PriorMapConfig { height: 4, width: 5, ..PriorMapConfig::default() };
        let maps =
            prior_maps(&[pt(1.0, 1.0, 0.0), pt(2.0, 2.0, -1.0), pt(0.0, 0.0, f64::NAN), pt(3.0, 3.0, 1e308)], &cfg)
                .unwrap();
        assert!(maps.is_null());
        assert!(maps.to_chw().iter().all(|&v| v == 0.0));
        assert!(prior_maps(&[], &cfg).unwrap().is_null());
    }

    #[test]
    fn grid_size_and_sigma_are_configurable() {
        let cfg = PriorMapConfig { height: 3, width: 7, sigma_px: 2.0 };
        let maps = prior_maps(&[pt(1.0, 0.4, 2.5)], &cfg).unwrap();
        assert_eq!((maps.s1_depth_m.width(), maps.s1_depth_m.height()), (7, 3));
        assert!(maps.s1_depth_m.as_slice().iter().all(|&v| v == 2.5));
        // Distance sigma (2 px) → exp(-1/2).
        let at_sigma = maps.s2_proximity.get(1, 2).unwrap();
        assert!((at_sigma - (-0.5f32).exp()).abs() < 1e-6, "{at_sigma}");
        assert_eq!(maps.s2_proximity.get(1, 0), Some(1.0));
    }

    #[test]
    fn far_off_grid_points_do_not_overflow() {
        let cfg = PriorMapConfig { height: 2, width: 2, ..PriorMapConfig::default() };
        let maps = prior_maps(&[pt(1e300, -1e300, 3.0), pt(f64::NAN, 0.0, 1.0)], &cfg).unwrap();
        assert_eq!(maps.used_points, 1);
        assert!(maps.s1_depth_m.as_slice().iter().all(|&v| v == 3.0));
        assert!(maps.s2_proximity.as_slice().iter().all(|&v| v == 0.0));
    }

    #[test]
    fn coordinates_round_half_to_even() {
        let cfg = PriorMapConfig { height: 1, width: 4, ..PriorMapConfig::default() };
        // 1.5 rounds to 2 and 0.5 rounds to 0 (torch.round); column 1 ties and goes to the first point.
        let maps = prior_maps(&[pt(0.0, 1.5, 1.0), pt(0.0, 0.5, 2.0)], &cfg).unwrap();
        assert_eq!(maps.s1_depth_m.as_slice(), &[2.0, 1.0, 1.0, 1.0]);
        assert_eq!(maps.s2_proximity.get(0, 2), Some(1.0));
    }
}
