//! `uwdepth priors` on the example frames against the reference extractor re-run with OpenCV 5.1 on the same
//! list (`testdata/priors`, made by `tools/golden_opencv_priors.py`), and its handling of bad input.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;

use common::{s, scratch, uwdepth};
use uwdepth_core::RgbImage;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::write_rgb_png;
use uwdepth_testkit::{examples_dir, project_root};

/// Per-frame row counts may differ by this share (SIFT keypoints agree to 99.7 %, LMedS samples differently).
const COUNT_TOL: f64 = 0.02;
/// OpenCV rows we may miss (same keypoint, same depth): twice the 8 of 2749 measured; the README quotes 99.7 %.
const MAX_MISSED_ROWS: usize = 16;

#[test]
fn example_frames_give_the_reference_extractors_priors() {
    let out = scratch("priors-examples");
    let run = uwdepth(&["priors", "--dataset", s(&examples_dir().join("dataset.csv")), "--out", s(&out)]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("12 prior file(s) written, 0 frame(s) skipped, 1 fallback(s)"), "{stdout}");
    let golden_dir = project_root().join("testdata/priors");
    let summary = std::fs::read_to_string(golden_dir.join("summary.csv")).unwrap();
    let (mut total, mut same) = (0usize, 0usize);
    for line in summary.lines().skip(1) {
        let fields: Vec<&str> = line.split(',').collect();
        let stem = fields[0];
        let header = std::fs::read_to_string(out.join(format!("{stem}_features.csv"))).unwrap();
        assert!(header.starts_with("row,column,depth\n"), "the reference's CSV header");
        let ours = read_sparse_priors(&out.join(format!("{stem}_features.csv"))).unwrap().points;
        let cv = read_sparse_priors(&golden_dir.join(format!("{stem}_features.csv"))).unwrap().points;
        let expected_source = if fields[1] == "matched" { "inliers" } else { "standalone" };
        let line_out = stdout.lines().find(|l| l.starts_with(&format!("{stem}:"))).unwrap();
        assert!(line_out.contains(expected_source), "{stem}: OpenCV {}, ours {line_out}", fields[1]);
        let diff = (ours.len() as f64 - cv.len() as f64).abs() / cv.len() as f64;
        assert!(diff <= COUNT_TOL, "{stem}: {} rows, OpenCV {}", ours.len(), cv.len());
        for p in &cv {
            total += 1;
            let hit = ours
                .iter()
                .any(|q| (q.row - p.row).abs() < 0.005 && (q.col - p.col).abs() < 0.005 && q.depth_m == p.depth_m);
            same += usize::from(hit);
        }
    }
    let share = same as f64 / total as f64;
    eprintln!("{same} of {total} OpenCV rows reproduced ({:.2} %)", 100.0 * share);
    assert!(total - same <= MAX_MISSED_ROWS, "{same} of {total} ({:.2} %)", 100.0 * share);
}

/// The prior files of `dir`, by name.
fn prior_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let path = e.unwrap().path();
            (path.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&path).unwrap())
        })
        .collect();
    files.sort();
    files
}

