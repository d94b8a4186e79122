//! S1/S2 against the authors' `get_depth_prior_from_features` (`prior_frame0.safetensors` and the `prior` of
//! `uw_1.safetensors`, spec §12.4 / §12.1).
//!
//! S1 (nearest-prior depth, including every tie) is bit-exact. S2 is bit-exact at every integer distance and in
//! 83-95 % of the pixels, and elsewhere within 2.1e-7 (last float32 ulps of `exp`). The fixture's last ulps are
//! those of the MKL `sqrt`/`exp` kernels of the machine that made it: the authors' own code run with torch 2.9 on
//! this project's machine differs from the fixture in 6,775 S2 pixels by up to the same 2.09e-7, while S1 is
//! identical (`tools/reference_priors_torch.py`). uwdepth evaluates S2 step by step in correctly rounded float32, which
//! is the same on every machine; [`S2_TOLERANCE`] bounds the rest.
#![allow(clippy::unwrap_used)]

use uwdepth_core::SparsePoint;
use uwdepth_dense_priors::{PriorMapConfig, prior_maps};
use uwdepth_testkit::Fixture;

fn points(rows: &[f64]) -> Vec<SparsePoint> {
    rows.chunks_exact(3).map(|r| SparsePoint { row: r[0], col: r[1], depth_m: r[2] }).collect()
}

/// Largest |S2 - reference| accepted (measured: 2.09e-7 on every fixture).
const S2_TOLERANCE: f32 = 2.5e-7;

fn assert_maps_equal(pts: &[SparsePoint], want: &[f32], what: &str) {
    let maps = prior_maps(pts, &PriorMapConfig::default()).unwrap();
    let got = maps.to_chw();
    assert_eq!(got.len(), want.len());
    let plane = got.len() / 2;
    let s1 = (0..plane).filter(|&i| got[i] != want[i]).count();
    let s2 = (plane..2 * plane).filter(|&i| got[i].to_bits() != want[i].to_bits()).count();
    let max_s2 = uwdepth_testkit::max_abs_diff(&got[plane..], &want[plane..]);
    assert_eq!(s1, 0, "{what}: S1 differs at {s1} px");
    assert!(max_s2 <= S2_TOLERANCE, "{what}: S2 differs by up to {max_s2:e}");
    println!(
        "{what}: S2 bit-identical in {:.1} % of pixels, max |diff| {max_s2:e}",
        100.0 - 100.0 * s2 as f64 / plane as f64
    );
}

#[test]
fn file_order_reversed_order_and_seed1_subset() {
    uwdepth_testkit::require_shared!("file_order_reversed_order_and_seed1_subset");
    let fx = Fixture::load("prior_frame0.safetensors");
    let file = points(&fx.tensor("features_file").values);
    assert_eq!(file.len(), 410);
    assert_maps_equal(&file, &fx.tensor("prior_all_file_order").f32(), "file order");
    let reversed: Vec<SparsePoint> = file.iter().rev().copied().collect();
    assert_maps_equal(&reversed, &fx.tensor("prior_all_reversed_order").f32(), "reversed order");
    let selected = points(&fx.tensor("features_selected_seed1").values);
    assert_maps_equal(&selected, &fx.tensor("prior_seed1").f32(), "seed-1 subset");
}

#[test]
fn synthetic_edge_cases() {
    uwdepth_testkit::require_shared!("synthetic_edge_cases");
    let fx = Fixture::load("prior_frame0.safetensors");
    let synth = points(&fx.tensor("features_synth").values);
    assert_maps_equal(&synth, &fx.tensor("prior_synth").f32(), "features_synth");
}

#[test]
fn uw1_prior_from_features_selected() {
    uwdepth_testkit::require_shared!("uw1_prior_from_features_selected");
    let fx = Fixture::load("uw_1.safetensors");
    let selected = points(&fx.tensor("features_selected").values);
    assert_maps_equal(&selected, &fx.tensor("prior").f32(), "uw_1 prior");
}

#[test]
fn s2_of_integer_distances() {
    uwdepth_testkit::require_shared!("s2_of_integer_distances");
    let fx = Fixture::load("prior_frame0.safetensors");
    let want = fx.tensor("s2_of_distance_0_399").f32();
    // One point at the origin of a 1 x 400 grid: pixel col has distance col.
    let cfg = PriorMapConfig { height: 1, width: 400, ..PriorMapConfig::default() };
    let maps = prior_maps(&[SparsePoint { row: 0.0, col: 0.0, depth_m: 1.0 }], &cfg).unwrap();
    let got = maps.s2_proximity.as_slice();
    let diff: Vec<usize> = (0..400).filter(|&i| got[i].to_bits() != want[i].to_bits()).collect();
    assert!(diff.is_empty(), "S2 differs at distances {diff:?}");
}
