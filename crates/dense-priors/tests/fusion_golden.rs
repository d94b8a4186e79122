//! Fusion of a prediction with its priors against a numpy implementation of the same description
//! (`tools/golden_prior_fusion.py`, data in `testdata/fusion`): a 60x80 grid, 40 sub-pixel priors including one off
//! the grid, one with depth 0 and one 10x the prediction (clamped).
#![allow(clippy::unwrap_used)]

use uwdepth_core::Grid;
use uwdepth_core::io::npy::read_npy_2d;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_dense_priors::fusion::fuse_with_priors;
use uwdepth_dense_priors::{PriorMapConfig, prior_maps};
use uwdepth_testkit::project_root;

/// Largest relative differences accepted, float32 against numpy's float64 field and S2, about twice those measured
/// (2.4e-7 for depth, 9.2e-7 for σ, whose `1 - S2` loses digits next to a prior).
const DEPTH_TOLERANCE: f64 = 5e-7;
const SIGMA_TOLERANCE: f64 = 2e-6;

fn grid(name: &str) -> Grid<f32> {
    let a = read_npy_2d(&project_root().join("testdata/fusion").join(name)).unwrap();
    Grid::new(a.cols, a.rows, a.data.iter().map(|&v| v as f32).collect()).unwrap()
}

fn max_relative(got: &Grid<f32>, want: &Grid<f32>) -> f64 {
    assert_eq!((got.width(), got.height()), (want.width(), want.height()));
    got.as_slice()
        .iter()
        .zip(want.as_slice())
        .map(|(&g, &w)| (f64::from(g) - f64::from(w)).abs() / f64::from(w).abs().max(1e-3))
        .fold(0.0, |m, d| if d.is_nan() || m.is_nan() { f64::NAN } else { m.max(d) })
}

#[test]
fn fusion_matches_the_numpy_implementation() {
    let read = read_sparse_priors(&project_root().join("testdata/fusion/priors.csv")).unwrap();
    assert_eq!((read.points.len(), read.dropped), (39, 1), "the prior with depth 0 is dropped");
    let priors = read.points;
    let (mut depth, mut sigma) = (grid("depth.npy"), grid("sigma.npy"));
    let maps = prior_maps(&priors, &PriorMapConfig::scaled(depth.width(), depth.height())).unwrap();
    assert!(fuse_with_priors(&mut depth, Some(&mut sigma), &priors, &maps).unwrap());
    let (d, s) = (max_relative(&depth, &grid("fused_depth.npy")), max_relative(&sigma, &grid("fused_sigma.npy")));
    println!("max relative difference: depth {d:e}, σ {s:e}");
    assert!(d <= DEPTH_TOLERANCE, "depth: {d:e}");
    assert!(s <= SIGMA_TOLERANCE, "σ: {s:e}");
}
