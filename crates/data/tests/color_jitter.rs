//! ColorJitter against torchvision 0.24 (golden data from `tools/golden_color_jitter.py` in `testdata/augment`):
//! brightness and hue in both orders on a crop of example frame 0 plus edge-case pixels, bit-identical.
#![allow(clippy::unwrap_used)]

use uwdepth_core::io::npy::read_npy_2d;
use uwdepth_data::augment::{RgbPlanes, adjust_brightness, adjust_hue};
use uwdepth_testkit::project_root;

/// The same float32 operations in the same order as torchvision: bit-identical (measured: 0 on every case).
const TOLERANCE: f32 = 0.0;

fn planes(name: &str) -> RgbPlanes {
    let a = read_npy_2d(&project_root().join("testdata/augment").join(name)).unwrap();
    RgbPlanes { width: a.cols, height: a.rows / 3, data: a.data.iter().map(|&v| v as f32).collect() }
}

#[test]
fn brightness_and_hue_match_torchvision() {
    let cases = std::fs::read_to_string(project_root().join("testdata/augment/cases.txt")).unwrap();
    let input = planes("input.npy");
    let mut checked = 0;
    for line in cases.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let (brightness, hue): (f32, f32) = (f[1].parse().unwrap(), f[2].parse().unwrap());
        let mut got = input.clone();
        if f[3] == "hue_first" {
            adjust_hue(&mut got, hue);
            adjust_brightness(&mut got, brightness);
        } else {
            adjust_brightness(&mut got, brightness);
            adjust_hue(&mut got, hue);
        }
        let want = planes(&format!("case_{}.npy", f[0]));
        let max = uwdepth_testkit::max_abs_diff(&got.data, &want.data);
        println!("case {line}: max |diff| {max:e}");
        assert!(max <= TOLERANCE, "case {line}: max |diff| {max:e}");
        checked += 1;
    }
    assert_eq!(checked, 4);
}