#[test]
fn a_folder_with_a_depth_folder_and_a_single_pair_give_the_index_csvs_priors() {
    let dir = scratch("priors-inputs");
    let examples = examples_dir();
    let from_index = dir.join("index");
    let run = uwdepth(&["priors", "--dataset", s(&examples.join("dataset.csv")), "--out", s(&from_index)]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));

    // The example index lists rgb/*.tiff in name order with depth/<stem>_depth.tif: one folder, one sequence.
    let from_folder = dir.join("folder");
    let run = uwdepth(&[
        "priors",
        "--images",
        s(&examples.join("rgb")),
        "--depth-dir",
        s(&examples.join("depth")),
        "--out",
        s(&from_folder),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("12 prior file(s) written, 0 frame(s) skipped"));
    let index_files = prior_files(&from_index);
    assert_eq!(index_files.len(), 12);
    assert!(prior_files(&from_folder) == index_files, "--images --depth-dir wrote other files than --dataset");

    // A pair: only the second frame's file, matched with the first, as the sequence run wrote it.
    let from_pair = dir.join("pair");
    let run = uwdepth(&[
        "priors",
        "--pair",
        s(&examples.join("rgb/0004.tiff")),
        s(&examples.join("rgb/0005.tiff")),
        "--depth",
        s(&examples.join("depth/0005_depth.tif")),
        "--out",
        s(&from_pair),
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("0005: ") && stdout.contains("matches are inliers"), "{stdout}");
    let pair_files = prior_files(&from_pair);
    assert_eq!(pair_files.len(), 1);
    assert!(pair_files[0] == index_files[5], "the pair's 0005_features.csv differs from the sequence's");

    // --images alone says what it needs; a depth folder without a frame's depth skips that frame.
    let alone = uwdepth(&["priors", "--images", s(&examples.join("rgb")), "--out", s(&dir.join("alone"))]);
    assert!(!alone.status.success());
    assert!(String::from_utf8_lossy(&alone.stderr).contains("--depth-dir DIR"));
    let partial = dir.join("partial-depth");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::copy(examples.join("depth/0000_depth.tif"), partial.join("0000_depth.tif")).unwrap();
    let run = uwdepth(&[
        "priors",
        "--images",
        s(&examples.join("rgb")),
        "--depth-dir",
        s(&partial),
        "--out",
        s(&dir.join("partial")),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("0001: skipped: no ground-truth depth to read the priors from: no depth map 0001.tif"));
    assert!(String::from_utf8_lossy(&run.stdout).contains("1 prior file(s) written, 11 frame(s) skipped"));
}

fn write_frame(dir: &Path, name: &str, rgb: &RgbImage, depth: &Path) -> String {
    let path = dir.join(format!("imgs/{name}.png"));
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_rgb_png(&path, rgb).unwrap();
    format!("imgs/{name}.png,{},\n", depth.display())
}

#[test]
fn bad_frames_get_warnings_and_the_fallback_never_a_panic() {
    let dir = scratch("priors-bad");
    let depth = examples_dir().join("depth/0000_depth.tif");
    let real = uwdepth_core::io::rgb::read_rgb(&examples_dir().join("rgb/0000.tiff")).unwrap();
    let blank = RgbImage::new(968, 608, vec![90; 968 * 608 * 3]).unwrap();
    // 8x5 has the depth map's shape (968x608) within 0.5 %: its depth is scaled, not stretched.
    let tiny = RgbImage::new(8, 5, (0..120).map(|i| (i * 37 % 256) as u8).collect()).unwrap();
    let mut index = String::new();
    index += &write_frame(&dir, "a_real", &real, &depth);
    index += &write_frame(&dir, "b_blank", &blank, &depth);
    index += &write_frame(&dir, "c_tiny", &tiny, &depth);
    index += "imgs/d_missing.png,,\n";
    // A 1x1 ground truth used to be stretched over the 968x608 frame.
    let one_pixel = dir.join("one_pixel.npy");
    uwdepth_core::io::npy::write_npy_f32(&one_pixel, 1, 1, &[3.0]).unwrap();
    index += &write_frame(&dir, "e_one_pixel_depth", &real, &one_pixel);
    std::fs::write(dir.join("index.csv"), index).unwrap();
    let out = dir.join("priors");
    let run = uwdepth(&["priors", "--dataset", s(&dir.join("index.csv")), "--out", s(&out)]);
    let (stdout, stderr) = (String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(run.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stdout.contains("b_blank: 0 priors (standalone keypoints"), "{stdout}");
    assert!(stderr.contains("b_blank: no keypoint has a valid depth"), "{stderr}");
    assert!(
        stdout.contains("c_tiny: ")
            && stdout.contains("standalone keypoints: the previous frame is 968x608, this one 8x5"),
        "{stdout}"
    );
    assert!(stderr.contains("d_missing: skipped"), "{stderr}");
    assert!(
        stderr.contains("one_pixel.npy: the depth map is 1x1, its image") && stderr.contains("is 968x608"),
        "{stderr}"
    );
    assert!(stdout.contains("3 prior file(s) written, 2 frame(s) skipped"), "{stdout}");
    assert_eq!(read_sparse_priors(&out.join("b_blank_features.csv")).unwrap().points.len(), 0);
    // Existing files are not replaced without --overwrite.
    let again = uwdepth(&["priors", "--dataset", s(&dir.join("index.csv")), "--out", s(&out)]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--overwrite"));
}

/// Median |relative error| of prior CSV rows against a full-resolution depth map (nearest pixel).
fn median_rel_error(csv: &Path, depth_at: impl Fn(f64, f64) -> Option<f64>) -> (usize, f64) {
    let text = std::fs::read_to_string(csv).unwrap();
    assert!(text.starts_with("row,column,depth,uncertainty\n"), "the uncertainty column is written");
    let mut errors: Vec<f64> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            assert!(v[3] > 0.0 && v[3].is_finite(), "uncertainty {}", v[3]);
            depth_at(v[0], v[1]).map(|gt| (v[2] - gt).abs() / gt)
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    (errors.len(), errors[errors.len() / 2])
}

#[test]
fn stereo_priors_on_middlebury_are_metric() {
    uwdepth_testkit::require_shared!("stereo_priors_on_middlebury_are_metric");
    let dir = uwdepth_testkit::shared_dir().join("data/middlebury-motorcycle");
    let out = scratch("priors-stereo");
    let run = uwdepth(&[
        "priors",
        "--stereo",
        s(&dir.join("motorcycle_left.png")),
        s(&dir.join("motorcycle_right.png")),
        "--focal-px",
        "994.978",
        "--baseline-m",
        "0.193001",
        "--doffs-px",
        "31.086",
        "--out",
        s(&out),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let disp = uwdepth_core::io::npy::read_npz_2d(&dir.join("motorcycle_disp.npz"), None).unwrap();
    let (n, median) = median_rel_error(&out.join("motorcycle_left_features.csv"), |row, col| {
        // Prior grid (240x320) back to the 741x500 image.
        let (y, x) = ((row + 0.5) * 500.0 / 240.0 - 0.5, (col + 0.5) * 741.0 / 320.0 - 0.5);
        let d = disp.data[(y.round() as usize).min(499) * 741 + (x.round() as usize).min(740)];
        d.is_finite().then(|| 994.978 * 0.193001 / (d + 31.086))
    });
    eprintln!("stereo priors: {n} with GT, median |relative error| {:.2} %", 100.0 * median);
    // The README quotes 0.2 % (measured 0.21 % over 350 points); about twice that is the bound.
    assert!(n > 250 && median <= 0.0042, "{n} points, median {median}");
}

#[test]
fn a_pair_given_twice_or_swapped_writes_no_priors_and_fails() {
    uwdepth_testkit::require_shared!("a_pair_given_twice_or_swapped_writes_no_priors_and_fails");
    let dir = uwdepth_testkit::shared_dir().join("data/middlebury-motorcycle");
    let (left, right) = (dir.join("motorcycle_left.png"), dir.join("motorcycle_right.png"));
    let out = scratch("priors-stereo-bad");
    let stereo = |a: &Path, b: &Path, doffs: &str| {
        uwdepth(&[
            "priors",
            "--stereo",
            s(a),
            s(b),
            "--focal-px",
            "994.978",
            "--baseline-m",
            "0.193001",
            "--doffs-px",
            doffs,
            "--out",
            s(&out),
            "--overwrite",
        ])
    };
    // The same image twice wrote 994 priors, all at f·B/doffs; the swapped pair wrote wrong depths.
    for ((a, b), message) in [((&left, &left), "the same image twice?"), ((&right, &left), "swapped?")] {
        let run = stereo(a, b, "31.086");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{stderr}");
        assert!(stderr.contains(message) && stderr.contains("no prior file was written"), "{stderr}");
        assert!(
            !out.join("motorcycle_left_features.csv").exists() && !out.join("motorcycle_right_features.csv").exists()
        );
    }
    let nan = stereo(&left, &right, "nan");
    assert!(!nan.status.success() && String::from_utf8_lossy(&nan.stderr).contains("--doffs-px NaN"));
    // A negative offset is a number, not an option (it used to need `--doffs-px=-31`).
    let negative = stereo(&left, &right, "-31");
    assert!(negative.status.success(), "{}", String::from_utf8_lossy(&negative.stderr));
    // Folders of pairs: a left image without its right one is skipped with a warning; it used to end the run.
    let (l_dir, r_dir) = (out.join("left"), out.join("right"));
    std::fs::create_dir_all(&l_dir).unwrap();
    std::fs::create_dir_all(&r_dir).unwrap();
    for name in ["a.png", "b.png"] {
        std::fs::copy(&left, l_dir.join(name)).unwrap();
    }
    std::fs::copy(&right, r_dir.join("a.png")).unwrap();
    let folders = stereo(&l_dir, &r_dir, "31.086");
    let (stdout, stderr) = (String::from_utf8_lossy(&folders.stdout), String::from_utf8_lossy(&folders.stderr));
    assert!(folders.status.success(), "{stderr}");
    assert!(stderr.contains("b.png: skipped") && stderr.contains("right image"), "{stderr}");
    assert!(stdout.contains("1 of 2 pair(s) written"), "{stdout}");
    assert!(out.join("a_features.csv").is_file() && !out.join("b_features.csv").exists());
}

#[test]
fn inputs_that_would_write_the_same_prior_file_are_refused_up_front() {
    let dir = scratch("priors-clash");
    let ex = examples_dir();
    // Two sequences whose first frames share the stem 0000, into one --out folder.
    for seq in ["seq_a", "seq_b"] {
        std::fs::create_dir_all(dir.join(seq).join("imgs")).unwrap();
        std::fs::copy(ex.join("rgb/0000.tiff"), dir.join(seq).join("imgs/0000.tiff")).unwrap();
    }
    let depth = s(&ex.join("depth/0000_depth.tif")).to_string();
    let index = format!("seq_a/imgs/0000.tiff,{depth},\nseq_b/imgs/0000.tiff,{depth},\n");
    std::fs::write(dir.join("index.csv"), index).unwrap();
    let out = dir.join("out");
    let run = uwdepth(&["priors", "--dataset", s(&dir.join("index.csv")), "--out", s(&out)]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "{stderr}");
    assert!(stderr.contains("1 output name(s) shared") && stderr.contains("seq_b/imgs/0000.tiff"), "{stderr}");
    assert!(!out.exists(), "nothing is written before the clash is reported");
    // Without --out each sequence's priors go to `features/` beside its own `imgs/`: no clash.
    let beside = uwdepth(&["priors", "--dataset", s(&dir.join("index.csv"))]);
    assert!(beside.status.success(), "{}", String::from_utf8_lossy(&beside.stderr));
    assert!(
        dir.join("seq_a/features/0000_features.csv").is_file()
            && dir.join("seq_b/features/0000_features.csv").is_file()
    );
    // The same clash within one folder: 0000.png beside 0000.tiff.
    let png = uwdepth_core::io::rgb::read_rgb(&dir.join("seq_a/imgs/0000.tiff")).unwrap();
    write_rgb_png(&dir.join("seq_a/imgs/0000.png"), &png).unwrap();
    let run = uwdepth(&["prior-maps", "--dataset", s(&dir.join("index.csv")), "--out", s(&out)]);
    assert!(String::from_utf8_lossy(&run.stderr).contains("output name(s) shared"));
    let run =
        uwdepth(&["infer", "--images", s(&dir.join("seq_a/imgs")), "--no-priors", "--out", s(&out), "--weights", "-"]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && stderr.contains("0000: ") && stderr.contains("0000.png and"), "{stderr}");
}

#[test]
fn triangulated_priors_on_a_synthetic_sequence_are_metric() {
    let dir = scratch("priors-triangulate");
    let seq = dir.join("seq");
    let synth = uwdepth(&["synth", "--frames", "12", "--priors", "0", "--seed", "2", "--out", s(&seq)]);
    assert!(synth.status.success(), "{}", String::from_utf8_lossy(&synth.stderr));
    let out = dir.join("tri");
    // No --epipolar: RANSAC is the default with --poses.
    let images = seq.join("imgs");
    let triangulate = |poses: &Path, intrinsics: &Path, gap: &str, out: &Path| {
        let args = ["--images", s(&images), "--poses", s(poses), "--intrinsics", s(intrinsics), "--gap", gap];
        uwdepth(&[&["priors"][..], &args, &["--out", s(out)]].concat())
    };
    let (poses, intrinsics) = (seq.join("poses.txt"), seq.join("intrinsics.json"));
    let run = triangulate(&poses, &intrinsics, "10", &out);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("2 prior file(s)"));
    for frame in [10, 11] {
        let depth =
            uwdepth_core::io::depth::read_depth(&seq.join(format!("depth/frame_{frame:06}_SeaErra_abs_depth.tif")))
                .unwrap();
        let (n, median) = median_rel_error(&out.join(format!("frame_{frame:06}_features.csv")), |row, col| {
            let (y, x) = ((row + 0.5) * 608.0 / 240.0 - 0.5, (col + 0.5) * 968.0 / 320.0 - 0.5);
            let d = f64::from(depth.as_slice()[(y.round() as usize).min(607) * 968 + (x.round() as usize).min(967)]);
            (d > 0.0).then_some(d)
        });
        eprintln!("frame {frame}: {n} triangulated priors with GT, median |relative error| {:.2} %", 100.0 * median);
        assert!(n > 40 && median < 0.02, "frame {frame}: {n} points, median {median}");
    }
    // A pose file that does not fit the images is a clear error.
    std::fs::write(dir.join("short.txt"), "0 0 0 0 0 0 0 1\n").unwrap();
    let bad = triangulate(&dir.join("short.txt"), &intrinsics, "1", &dir.join("bad"));
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("has 1 poses but"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
    // Intrinsics with fx = 0 wrote rows of NaN depth and counted them.
    let k = std::fs::read_to_string(seq.join("intrinsics.json")).unwrap();
    let fx = k.split("\"fx\":").nth(1).unwrap().split(',').next().unwrap().to_string();
    std::fs::write(dir.join("k0.json"), k.replacen(&format!("\"fx\":{fx}"), "\"fx\": 0", 1)).unwrap();
    let bad = triangulate(&poses, &dir.join("k0.json"), "1", &dir.join("bad"));
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.contains("k0.json: fx 0 must be a focal length"), "{stderr}");
    // Fewer frames than --gap: no prior file, and the run says so with exit 1.
    let few = triangulate(&poses, &intrinsics, "12", &dir.join("few"));
    assert!(!few.status.success() && String::from_utf8_lossy(&few.stderr).contains("no prior file was written"));
}

/// The x86-64-v3 build (`.cargo/config.toml`, chosen for the detector's speed) on a CPU without AVX: run under
/// user-mode QEMU emulating a Westmere (2010), it must stop with the error naming the missing features, not die
/// of an illegal instruction. `.ci/run` installs qemu-user; without it the check is reported as not run.
#[cfg(all(target_arch = "x86_64", target_os = "linux", target_feature = "avx2"))]
#[test]
fn a_cpu_without_avx2_gets_a_clear_error_not_an_illegal_instruction() {
    let Ok(run) = std::process::Command::new("qemu-x86_64")
        .args(["-cpu", "Westmere", env!("CARGO_BIN_EXE_uwdepth"), "--version"])
        .output()
    else {
        // `.ci/run` installs it, so in CI a missing QEMU is a failure, not a silent pass.
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but qemu-x86_64 is missing (apt-get install qemu-user)"
        );
        eprintln!("qemu-x86_64 not installed: the CPU check was not run (apt-get install qemu-user)");
        return;
    };
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("built for x86-64-v3 CPUs")
            && stderr.contains("lacks avx, avx2, fma, bmi1, bmi2, f16c, lzcnt, movbe."),
        "{stderr}"
    );
    assert!(stderr.contains("RUSTFLAGS=\"-C target-cpu=x86-64\""), "{stderr}");
    // The same binary on an emulated Haswell (2013) runs.
    let haswell = std::process::Command::new("qemu-x86_64")
        .args(["-cpu", "Haswell", env!("CARGO_BIN_EXE_uwdepth"), "--version"])
        .output()
        .unwrap();
    assert!(haswell.status.success(), "{}", String::from_utf8_lossy(&haswell.stderr));
}
