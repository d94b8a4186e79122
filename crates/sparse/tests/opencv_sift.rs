//! SIFT on the reference's patch grid against OpenCV 5.1's keypoints on the 12 example frames
//! (`testdata/sift`, made by `tools/golden_opencv_sift.py`).
#![allow(clippy::unwrap_used)]

use std::path::Path;

use uwdepth_core::io::rgb::read_rgb;
use uwdepth_core::resize::opencv::resize_linear_rgb;
use uwdepth_sparse::GrayImage;
use uwdepth_sparse::sift::{GRID, Keypoint, detect_grid};
use uwdepth_testkit::{examples_dir, project_root};

/// Position tolerance of a matched keypoint (pixels of the 640x480 image).
const POSITION_TOL_PX: f32 = 0.01;
/// Share of OpenCV's keypoints we must reproduce: 99.77 % and 99.69 % measured (README: 99.7-99.8 %), so at most
/// twice the larger miss share (0.31 %) may be missed.
const MIN_MATCHED: f64 = 0.9938;
/// Largest per-patch count difference.
const MAX_COUNT_DIFF: i64 = 2;

struct CvKeypoint {
    patch: usize,
    x: f32,
    y: f32,
}

fn read_golden(path: &Path) -> Vec<CvKeypoint> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            CvKeypoint { patch: f[0].parse().unwrap(), x: f[1].parse().unwrap(), y: f[2].parse().unwrap() }
        })
        .collect()
}

fn ours(stem: &str, per_patch: usize) -> Vec<Keypoint> {
    let rgb = read_rgb(&examples_dir().join("rgb").join(format!("{stem}.tiff"))).unwrap();
    let small = resize_linear_rgb(&rgb, 640, 480).unwrap();
    detect_grid(&GrayImage::from_rgb(&small), per_patch).unwrap().keypoints
}

#[test]
fn the_standalone_set_is_the_matching_set_cut_to_its_budget() {
    for frame in [0, 5] {
        let rgb = read_rgb(&examples_dir().join("rgb").join(format!("{frame:04}.tiff"))).unwrap();
        let gray = GrayImage::from_rgb(&resize_linear_rgb(&rgb, 640, 480).unwrap());
        let direct = detect_grid(&gray, 25).unwrap();
        let derived = detect_grid(&gray, 62).unwrap().retain_best_per_patch(25);
        assert_eq!(direct.keypoints, derived.keypoints);
        assert_eq!(direct.descriptors, derived.descriptors);
    }
}

#[test]
fn keypoints_agree_with_opencv_on_every_example_frame() {
    for per_patch in [62, 25] {
        let (mut total, mut matched) = (0usize, 0usize);
        let mut worst_count_diff = 0i64;
        for frame in 0..12 {
            let stem = format!("{frame:04}");
            let golden = read_golden(&project_root().join(format!("testdata/sift/{stem}_n{per_patch}.csv")));
            let mine = ours(&stem, per_patch);
            for patch in 0..GRID * GRID {
                let a = golden.iter().filter(|k| k.patch == patch).count() as i64;
                let b = mine.iter().filter(|k| k.patch == patch).count() as i64;
                worst_count_diff = worst_count_diff.max((a - b).abs());
                assert!((a - b).abs() <= MAX_COUNT_DIFF, "frame {stem} patch {patch}: OpenCV {a}, ours {b}");
            }
            for cv in &golden {
                total += 1;
                let hit = mine.iter().any(|k| {
                    k.patch == cv.patch
                        && (k.x - cv.x).abs() <= POSITION_TOL_PX
                        && (k.y - cv.y).abs() <= POSITION_TOL_PX
                });
                matched += usize::from(hit);
            }
        }
        let share = matched as f64 / total as f64;
        eprintln!(
            "{per_patch} per patch: {matched} of {total} OpenCV keypoints within {POSITION_TOL_PX} px ({:.2} %), worst per-patch count difference {worst_count_diff}",
            100.0 * share
        );
        assert!(share >= MIN_MATCHED, "{per_patch} per patch: only {:.2} % matched", 100.0 * share);
    }
}
