//! Undistortion against OpenCV 5.1 (`testdata/undistort`, made by `tools/golden_opencv_undistort.py`): the camera
//! read from the ROS camera_info YAML with its plumb_bob distortion, `undistortPoints` (converged) on a 23x15 grid
//! of points, and `undistort` of example frame 0005.
#![allow(clippy::unwrap_used)]

use uwdepth_core::camera::CameraIntrinsics;
use uwdepth_core::camera::distortion::{undistort_image, undistort_point};
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_testkit::{examples_dir, project_root};

#[test]
fn points_and_image_match_opencv() {
    let dir = project_root().join("testdata/undistort");
    let (k, d) = CameraIntrinsics::read_calibration(&dir.join("camera_info.yaml")).unwrap();
    let d = d.expect("the golden camera has distortion");
    assert!(CameraIntrinsics::read(&dir.join("camera_info.yaml")).is_err(), "read refuses a distorted camera");

    let text = std::fs::read_to_string(dir.join("points.csv")).unwrap();
    let mut worst = 0.0f64;
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|t| t.parse().unwrap()).collect();
        let (u, w) = undistort_point(v[0], v[1], &k, &d);
        worst = worst.max((u - v[2]).abs()).max((w - v[3]).abs());
    }
    assert_eq!(text.lines().count(), 1 + 23 * 15);
    // Measured 3.0e-7 px (20 iterations against OpenCV's converged 100).
    assert!(worst <= 6e-7, "points differ from OpenCV by up to {worst:e} px");

    let frame = read_rgb(&examples_dir().join("rgb/0005.tiff")).unwrap();
    let ours = undistort_image(&frame, &k, &d).unwrap();
    let cv = read_rgb(&dir.join("0005_undistorted.png")).unwrap();
    let (mut max, mut off_by_more_than_one) = (0u8, 0usize);
    for (a, b) in ours.as_raw().iter().zip(cv.as_raw()) {
        let diff = a.abs_diff(*b);
        max = max.max(diff);
        off_by_more_than_one += usize::from(diff > 1);
    }
    // OpenCV remaps with 5-bit fixed-point weights, ours are exact: measured 12 of 1765632 values differ by 2,
    // none by more.
    assert!(max <= 2 && off_by_more_than_one <= 24, "max {max}, {off_by_more_than_one} values off by more than 1");
}
