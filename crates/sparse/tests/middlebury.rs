//! The real Middlebury Motorcycle stereo pair (`../shared/data/middlebury-motorcycle`, GT disparity): matching
//! precision and recall of the epipolar inliers beside OpenCV 5.1's (`testdata/middlebury/opencv.csv`, made by
//! `tools/golden_opencv_middlebury.py`), and metric depth by disparity and by two-view triangulation against GT.
#![allow(clippy::unwrap_used)]

use uwdepth_core::camera::{CameraIntrinsics, Pose};
use uwdepth_core::geometry::Vec3;
use uwdepth_core::io::npy::read_npz_2d;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_sparse::GrayImage;
use uwdepth_sparse::fundamental::{Method, estimate};
use uwdepth_sparse::matching::mutual_matches;
use uwdepth_sparse::sift::detect_grid;
use uwdepth_sparse::triangulate::{TriangulationFilter, stereo_depth, triangulate};
use uwdepth_testkit::{csv_record, median, project_root, shared_dir};

/// Calibration of the downsampled pair (the data's README).
const FOCAL_PX: f64 = 994.978;
const BASELINE_M: f64 = 0.193001;
const DOFFS_PX: f64 = 31.086;
/// A match is correct within this many pixels of the GT correspondence.
const CORRECT_TOL_PX: f64 = 1.0;
/// Ours may be this many percentage points from OpenCV's precision and recall.
const POINTS_TOL: f64 = 1.0;
/// Seeds of the robust estimators.
const SEEDS: u64 = 10;

#[test]
fn motorcycle_matching_and_depth() {
    uwdepth_testkit::require_shared!("motorcycle_matching_and_depth");
    let dir = shared_dir().join("data/middlebury-motorcycle");
    let left = read_rgb(&dir.join("motorcycle_left.png")).unwrap();
    let right = read_rgb(&dir.join("motorcycle_right.png")).unwrap();
    let disp = read_npz_2d(&dir.join("motorcycle_disp.npz"), Some("arr_0")).unwrap();
    let fl = detect_grid(&GrayImage::from_rgb(&left), 62).unwrap();
    let fr = detect_grid(&GrayImage::from_rgb(&right), 62).unwrap();
    let matches = mutual_matches(&fl.descriptors, &fr.descriptors);
    let pts = |f: &uwdepth_sparse::Features, i: usize| (f64::from(f.keypoints[i].x), f64::from(f.keypoints[i].y));
    let a: Vec<(f64, f64)> = matches.iter().map(|m| pts(&fl, m.0)).collect();
    let b: Vec<(f64, f64)> = matches.iter().map(|m| pts(&fr, m.1)).collect();
    let gt_d: Vec<f64> = a
        .iter()
        .map(|&(x, y)| {
            let (r, c) = ((y.round() as usize).min(disp.rows - 1), (x.round() as usize).min(disp.cols - 1));
            disp.data[r * disp.cols + c]
        })
        .collect();
    let known: Vec<bool> = gt_d.iter().map(|d| d.is_finite()).collect();
    let correct: Vec<bool> = (0..a.len())
        .map(|i| {
            known[i]
                && (b[i].1 - a[i].1).abs() <= CORRECT_TOL_PX
                && ((a[i].0 - b[i].0) - gt_d[i]).abs() <= CORRECT_TOL_PX
        })
        .collect();
    let n_correct = correct.iter().filter(|&&c| c).count();
    let golden = project_root().join("testdata/middlebury/opencv.csv");
    // One draw of LMedS moves precision and recall by about ±1.5 points, so medians are compared: ours over ten
    // seeds, OpenCV's over ten orders of the matches (its sampler has a fixed seed; tools/opencv_inliers.py).
    for (name, method) in [("lmeds", Method::LMedS), ("ransac", Method::Ransac { threshold_px: 3.0 })] {
        let (mut precisions, mut recalls) = (Vec::new(), Vec::new());
        for seed in 0..SEEDS {
            let fit = estimate(&a, &b, method, seed).unwrap();
            let inl_known = (0..a.len()).filter(|&i| fit.inliers[i] && known[i]).count();
            let inl_correct = (0..a.len()).filter(|&i| fit.inliers[i] && correct[i]).count();
            precisions.push(inl_correct as f64 / inl_known as f64);
            recalls.push(inl_correct as f64 / n_correct as f64);
        }
        let (precision, recall) = (median(&mut precisions), median(&mut recalls));
        let record = csv_record(&golden, &[name]);
        let cv = [record["precision_median"], record["recall_median"]];
        eprintln!(
            "{name}: {} matches with GT, {n_correct} correct; inliers: precision {:.1} % (OpenCV {:.1} %), recall {:.1} % (OpenCV {:.1} %), medians over {SEEDS} seeds",
            known.iter().filter(|&&k| k).count(),
            100.0 * precision,
            100.0 * cv[0],
            100.0 * recall,
            100.0 * cv[1]
        );
        assert!((precision - cv[0]).abs() * 100.0 <= POINTS_TOL, "{name} precision");
        assert!((recall - cv[1]).abs() * 100.0 <= POINTS_TOL, "{name} recall");
    }

    // Depth of the RANSAC inliers that lie on one row (a rectified pair), by disparity and by triangulation.
    let fit = estimate(&a, &b, Method::Ransac { threshold_px: 3.0 }, 0).unwrap();
    let (width, height) = (left.width(), left.height());
    let k_left = CameraIntrinsics { width, height, fx: FOCAL_PX, fy: FOCAL_PX, cx: 370.0, cy: 250.0 };
    let k_right = CameraIntrinsics { cx: 370.0 + DOFFS_PX, ..k_left };
    let pose = Pose { position: Vec3::new(-BASELINE_M, 0.0, 0.0), ..Pose::IDENTITY };
    let filter = TriangulationFilter::default();
    let (mut stereo_err, mut tri_err) = (Vec::new(), Vec::new());
    for i in (0..a.len()).filter(|&i| fit.inliers[i] && known[i] && (b[i].1 - a[i].1).abs() <= 1.0) {
        let z_gt = FOCAL_PX * BASELINE_M / (gt_d[i] + DOFFS_PX);
        if let Some((z, _)) = stereo_depth(FOCAL_PX, BASELINE_M, DOFFS_PX, a[i].0, b[i].0) {
            stereo_err.push((z - z_gt).abs() / z_gt);
        }
        if let Some(t) = triangulate(&k_left, &k_right, &pose, a[i], b[i], &filter) {
            tri_err.push((t.depth_m - z_gt).abs() / z_gt);
        }
    }
    let (n_stereo, n_tri) = (stereo_err.len(), tri_err.len());
    let (m_stereo, m_tri) = (median(&mut stereo_err), median(&mut tri_err));
    eprintln!("disparity depth: {n_stereo} points, median |rel error| {:.2} %", 100.0 * m_stereo);
    eprintln!("triangulated depth: {n_tri} points kept, median |rel error| {:.2} %", 100.0 * m_tri);
    // The README quotes 0.2 % (measured 0.21 % for both); about twice that is the bound.
    assert!(m_stereo <= 0.0042 && m_tri <= 0.0042, "{m_stereo} {m_tri}");
    assert!(n_tri > 200, "{n_tri} points");
}
