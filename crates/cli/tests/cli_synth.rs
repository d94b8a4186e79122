//! `uwdepth synth`: a rendered sequence is read by the dataset loaders (index CSV and FLSea layout), previews
//! are written, and bad arguments get clear errors.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth};
use uwdepth_data::flsea::{Split, read_flsea};
use uwdepth_data::index::read_index_csv;
use uwdepth_data::{LoadOptions, load_sample_full};

#[test]
fn a_synthetic_sequence_is_read_by_the_index_and_flsea_loaders() {
    let root = scratch("synth-flsea");
    let location = root.join("red_sea/synth_pier/synth_pier");
    let out = uwdepth(&[
        "synth",
        "--scene",
        "pier",
        "--frames",
        "3",
        "--size",
        "320x200",
        "--seed",
        "5",
        "--priors",
        "250",
        "--prior-noise",
        "0.01",
        "--preview-every",
        "2",
        "--out",
        s(&location),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("3 frames of 320x200 (pier scene"), "{stdout}");

    let index = read_index_csv(&location.join("dataset.csv")).unwrap();
    assert_eq!(index.samples.len(), 3);
    index.check_files_exist().unwrap();
    for (i, files) in index.samples.iter().enumerate() {
        let full = load_sample_full(files, i, &LoadOptions::default()).unwrap();
        assert_eq!(full.sample.original_size, (320, 200));
        assert_eq!(full.all_priors.len(), 250, "every prior has a depth > 0");
        assert_eq!(full.sample.priors.len(), 200, "the loader's default subset");
        let depth = full.depth_m.unwrap();
        assert!(depth.as_slice().iter().any(|&d| d > 0.5), "the seafloor is in view");
    }
    let flsea = read_flsea(&root, Split::All).unwrap();
    assert_eq!(flsea.samples.len(), 3, "the folder is one FLSea location");
    assert!(flsea.samples.iter().all(|f| f.features.is_some()));
    for name in ["poses.txt", "intrinsics.json", "synth.json", "preview/frame_000000.png", "preview/frame_000002.png"] {
        assert!(location.join(name).is_file(), "{name}");
    }
    assert!(!location.join("preview/frame_000001.png").exists());
    let poses = std::fs::read_to_string(location.join("poses.txt")).unwrap();
    assert_eq!(poses.lines().filter(|l| !l.starts_with('#')).count(), 3);

    // Writing into the same folder again needs --overwrite.
    let again = uwdepth(&["synth", "--frames", "1", "--size", "64x48", "--out", s(&location)]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--overwrite"));
}

#[test]
fn bad_arguments_are_clear_errors() {
    let dir = scratch("synth-bad");
    let cases: [(&[&str], &str); 9] = [
        (&["--frames", "0"], "frame count"),
        // --threads 0 used to mean 1 silently, and 10000 threads never finished.
        (&["--threads", "0"], "whole number of threads from 1 to"),
        (&["--threads", "10000"], "whole number of threads from 1 to"),
        (&["--threads=-2"], "whole number of threads from 1 to"),
        (&["--prior-source", "sift", "--prior-noise", "0.02"], "--prior-noise applies to --prior-source random"),
        (&["--water", "muddy"], "jerlov-i, jerlov-iii"),
        (&["--size", "1x1"], "2..16384"),
        (&["--max-range", "0.01"], "max range"),
        (&["--speed=-1"], "speed"),
    ];
    for (k, (extra, message)) in cases.iter().enumerate() {
        let out_dir = dir.join(format!("case{k}"));
        let mut args = vec!["synth", "--out", s(&out_dir)];
        args.extend_from_slice(extra);
        let out = uwdepth(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{extra:?} should fail");
        assert!(stderr.contains(message), "{extra:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn sift_priors_come_from_the_reference_extractor_on_the_rendered_frames() {
    let dir = scratch("synth-sift");
    let seq = dir.join("seq");
    let out = uwdepth(&["synth", "--frames", "3", "--seed", "3", "--prior-source", "sift", "--out", s(&seq)]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("frame_000000: ") && stdout.contains("standalone keypoints: first frame"), "{stdout}");
    assert!(stdout.contains("frame_000001: ") && stdout.contains("matches are inliers"), "{stdout}");
    assert!(stdout.contains("3 prior file(s) written, 0 frame(s) skipped"), "{stdout}");
    // The index names the extracted files, and every prior carries the rendered depth at its position.
    let index = read_index_csv(&seq.join("dataset.csv")).unwrap();
    assert_eq!(index.samples.len(), 3);
    for files in &index.samples {
        let csv = files.features.as_ref().unwrap();
        let priors = uwdepth_core::io::prior_csv::read_sparse_priors(csv).unwrap().points;
        assert!(priors.len() > 200, "{}: {} priors", csv.display(), priors.len());
        let depth = uwdepth_core::io::depth::read_depth(files.depth.as_ref().unwrap()).unwrap();
        let grid = uwdepth_sparse::lookup::GroundTruthGrid::new(&depth).unwrap();
        for p in &priors {
            // The grid position is the 640x480 keypoint position halved (spec §6).
            let xy = ((p.col * 2.0) as f32, (p.row * 2.0) as f32);
            assert_eq!(grid.priors(&[xy])[0].depth_m, p.depth_m, "{}: a prior off the rendered depth", csv.display());
        }
    }
}

#[test]
fn a_closed_output_pipe_ends_the_command_quietly() {
    let dir = scratch("synth-pipe");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_uwdepth"))
        .args(["synth", "--frames", "2", "--size", "64x48", "--out", s(&dir.join("seq"))])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Close the read end before the command prints its summary (`uwdepth synth ... | true`).
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(141), "128 + SIGPIPE, as shells report it");
}
