//! A recording of two synthetic frames, read back with the Rerun SDK's decoder: every part at its entity path and
//! frame, the depth bytes unchanged (NaN included), and the file written atomically. (The Python SDK's reading
//! of a whole `uwdepth synth --rerun` recording is checked in `crates/cli/tests/cli_rerun.rs`.)
#![cfg(feature = "sdk")]
#![allow(clippy::unwrap_used, clippy::panic)]

use uwdepth_core::camera::{CameraIntrinsics, Pose};
use uwdepth_core::geometry::Vec3;
use uwdepth_core::io::ply::CloudPoint;
use uwdepth_core::{DepthMap, Grid, RgbImage, SparsePoint};
use uwdepth_rerun::read::{LoggedRow, read_rows};
use uwdepth_rerun::{Cloud, Frame, Priors, Recording, paths};
use uwdepth_testkit::ScratchDir;

const CAMERA: CameraIntrinsics = CameraIntrinsics { width: 40, height: 30, fx: 35.0, fy: 35.0, cx: 19.5, cy: 14.5 };

fn depth(frame: usize) -> DepthMap {
    let mut values: Vec<f32> = (0..20 * 15).map(|i| 1.0 + frame as f32 + i as f32 * 0.01).collect();
    values[7] = f32::NAN;
    DepthMap::new(20, 15, values).unwrap()
}

fn write(path: &std::path::Path) -> Vec<DepthMap> {
    let rgb = RgbImage::new(40, 30, (0..40 * 30 * 3).map(|i| (i % 251) as u8).collect()).unwrap();
    let priors = [SparsePoint { row: 3.0, col: 4.5, depth_m: 2.0 }, SparsePoint { row: 10.0, col: 12.0, depth_m: 3.5 }];
    let s2 = Grid::filled(20, 15, 0.5f32).unwrap();
    let cloud = [CloudPoint { xyz_m: [0.1, 0.2, 2.0], rgb: [10, 20, 30], sigma_m: 0.1 }; 3];
    let depths: Vec<DepthMap> = (0..2).map(depth).collect();
    let mut recording = Recording::create(path, "uwdepth test").unwrap();
    for (i, d) in depths.iter().enumerate() {
        let pose = Pose { position: Vec3::new(i as f64, 0.0, -5.0), ..Pose::IDENTITY };
        let frame = Frame {
            index: i,
            name: "frame",
            stamp_ns: Some(1_700_000_000_000_000_000 + i as i64 * 100_000_000),
            rgb: Some(&rgb),
            camera: Some(CAMERA),
            pose: Some(pose),
            priors: Some(Priors { points: &priors, grid_size: (20, 15) }),
            s1_depth_m: Some(d),
            s2_proximity: Some(&s2),
            depth_m: Some(d),
            sigma_m: Some(d),
            ground_truth_m: Some(d),
            cloud: Some(Cloud { points: &cloud, in_world_frame: i == 1 }),
        };
        recording.log_frame(&frame).unwrap();
    }
    assert!(!path.exists(), "the file appears only when finished");
    assert_eq!(recording.finish().unwrap(), path);
    depths
}

fn row<'a>(rows: &'a [LoggedRow], entity: &str, frame: i64, component: &str) -> &'a LoggedRow {
    rows.iter()
        .find(|r| r.entity == format!("/{entity}") && r.frame == Some(frame) && r.instances.contains_key(component))
        .unwrap_or_else(|| panic!("no {component} at {entity}, frame {frame}"))
}

#[test]
fn every_part_of_a_frame_is_read_back_at_its_path_and_frame() {
    let dir = ScratchDir::new("rerun-recording");
    let path = dir.join("two.rrd");
    let depths = write(&path);
    let rows = read_rows(&path).unwrap();
    assert!(rows.iter().any(|r| r.entity == "/world" && r.frame.is_none()), "the world's view coordinates, static");
    for (f, d) in depths.iter().enumerate() {
        let f64_frame = f as i64;
        let bytes: Vec<u8> = d.as_slice().iter().flat_map(|v| v.to_le_bytes()).collect();
        let logged = row(&rows, paths::DEPTH, f64_frame, "DepthImage:buffer");
        assert_eq!(logged.buffer.as_deref(), Some(bytes.as_slice()), "frame {f}: depth bytes, NaN included");
        row(&rows, paths::DEPTH, f64_frame, "Pinhole:image_from_camera");
        row(&rows, paths::IMAGE, f64_frame, "Pinhole:image_from_camera");
        let image = row(&rows, paths::IMAGE, f64_frame, "Image:buffer");
        assert_eq!(image.buffer.as_ref().map(Vec::len), Some(40 * 30 * 3));
        assert_eq!(row(&rows, paths::PRIORS, f64_frame, "Points2D:positions").instances["Points2D:positions"], 2);
        assert_eq!(row(&rows, paths::TRAJECTORY, f64_frame, "LineStrips3D:strips").instances["LineStrips3D:strips"], 1);
        row(&rows, paths::CAMERA, f64_frame, "Transform3D:translation");
        for maps in [paths::S1, paths::SIGMA, paths::GROUND_TRUTH, paths::ABS_ERROR] {
            row(&rows, maps, f64_frame, "DepthImage:buffer");
        }
        row(&rows, paths::S2, f64_frame, "Image:buffer");
        let cloud = if f == 1 { paths::WORLD_POINTS } else { paths::CAMERA_POINTS };
        assert_eq!(row(&rows, cloud, f64_frame, "Points3D:positions").instances["Points3D:positions"], 3);
        row(&rows, paths::LOG, f64_frame, "TextLog:text");
    }
    let error = row(&rows, paths::ABS_ERROR, 0, "DepthImage:buffer").buffer.clone().unwrap();
    let error: Vec<f32> = error.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    assert!(error[7].is_nan() && error.iter().enumerate().all(|(i, e)| i == 7 || *e == 0.0), "|d - d| = 0");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file is left");
}

#[test]
fn an_unfinished_recording_leaves_no_file_and_bad_frames_are_errors() {
    let dir = ScratchDir::new("rerun-unfinished");
    let path = dir.join("never.rrd");
    let mut recording = Recording::create(&path, "uwdepth test").unwrap();
    let bad = CameraIntrinsics { fx: 0.0, ..CAMERA };
    let err = recording.log_frame(&Frame { name: "f7", camera: Some(bad), ..Frame::default() }).unwrap_err();
    assert!(err.to_string().contains("f7") && err.to_string().contains("intrinsics"), "{err}");
    let err = recording
        .log_frame(&Frame { name: "f8", priors: Some(Priors { points: &[], grid_size: (0, 15) }), ..Frame::default() })
        .unwrap_err();
    assert!(err.to_string().contains("grid"), "{err}");
    drop(recording);
    assert!(!path.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "the temporary file is removed");
    assert!(read_rows(&dir.join("missing.rrd")).unwrap_err().to_string().contains("missing.rrd"));
}
