//! `uwdepth infer` end to end: frame 0 with the reference's 200 selected priors reproduces the authors'
//! prediction; a folder run writes every output; missing priors are an error unless --no-priors.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth, uwdepth_with_env, write_reference_frame0_priors};

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_testkit::{Fixture, examples_dir, reference_path};

#[test]
fn frame0_with_the_reference_priors_matches_the_reference_prediction() {
    uwdepth_testkit::require_shared!("frame0_with_the_reference_priors_matches_the_reference_prediction");
    let dir = scratch("frame0");
    let fx = Fixture::load("uw_1.safetensors");
    let csv = write_reference_frame0_priors(&dir);
    let weights = reference_path("uw_1.pth");
    let image = examples_dir().join("rgb/0000.tiff");
    let out = dir.join("out");
    let run = uwdepth(&[
        "infer",
        "--weights",
        s(&weights),
        "--image",
        s(&image),
        "--priors",
        s(&csv),
        "--out",
        s(&out),
        "--side-by-side",
        "--full-res",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let depth = read_depth(&out.join("0000_depth.tif")).unwrap();
    assert_eq!((depth.width(), depth.height()), (320, 240));
    let want = fx.tensor("prediction").f32();
    let max = uwdepth_testkit::max_abs_diff(depth.as_slice(), &want);
    assert!(max <= 1e-5, "prediction differs by {max:e}");
    let side = read_rgb(&out.join("0000_rgb_heatmap.png")).unwrap();
    assert_eq!((side.width(), side.height()), (1286, 484));
    let full = read_depth(&out.join("0000_depth_full.tif")).unwrap();
    assert_eq!((full.width(), full.height()), (968, 608));
    assert!(out.join("0000_heatmap.png").is_file());
}

#[test]
fn folder_input_formats_and_missing_priors() {
    uwdepth_testkit::require_shared!("folder_input_formats_and_missing_priors");
    let dir = scratch("folder");
    let imgs = dir.join("imgs");
    std::fs::create_dir_all(&imgs).unwrap();
    for stem in ["0003", "0008"] {
        std::fs::copy(examples_dir().join(format!("rgb/{stem}.tiff")), imgs.join(format!("{stem}.tiff"))).unwrap();
    }
    let weights = reference_path("uw_1.pth");
    let feats = examples_dir().join("features");
    let out = dir.join("out");
    let run = uwdepth(&[
        "infer",
        "--weights",
        s(&weights),
        "--images",
        s(&imgs),
        "--priors-dir",
        s(&feats),
        "--out",
        s(&out),
        "--format",
        "png16",
        "--batch-size",
        "2",
        "--threads",
        "1",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("2 image(s) written"));
    assert!(out.join("0003_depth.png").is_file() && out.join("0008_depth.png").is_file());

    // Without a prior folder the CSVs are not found: an error naming the images, unless --no-priors.
    let run = uwdepth(&["infer", "--weights", s(&weights), "--images", s(&imgs), "--out", s(&out)]);
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("no prior file"));
    let run = uwdepth(&["infer", "--weights", s(&weights), "--images", s(&imgs), "--out", s(&out), "--no-priors"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

#[test]
fn a_file_that_is_not_a_checkpoint_is_a_clear_error() {
    let dir = scratch("badweights");
    let bogus = dir.join("model.pth");
    std::fs::write(&bogus, b"not a checkpoint").unwrap();
    let image = examples_dir().join("rgb/0000.tiff");
    let run = uwdepth(&["infer", "--weights", s(&bogus), "--image", s(&image), "--no-priors", "--out", s(&dir)]);
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("model.pth") && stderr.contains("cannot read weights"), "{stderr}");
}

/// Sets every value of tensor `key` of a safetensors file to NaN (the header is JSON with byte offsets).
fn poison_safetensors(path: &std::path::Path, key: &str) {
    let mut bytes = std::fs::read(path).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + header_len]).unwrap();
    let offsets = &header[key]["data_offsets"];
    let (start, end) = (offsets[0].as_u64().unwrap() as usize, offsets[1].as_u64().unwrap() as usize);
    let data = 8 + header_len;
    for value in bytes[data + start..data + end].chunks_exact_mut(4) {
        value.copy_from_slice(&f32::NAN.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn nan_weights_are_an_error_naming_the_tensor_not_a_zero_depth_map() {
    uwdepth_testkit::require_shared!("nan_weights_are_an_error_naming_the_tensor_not_a_zero_depth_map");
    let dir = scratch("nan-weights");
    let converted = dir.join("udfnet.safetensors");
    let run = uwdepth(&["convert", "--weights", s(&reference_path("uw_1.pth")), "--out", s(&converted)]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    poison_safetensors(&converted, "decoder.up5.convB.bias");
    let image = examples_dir().join("rgb/0008.tiff");
    let priors = examples_dir().join("features/0008_features.csv");
    let out = dir.join("out");
    let run =
        uwdepth(&["infer", "--weights", s(&converted), "--image", s(&image), "--priors", s(&priors), "--out", s(&out)]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "{stderr}");
    assert!(stderr.contains("udfnet.safetensors") && stderr.contains("decoder.up5.convB.bias has"), "{stderr}");
    assert!(stderr.contains("non-finite value(s)"), "{stderr}");
    assert!(!out.join("0008_depth.tif").exists());
}

#[test]
fn converted_checkpoint_gives_the_same_depth() {
    uwdepth_testkit::require_shared!("converted_checkpoint_gives_the_same_depth");
    let dir = scratch("convert");
    let weights = reference_path("uw_1.pth");
    let converted = dir.join("ckpt/udfnet.safetensors");
    let run = uwdepth(&["convert", "--weights", s(&weights), "--out", s(&converted)]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(dir.join("ckpt/udfnet.json").is_file());
    let image = examples_dir().join("rgb/0008.tiff");
    let priors = examples_dir().join("features/0008_features.csv");
    let mut depths = Vec::new();
    for (w, name) in [(&weights, "a"), (&converted, "b")] {
        let out = dir.join(name);
        let run =
            uwdepth(&["infer", "--weights", s(w), "--image", s(&image), "--priors", s(&priors), "--out", s(&out)]);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        depths.push(read_depth(&out.join("0008_depth.tif")).unwrap());
    }
    let max = uwdepth_testkit::max_abs_diff(depths[0].as_slice(), depths[1].as_slice());
    assert!(max <= 1e-6, "{max:e}");
}

#[test]
fn uncertainty_and_point_cloud_outputs_agree_with_the_library() {
    uwdepth_testkit::require_shared!("uncertainty_and_point_cloud_outputs_agree_with_the_library");
    use uwdepth_pipeline::{CameraIntrinsics, DepthEstimator, EstimatorOptions, Priors, default_device};
    let dir = scratch("sigma-cloud");
    let weights = reference_path("uw_1.pth");
    let image = examples_dir().join("rgb/0000.tiff");
    let priors = examples_dir().join("features/0000_features.csv");
    let k = CameraIntrinsics::flsea_like();
    let k_path = dir.join("camera.json");
    k.write_json(&k_path).unwrap();
    let run_infer = |out: &std::path::Path, extra: &[&str]| {
        let mut cmd = vec!["infer", "--weights", s(&weights), "--image", s(&image), "--priors", s(&priors)];
        cmd.extend(["--out", s(out)]);
        cmd.extend(extra);
        let run = uwdepth(&cmd);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    };
    let (plain, with) = (dir.join("plain"), dir.join("with"));
    run_infer(&plain, &[]);
    // A limit at the median depth (the random-weight fixture's depth is nearly constant, about 0.4 m).
    let mut sorted = read_depth(&plain.join("0000_depth.tif")).unwrap().as_slice().to_vec();
    sorted.sort_by(f32::total_cmp);
    let limit_m = sorted[sorted.len() / 2];
    let limit = limit_m.to_string();
    run_infer(&with, &["--uncertainty", "--point-cloud", "--intrinsics", s(&k_path), "--max-depth", &limit]);

    // The depth is the same with or without the extra outputs, and the same as the library's.
    let depth = read_depth(&with.join("0000_depth.tif")).unwrap();
    assert_eq!(depth.as_slice(), read_depth(&plain.join("0000_depth.tif")).unwrap().as_slice());
    assert!(!plain.join("0000_sigma.tif").exists() && !plain.join("0000.ply").exists());
    let (estimator, _) = DepthEstimator::load(&weights, &default_device(), EstimatorOptions::default()).unwrap();
    let rgb = read_rgb(&image).unwrap();
    let points = uwdepth_core::io::prior_csv::read_sparse_priors(&priors).unwrap().points;
    let estimate = estimator.estimate(&rgb, &Priors::Grid(points), Some(&k)).unwrap();
    assert_eq!(depth.as_slice(), estimate.depth_m.as_slice());
    let sigma = read_depth(&with.join("0000_sigma.tif")).unwrap();
    assert_eq!(sigma.as_slice(), estimate.sigma_m.as_ref().unwrap().as_slice());
    assert!(with.join("0000_sigma_heatmap.png").is_file());

    // The cloud: one point per pixel up to the limit, with the header's layout.
    let bytes = std::fs::read(with.join("0000.ply")).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = String::from_utf8_lossy(&bytes[..end]).into_owned();
    let kept = depth.as_slice().iter().filter(|&&d| d > 0.0 && d <= limit_m).count();
    assert!(kept > 0 && kept < depth.as_slice().len(), "the limit keeps some pixels: {kept}");
    assert!(
        header.contains(&format!("element vertex {kept}\n")) && header.contains("property float sigma"),
        "{header}"
    );
    assert_eq!(bytes.len() - end, kept * 19);
    // The first kept pixel, unprojected by hand through the intrinsics resized to the 320x240 grid.
    let first = depth.as_slice().iter().position(|&d| d > 0.0 && d <= limit_m).unwrap();
    let (row, col) = (first / 320, first % 320);
    let small = k.resized(320, 240);
    let z = f64::from(depth.as_slice()[first]);
    let want = [(col as f64 - small.cx) / small.fx * z, (row as f64 - small.cy) / small.fy * z, z];
    let body = &bytes[end..];
    for (i, w) in want.iter().enumerate() {
        let got = f32::from_le_bytes(body[4 * i..4 * i + 4].try_into().unwrap());
        assert!((f64::from(got) - w).abs() <= 1e-6, "coordinate {i}: {got} vs {w}");
    }

    // --point-cloud without intrinsics, or limits without --point-cloud, are errors.
    let run =
        uwdepth(&["infer", "--weights", s(&weights), "--image", s(&image), "--priors", s(&priors), "--point-cloud"]);
    assert!(!run.status.success() && String::from_utf8_lossy(&run.stderr).contains("--intrinsics"));
    let run =
        uwdepth(&["infer", "--weights", s(&weights), "--image", s(&image), "--priors", s(&priors), "--max-depth", "2"]);
    assert!(!run.status.success() && String::from_utf8_lossy(&run.stderr).contains("--point-cloud"));
}

#[test]
fn a_distorted_camera_is_undistorted_first_as_the_library_does() {
    uwdepth_testkit::require_shared!("a_distorted_camera_is_undistorted_first_as_the_library_does");
    use uwdepth_pipeline::{
        CameraIntrinsics, DepthEstimator, EstimatorOptions, Priors, default_device, undistort_frame,
    };
    let dir = scratch("distorted");
    let weights = reference_path("uw_1.pth");
    let image = examples_dir().join("rgb/0005.tiff");
    let priors = examples_dir().join("features/0005_features.csv");
    // The OpenCV golden camera (plumb_bob, testdata/undistort).
    let yaml = uwdepth_testkit::project_root().join("testdata/undistort/camera_info.yaml");
    let (out, plain) = (dir.join("out"), dir.join("plain"));
    let base = ["infer", "--weights", s(&weights), "--image", s(&image), "--priors", s(&priors)];
    let run = uwdepth(&[&base[..], &["--intrinsics", s(&yaml), "--point-cloud", "--out", s(&out)]].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let run = uwdepth(&[&base[..], &["--out", s(&plain)]].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));

    let (k, d) = CameraIntrinsics::read_calibration(&yaml).unwrap();
    let (estimator, _) = DepthEstimator::load(&weights, &default_device(), EstimatorOptions::default()).unwrap();
    let points = uwdepth_core::io::prior_csv::read_sparse_priors(&priors).unwrap().points;
    let rgb = read_rgb(&image).unwrap();
    let (undistorted, moved) = undistort_frame(&rgb, &Priors::Grid(points), &k, &d.unwrap(), (320, 240)).unwrap();
    let want = estimator.estimate(&undistorted, &moved, Some(&k)).unwrap();
    let got = read_depth(&out.join("0005_depth.tif")).unwrap();
    assert_eq!(got.as_slice(), want.depth_m.as_slice());
    assert_ne!(
        got.as_slice(),
        read_depth(&plain.join("0005_depth.tif")).unwrap().as_slice(),
        "undistortion changes the input"
    );
    assert!(out.join("0005.ply").is_file());
}

/// Without `--weights`: `$UWDEPTH_MODEL` is used (and must exist), else the default model's places are searched,
/// and when none has it the error lists them.
#[test]
fn without_weights_the_default_model_is_looked_up_and_a_missing_variable_is_a_clear_error() {
    let dir = scratch("default-model");
    let image = examples_dir().join("rgb/0000.tiff");
    let args = |out: &std::path::Path| -> Vec<String> {
        ["infer", "--image", s(&image), "--no-priors", "--out", s(out)].iter().map(|a| a.to_string()).collect()
    };
    let run_with = |out: &std::path::Path, env: &[(&str, &str)]| {
        let owned = args(out);
        let argv: Vec<&str> = owned.iter().map(String::as_str).collect();
        uwdepth_with_env(&argv, env)
    };
    let missing = dir.join("gone.safetensors");
    let run = run_with(&dir.join("a"), &[("UWDEPTH_MODEL", s(&missing))]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success() && stderr.contains("UWDEPTH_MODEL") && stderr.contains("gone.safetensors"),
        "{stderr}"
    );

    // No variable and an empty data folder: the source tree's committed model, named on stderr (a search that
    // finds nothing lists the places: uwdepth_pipeline's unit tests).
    let home = dir.join("home");
    let env = [("UWDEPTH_MODEL", ""), ("HOME", s(&home)), ("XDG_DATA_HOME", "")];
    let run = run_with(&dir.join("b"), &env);
    let stderr = String::from_utf8_lossy(&run.stderr);
    let committed = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/uwdepth-default.safetensors");
    assert!(committed.is_file(), "{} is missing", committed.display());
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("models/uwdepth-default.safetensors (the default model"), "{stderr}");
    assert!(dir.join("b/0000_depth.tif").is_file());

    if !uwdepth_testkit::shared_available("without_weights_the_default_model_is_looked_up (UWDEPTH_MODEL part)") {
        return;
    }
    let weights = reference_path("uw_1.pth");
    let run = run_with(&dir.join("c"), &[("UWDEPTH_MODEL", s(&weights))]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let run =
        uwdepth(&["infer", "--weights", s(&weights), "--image", s(&image), "--no-priors", "--out", s(&dir.join("d"))]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let (c, d) =
        (read_depth(&dir.join("c/0000_depth.tif")).unwrap(), read_depth(&dir.join("d/0000_depth.tif")).unwrap());
    assert_eq!(c.as_slice(), d.as_slice());
}

#[test]
fn fused_depth_is_the_library_fusion_and_takes_each_prior_on_its_own_pixel() {
    use uwdepth_pipeline::{DepthEstimator, EstimatorOptions, Priors, default_device};
    // The committed model: in the repository, so this needs nothing from ../shared.
    let weights = uwdepth_testkit::project_root().join("models/uwdepth-default.safetensors");
    let dir = scratch("fuse-priors");
    let image = examples_dir().join("rgb/0000.tiff");
    let priors = examples_dir().join("features/0000_features.csv");
    let run_infer = |out: &std::path::Path, extra: &[&str]| {
        let mut cmd = vec!["infer", "--weights", s(&weights), "--image", s(&image), "--priors", s(&priors)];
        cmd.extend(["--uncertainty", "--out", s(out)]);
        cmd.extend(extra);
        let run = uwdepth(&cmd);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    };
    let (plain, fused) = (dir.join("plain"), dir.join("fused"));
    run_infer(&plain, &[]);
    run_infer(&fused, &["--fuse-priors"]);
    let (plain_m, fused_m) =
        (read_depth(&plain.join("0000_depth.tif")).unwrap(), read_depth(&fused.join("0000_depth.tif")).unwrap());
    let fused_sigma = read_depth(&fused.join("0000_sigma.tif")).unwrap();

    // The library with the same option gives the same depth and σ.
    let options = EstimatorOptions { fuse_priors: true, ..EstimatorOptions::default() };
    let (estimator, _) = DepthEstimator::load(&weights, &default_device(), options).unwrap();
    let points = uwdepth_core::io::prior_csv::read_sparse_priors(&priors).unwrap().points;
    let input = estimator.prepare(&read_rgb(&image).unwrap(), &Priors::Grid(points), 0).unwrap();
    let estimate = estimator.estimate_inputs(&[input.as_input()]).unwrap().remove(0);
    assert_eq!(fused_m.as_slice(), estimate.depth_m.as_slice());
    assert_eq!(fused_sigma.as_slice(), estimate.sigma_m.as_ref().unwrap().as_slice());

    // On each prior's own pixel (S2 = 1) the fused depth is S1 there and σ is 0; the plain depth is not.
    let (s1, s2) = (&input.prior_maps.s1_depth_m, &input.prior_maps.s2_proximity);
    let on_prior: Vec<usize> = (0..s2.as_slice().len()).filter(|&i| s2.as_slice()[i] == 1.0).collect();
    assert!(on_prior.len() >= 150, "{} prior pixels", on_prior.len());
    for &i in &on_prior {
        assert_eq!(fused_m.as_slice()[i], s1.as_slice()[i], "pixel {i}");
        assert_eq!(fused_sigma.as_slice()[i], 0.0, "pixel {i}");
    }
    let moved = on_prior.iter().filter(|&&i| (plain_m.as_slice()[i] - s1.as_slice()[i]).abs() > 0.01).count();
    assert!(moved > on_prior.len() / 2, "the plain depth misses most priors by > 1 cm: {moved}");
}
