//! Fuzzing the readers of user files (prior CSV, RGB TIFF/PNG/JPEG, depth TIFF/PNG/npy): mutated valid files and
//! random bytes give `Ok` or a typed error, never a panic, a hang or an unbounded allocation (uwdepth_testkit::fuzz).
#![allow(clippy::unwrap_used)]

use uwdepth_core::io::TiffCompression;
use uwdepth_core::io::depth::{DepthFormat, read_depth, write_depth};
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::{read_rgb, write_rgb_png, write_rgb_tiff};
use uwdepth_core::{DepthMap, RgbImage};
use uwdepth_testkit::fuzz::fuzz_file_parser;
use uwdepth_testkit::{ScratchDir, examples_dir, project_root};

/// Inputs per parser (the README's reliability table quotes these counts).
const CSV_INPUTS: usize = 20_000;
const IMAGE_INPUTS: usize = 6000;
const DEPTH_INPUTS: usize = 6000;

fn small_rgb() -> RgbImage {
    RgbImage::new(24, 16, (0..24 * 16 * 3).map(|i| (i * 37 % 251) as u8).collect()).unwrap()
}

fn small_depth() -> DepthMap {
    DepthMap::new(12, 8, (0..96).map(|i| 0.5 + i as f32 * 0.1).collect()).unwrap()
}

#[test]
fn prior_csvs() {
    let seeds: Vec<Vec<u8>> = ["0000", "0008", "0010"]
        .iter()
        .map(|f| std::fs::read(examples_dir().join(format!("features/{f}_features.csv"))).unwrap())
        .chain([b"depth,row,column,uncertainty\r\n2,10.5,20.25,0.1\r\n".to_vec()])
        .collect();
    let report = fuzz_file_parser("prior-csv", &seeds, "csv", CSV_INPUTS, 1, read_sparse_priors);
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
}

#[test]
fn rgb_images() {
    let dir = ScratchDir::new("fuzz-rgb-seeds");
    let (png, tiff) = (dir.join("a.png"), dir.join("a.tiff"));
    write_rgb_png(&png, &small_rgb()).unwrap();
    write_rgb_tiff(&tiff, &small_rgb(), TiffCompression::Lzw).unwrap();
    let jpeg = project_root().join("testdata/opencv/small_0000.jpg");
    for (name, path, ext) in [("rgb-png", &png, "png"), ("rgb-tiff", &tiff, "tiff"), ("rgb-jpeg", &jpeg, "jpg")] {
        let seeds = vec![std::fs::read(path).unwrap()];
        let report = fuzz_file_parser(name, &seeds, ext, IMAGE_INPUTS / 3, 2, read_rgb);
        assert!(report.accepted > 0 && report.refused > 0, "{name}: {report:?}");
    }
}

#[test]
fn depth_maps() {
    let dir = ScratchDir::new("fuzz-depth-seeds");
    for (name, format, ext) in [
        ("depth-tiff", DepthFormat::Tiff, "tif"),
        ("depth-png16", DepthFormat::Png16, "png"),
        ("depth-npy", DepthFormat::Npy, "npy"),
    ] {
        let path = dir.join(format!("d.{ext}"));
        write_depth(&path, &small_depth(), format).unwrap();
        let seeds = vec![std::fs::read(&path).unwrap()];
        let report = fuzz_file_parser(name, &seeds, ext, DEPTH_INPUTS / 3, 3, read_depth);
        assert!(report.accepted > 0 && report.refused > 0, "{name}: {report:?}");
    }
}

#[test]
fn map_point_files() {
    use uwdepth_core::io::map_points::read_map_points;
    use uwdepth_core::io::ply::{CloudPoint, write_ply};
    let csv_seeds = vec![
        b"x,y,z,uncertainty\n1.5,-2,3,0.1\n4,5,6.25,0.2\n".to_vec(),
        b"# map\r\n0.1,0.2,0.3\r\n-7e3,1e-3,2\r\n".to_vec(),
    ];
    let report = fuzz_file_parser("map-points-csv", &csv_seeds, "csv", CSV_INPUTS, 8, read_map_points);
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
    let dir = ScratchDir::new("fuzz-ply-seeds");
    let ply = dir.join("m.ply");
    let cloud: Vec<CloudPoint> =
        (0..20).map(|i| CloudPoint { xyz_m: [i as f32, -0.5, 2.0], rgb: [1, 2, 3], sigma_m: 0.1 }).collect();
    write_ply(&ply, &cloud, true, "map").unwrap();
    let ascii = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
                  end_header\n1 2 3\n4 5 6\n"
        .to_vec();
    let report = fuzz_file_parser(
        "map-points-ply",
        &[std::fs::read(&ply).unwrap(), ascii],
        "ply",
        IMAGE_INPUTS,
        9,
        read_map_points,
    );
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
}
