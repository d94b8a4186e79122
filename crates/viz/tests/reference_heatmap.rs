//! `gray_to_heatmap` + `save_image` quantisation against `heatmap.safetensors` (spec §12.5): exact.
#![allow(clippy::unwrap_used)]

use uwdepth_core::Grid;
use uwdepth_testkit::Fixture;
use uwdepth_viz::{Colormap, INFERNO, Normalisation, heatmap};

#[test]
fn luts_match_matplotlib() {
    uwdepth_testkit::require_shared!("luts_match_matplotlib");
    let fx = Fixture::load("heatmap.safetensors");
    let inferno = fx.tensor("inferno_lut").values;
    let inferno_r = fx.tensor("inferno_r_lut").values;
    for i in 0..256 {
        assert_eq!(INFERNO[i].to_vec(), inferno[i * 3..i * 3 + 3].to_vec(), "inferno {i}");
        assert_eq!(Colormap::InfernoR.entry(i).to_vec(), inferno_r[i * 3..i * 3 + 3].to_vec(), "inferno_r {i}");
    }
}

#[test]
fn minmax_heatmap_matches_reference_u8() {
    uwdepth_testkit::require_shared!("minmax_heatmap_matches_reference_u8");
    let fx = Fixture::load("heatmap.safetensors");
    let gray = fx.tensor("gray");
    let (h, w) = (gray.shape[2], gray.shape[3]);
    let img = heatmap(&Grid::new(w, h, gray.f32()).unwrap(), Colormap::InfernoR, Normalisation::MinMax).unwrap();
    let want = fx.tensor("heatmap_u8").bytes; // 3 x H x W
    let mut diff = 0;
    for c in 0..3 {
        for p in 0..h * w {
            if img.as_raw()[p * 3 + c] != want[c * h * w + p] {
                diff += 1;
            }
        }
    }
    assert_eq!(diff, 0, "{diff} samples differ");
}
