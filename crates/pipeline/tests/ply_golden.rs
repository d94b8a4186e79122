//! The PLY writer against an independent reader: `testdata/ply/small.ply` is this test's cloud (a 16x12 depth
//! map with σ, colours and a pose), and `small_plyfile.csv` is what Python's `plyfile` reads from it
//! (`tools/golden_plyfile.py`). The test writes the cloud again, requires the same bytes, and compares every
//! point with plyfile's values. `UWDEPTH_WRITE_GOLDEN=1` rewrites small.ply (then rerun the script).
#![allow(clippy::unwrap_used)]

use uwdepth_core::geometry::Vec3;
use uwdepth_core::{Grid, RgbImage};
use uwdepth_pipeline::{CameraIntrinsics, CloudOptions, Pose, unproject};

fn golden_dir() -> std::path::PathBuf {
    uwdepth_testkit::project_root().join("testdata/ply")
}

#[test]
fn plyfile_reads_what_we_write() {
    let (w, h) = (16, 12);
    let k = CameraIntrinsics::from_hfov(32, 24, 60.0).unwrap();
    let depth: Vec<f32> = (0..w * h).map(|i| if i % 7 == 3 { 0.0 } else { 1.0 + (i % 13) as f32 * 0.37 }).collect();
    let sigma: Vec<f32> = (0..w * h).map(|i| (i % 5) as f32 * 0.05).collect();
    let image: Vec<u8> = (0..32 * 24 * 3).map(|i| (i * 37 % 256) as u8).collect();
    let (depth, sigma) = (Grid::new(w, h, depth).unwrap(), Grid::new(w, h, sigma).unwrap());
    let image = RgbImage::new(32, 24, image).unwrap();
    let pose = Pose::looking(Vec3::new(1.0, 2.0, -3.0), Vec3::new(0.2, 1.0, -0.5));
    let options = CloudOptions { max_depth_m: Some(5.0), max_sigma_m: Some(0.15), pose: Some(pose) };
    let cloud = unproject(&depth, Some(&sigma), &image, &k, &options).unwrap();
    let scratch = uwdepth_testkit::ScratchDir::new("ply-golden");
    let path = scratch.join("small.ply");
    cloud.write_ply(&path).unwrap();
    let golden = golden_dir().join("small.ply");
    if std::env::var("UWDEPTH_WRITE_GOLDEN").as_deref() == Ok("1") {
        std::fs::copy(&path, &golden).unwrap();
    }
    assert_eq!(std::fs::read(&path).unwrap(), std::fs::read(&golden).unwrap(), "the PLY bytes changed");

    let text = std::fs::read_to_string(golden_dir().join("small_plyfile.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x,y,z,red,green,blue,sigma"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), cloud.points.len());
    assert!(cloud.points.len() > 50, "{}", cloud.points.len());
    for (p, row) in cloud.points.iter().zip(&rows) {
        let ours = [
            p.xyz_m[0].into(),
            p.xyz_m[1].into(),
            p.xyz_m[2].into(),
            p.rgb[0].into(),
            p.rgb[1].into(),
            p.rgb[2].into(),
            f64::from(p.sigma_m),
        ];
        assert_eq!(&ours[..], &row[..], "plyfile read other values");
    }
}
