//! Fuzzing the readers of camera files users give `priors --poses`: TUM trajectories, intrinsics JSON and ROS
//! `camera_info` YAML. Mutated
//! files and random bytes give `Ok` or a typed error, never a panic or a hang (uwdepth_testkit::fuzz).
#![allow(clippy::unwrap_used)]

use uwdepth_synth::{CameraIntrinsics, read_tum_poses};
use uwdepth_testkit::fuzz::fuzz_file_parser;

/// Inputs per parser (the README's reliability table quotes these counts).
const INPUTS: usize = 20_000;

#[test]
fn tum_trajectories() {
    let seeds = vec![
        b"# timestamp tx ty tz qx qy qz qw\n0.0 1.0 2.0 -3.0 0 0 0 1\n0.1 1.03 2.0 -3.0 0.0087 0 0 0.99996\n".to_vec(),
        b"0 0 0 0 0.5 0.5 0.5 0.5\r\n1e-3 1e3 -1e3 0 0 0.7071068 0 0.7071068\r\n".to_vec(),
    ];
    let report = fuzz_file_parser("tum-poses", &seeds, "txt", INPUTS, 5, read_tum_poses);
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
}

#[test]
fn intrinsics_json() {
    let seeds = vec![
        br#"{"width": 968, "height": 608, "fx": 691.2, "fy": 691.2, "cx": 483.5, "cy": 303.5}"#.to_vec(),
        b"{\n  \"width\": 320,\n  \"height\": 200,\n  \"fx\": 228.5,\n  \"fy\": 228.5,\n  \"cx\": 159.5,\n  \"cy\": 99.5\n}".to_vec(),
    ];
    let report = fuzz_file_parser("intrinsics-json", &seeds, "json", INPUTS, 6, CameraIntrinsics::read_json);
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
}

#[test]
fn camera_info_yaml() {
    let seeds = vec![
        b"image_width: 968\nimage_height: 608\ncamera_name: front\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
          data: [691.2, 0, 483.5, 0, 691.2, 303.5, 0, 0, 1]\ndistortion_model: plumb_bob\n\
          distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n"
            .to_vec(),
        b"image_width: 320\r\nimage_height: 200  # rectified\r\ncamera_matrix:\r\n  data: [228.5, 0, 159.5,\r\n    \
          0, 228.5, 99.5,\r\n    0, 0, 1]\r\n"
            .to_vec(),
    ];
    let report = fuzz_file_parser("camera-info-yaml", &seeds, "yaml", INPUTS, 7, CameraIntrinsics::read);
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
}
