//! The input pipeline against the authors' outputs: Pillow-exact RGB and depth resizes and `ReplaceInvalid`
//! (`uw_1.safetensors`, spec §12.1), OpenCV-exact resizes (golden PNGs from `tools/golden_opencv_resize.py`, and
//! the shipped prior CSVs whose depths are OpenCV-nearest GT lookups, spec §2.7).
#![allow(clippy::unwrap_used)]

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_core::resize::{opencv, pillow};
use uwdepth_core::validity::replace_invalid_with_max;
use uwdepth_testkit::{Fixture, examples_dir, project_root};

#[test]
fn frame0_rgb_target_and_mask_are_bit_exact() {
    uwdepth_testkit::require_shared!("frame0_rgb_target_and_mask_are_bit_exact");
    let fx = Fixture::load("uw_1.safetensors");
    let rgb = read_rgb(&examples_dir().join("rgb/0000.tiff")).unwrap();
    assert_eq!((rgb.width(), rgb.height()), (968, 608));
    let resized = pillow::resize_bicubic_rgb(&rgb, 640, 480).unwrap();
    let want = fx.tensor("rgb_u8_hwc");
    assert_eq!(want.shape, vec![480, 640, 3]);
    let mismatches = resized.as_raw().iter().zip(&want.bytes).filter(|(a, b)| a != b).count();
    assert_eq!(mismatches, 0, "bicubic RGB differs at {mismatches} samples");

    let depth = read_depth(&examples_dir().join("depth/0000_depth.tif")).unwrap();
    let small = pillow::resize_nearest(&depth, 320, 240).unwrap();
    let target = replace_invalid_with_max(&small, "frame 0").unwrap();
    let want_target = fx.tensor("target").f32();
    let want_mask = fx.tensor("mask").bytes;
    assert_eq!(target.depth_m.as_slice(), &want_target[..]);
    let mask: Vec<u8> = target.mask.as_slice().iter().map(|&m| u8::from(m)).collect();
    assert_eq!(mask, want_mask);
}

#[test]
fn opencv_linear_matches_golden_pngs() {
    for stem in ["0000", "0005", "0011"] {
        let rgb = read_rgb(&examples_dir().join(format!("rgb/{stem}.tiff"))).unwrap();
        let ours = opencv::resize_linear_rgb(&rgb, 640, 480).unwrap();
        let want = read_rgb(&project_root().join(format!("testdata/opencv/linear_{stem}.png"))).unwrap();
        let diff = ours.as_raw().iter().zip(want.as_raw()).filter(|(a, b)| a != b).count();
        assert_eq!(diff, 0, "frame {stem}: {diff} samples differ from OpenCV");
    }
}

#[test]
fn opencv_nearest_reproduces_every_shipped_prior_depth() {
    for i in 0..12 {
        let depth = read_depth(&examples_dir().join(format!("depth/{i:04}_depth.tif"))).unwrap();
        let small = opencv::resize_nearest(&depth, 320, 240).unwrap();
        let priors = read_sparse_priors(&examples_dir().join(format!("features/{i:04}_features.csv"))).unwrap();
        assert_eq!(priors.dropped, 0);
        for p in &priors.points {
            let (r, c) = (p.row.round_ties_even() as usize, p.col.round_ties_even() as usize);
            let got = small.get(r, c).unwrap();
            assert_eq!(f64::from(got), p.depth_m, "frame {i} at ({}, {})", p.row, p.col);
        }
    }
}
