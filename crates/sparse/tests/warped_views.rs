//! Ground-truth pairs from the example frames: second views rendered with the GT depth and a known camera motion
//! (`testdata/warped`, made by `tools/golden_warped_views.py`), and the inlier precision and recall of our
//! matching beside OpenCV 5.1's on the same pairs.
#![allow(clippy::unwrap_used)]

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_sparse::FrameFeatures;
use uwdepth_sparse::fundamental::{Method, estimate};
use uwdepth_sparse::matching::mutual_matches;
use uwdepth_testkit::{csv_record, examples_dir, median, project_root};

/// The script's camera: f = 700 px, principal point at the centre of 968x608.
const F: f64 = 700.0;
const W: f64 = 968.0;
const H: f64 = 608.0;
/// The script's motion: a 2° turn about y, then t = (0.08, 0.02, 0.05) m.
const YAW_DEG: f64 = 2.0;
const T: [f64; 3] = [0.08, 0.02, 0.05];
/// A match is correct within this many pixels (640x480) of the GT position.
const TOL_PX: f64 = 1.0;
/// Ours may be this many percentage points from OpenCV's; medians over 10 seeds and 10 match orders (see
/// `middlebury.rs`).
const POINTS_TOL: f64 = 1.0;
const SEEDS: u64 = 10;

/// Where a 640x480 keypoint of the source lands in the second view, if its depth is known.
fn expected(x: f64, y: f64, depth: &uwdepth_core::DepthMap) -> Option<(f64, f64)> {
    let (cx, cy) = ((W - 1.0) / 2.0, (H - 1.0) / 2.0);
    let (xo, yo) = ((x + 0.5) * W / 640.0 - 0.5, (y + 0.5) * H / 480.0 - 0.5);
    let (r, c) = ((yo.round().clamp(0.0, H - 1.0)) as usize, (xo.round().clamp(0.0, W - 1.0)) as usize);
    let d = f64::from(depth.as_slice()[r * W as usize + c]);
    if d <= 0.0 {
        return None;
    }
    let p = [(xo - cx) / F * d, (yo - cy) / F * d, d];
    let (s, co) = YAW_DEG.to_radians().sin_cos();
    let q = [co * p[0] + s * p[2] + T[0], p[1] + T[1], -s * p[0] + co * p[2] + T[2]];
    let (u, v) = (F * q[0] / q[2] + cx, F * q[1] / q[2] + cy);
    Some(((u + 0.5) * 640.0 / W - 0.5, (v + 0.5) * 480.0 / H - 0.5))
}

#[test]
fn precision_and_recall_on_rendered_second_views_match_opencv() {
    let golden = project_root().join("testdata/warped/opencv.csv");
    for stem in ["0000", "0002"] {
        let source =
            FrameFeatures::detect(&read_rgb(&examples_dir().join(format!("rgb/{stem}.tiff"))).unwrap()).unwrap();
        let second = FrameFeatures::detect(
            &read_rgb(&project_root().join(format!("testdata/warped/{stem}_second.png"))).unwrap(),
        )
        .unwrap();
        let depth = read_depth(&examples_dir().join(format!("depth/{stem}_depth.tif"))).unwrap();
        let matches = mutual_matches(&source.matching.descriptors, &second.matching.descriptors);
        let kp =
            |f: &FrameFeatures, i: usize| (f64::from(f.matching.keypoints[i].x), f64::from(f.matching.keypoints[i].y));
        let a: Vec<(f64, f64)> = matches.iter().map(|m| kp(&source, m.0)).collect();
        let b: Vec<(f64, f64)> = matches.iter().map(|m| kp(&second, m.1)).collect();
        let gt: Vec<Option<(f64, f64)>> = a.iter().map(|&(x, y)| expected(x, y, &depth)).collect();
        let correct: Vec<bool> = gt
            .iter()
            .zip(&b)
            .map(|(g, w)| g.is_some_and(|(u, v)| (u - w.0).abs() <= TOL_PX && (v - w.1).abs() <= TOL_PX))
            .collect();
        let n_correct = correct.iter().filter(|&&c| c).count();
        for (name, method) in [("lmeds", Method::LMedS), ("ransac", Method::Ransac { threshold_px: 3.0 })] {
            let (mut precisions, mut recalls) = (Vec::new(), Vec::new());
            for seed in 0..SEEDS {
                let fit = estimate(&a, &b, method, seed).unwrap();
                let inl_known = (0..a.len()).filter(|&i| fit.inliers[i] && gt[i].is_some()).count();
                let inl_correct = (0..a.len()).filter(|&i| fit.inliers[i] && correct[i]).count();
                precisions.push(inl_correct as f64 / inl_known as f64);
                recalls.push(inl_correct as f64 / n_correct as f64);
            }
            let (precision, recall) = (median(&mut precisions), median(&mut recalls));
            let record = csv_record(&golden, &[stem, name]);
            let cv = [record["precision_median"], record["recall_median"]];
            eprintln!(
                "{stem} {name}: {} matches with GT, {n_correct} correct; precision {:.1} % (OpenCV {:.1} %), recall {:.1} % (OpenCV {:.1} %)",
                gt.iter().filter(|g| g.is_some()).count(),
                100.0 * precision,
                100.0 * cv[0],
                100.0 * recall,
                100.0 * cv[1]
            );
            assert!((precision - cv[0]).abs() * 100.0 <= POINTS_TOL, "{stem} {name} precision");
            assert!((recall - cv[1]).abs() * 100.0 <= POINTS_TOL, "{stem} {name} recall");
        }
    }
}
