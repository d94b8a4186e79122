//! The shipped prior CSVs of the example frames (made by the authors' extractor from each frame's real
//! predecessor) lie on our 62-per-patch keypoints, with exactly the shipped depth read from the GT.
#![allow(clippy::unwrap_used)]

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_core::resize::opencv::resize_linear_rgb;
use uwdepth_sparse::GrayImage;
use uwdepth_sparse::lookup::GroundTruthGrid;
use uwdepth_sparse::sift::detect_grid;
use uwdepth_testkit::examples_dir;

/// How far (640x480 pixels) a shipped point may be from our keypoint: the CSV holds OpenCV's float32 position
/// times 0.5 in float64, so a reproduced keypoint is exact up to OpenCV's own rounding.
const ON_KEYPOINT_PX: f32 = 0.01;

#[test]
fn shipped_rows_lie_on_our_keypoints_with_the_shipped_depth() {
    let (mut rows, mut on_ours, mut exact_depth) = (0usize, 0usize, 0usize);
    for frame in 0..12 {
        let stem = format!("{frame:04}");
        let dir = examples_dir();
        let rgb = read_rgb(&dir.join(format!("rgb/{stem}.tiff"))).unwrap();
        let gray = GrayImage::from_rgb(&resize_linear_rgb(&rgb, 640, 480).unwrap());
        let keypoints = detect_grid(&gray, 62).unwrap().keypoints;
        let gt = GroundTruthGrid::new(&read_depth(&dir.join(format!("depth/{stem}_depth.tif"))).unwrap()).unwrap();
        let shipped = read_sparse_priors(&dir.join(format!("features/{stem}_features.csv"))).unwrap();
        let (mut frame_rows, mut frame_on) = (0usize, 0usize);
        for p in &shipped.points {
            let (x, y) = ((p.col * 2.0) as f32, (p.row * 2.0) as f32);
            frame_rows += 1;
            if let Some(k) =
                keypoints.iter().find(|k| (k.x - x).abs() <= ON_KEYPOINT_PX && (k.y - y).abs() <= ON_KEYPOINT_PX)
            {
                frame_on += 1;
                let ours = gt.priors(&[(k.x, k.y)]);
                exact_depth += usize::from(ours.first().is_some_and(|o| o.depth_m == p.depth_m));
            }
        }
        let share = frame_on as f64 / frame_rows as f64;
        eprintln!("frame {stem}: {frame_on} of {frame_rows} shipped rows on our keypoints ({:.1} %)", 100.0 * share);
        assert!(share >= 0.99, "frame {stem}: only {:.1} %", 100.0 * share);
        rows += frame_rows;
        on_ours += frame_on;
    }
    eprintln!("all: {on_ours} of {rows} on our keypoints, {exact_depth} of them with exactly the shipped depth");
    // The README quotes 3311 of 3313; at most twice the 2 missed rows may be missed.
    assert!(rows - on_ours <= 4, "{on_ours} of {rows} shipped rows on our keypoints");
    assert_eq!(exact_depth, on_ours, "every reproduced row gets exactly the shipped depth");
}
