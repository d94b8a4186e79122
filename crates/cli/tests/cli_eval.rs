//! `uwdepth eval` end to end: frame 0 with the reference's 200 selected priors reproduces the reference's loss
//! terms of its own prediction (uw_1.safetensors `loss_*`, within 3e-7 relative); panels, plots and the JSON
//! report are written; bad frames are reported and counted while the rest is evaluated; a seed fixes the run.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;

use common::{s, scratch, uwdepth, write_reference_frame0_priors};
use serde_json::Value;
use uwdepth_core::Grid;
use uwdepth_core::io::depth::{DepthFormat, write_depth};
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_testkit::{Fixture, examples_dir, reference_path};

/// About twice the largest measured difference (1.34e-7 relative, loss_l2_log; the README quotes 1.4e-7).
const REL_TOL: f64 = 3e-7;

fn close(got: &Value, want: f64, what: &str) {
    let got = got.as_f64().unwrap();
    let rel = (got - want).abs() / want.abs();
    println!("{what}: {got} vs {want} (rel {rel:e})");
    assert!(rel <= REL_TOL, "{what}: got {got}, want {want} (rel {rel:e})");
}

fn example(rel: &str) -> String {
    examples_dir().join(rel).to_str().unwrap().to_string()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Runs `uwdepth eval` with the fixture weights on `index`, writing to `out`; returns stdout and the report.
fn run_eval(index: &Path, out: &Path, extra: &[&str]) -> (String, Value) {
    let weights = reference_path("uw_1.pth");
    let mut args = vec!["eval", "--weights", s(&weights), "--dataset", s(index), "--out", s(out)];
    args.extend(extra);
    let run = uwdepth(&args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    (String::from_utf8_lossy(&run.stdout).into_owned(), read_json(&out.join("eval.json")))
}

#[test]
fn frame0_matches_the_reference_losses_and_writes_panels_and_plots() {
    uwdepth_testkit::require_shared!("frame0_matches_the_reference_losses_and_writes_panels_and_plots");
    let dir = scratch("eval-frame0");
    let fx = Fixture::load("uw_1.safetensors");
    let csv = write_reference_frame0_priors(&dir);
    let index = dir.join("index.csv");
    let line = format!("{},{},{}\n", example("rgb/0000.tiff"), example("depth/0000_depth.tif"), s(&csv));
    std::fs::write(&index, line).unwrap();
    let out = dir.join("out");
    let (stdout, report) = run_eval(&index, &out, &["--methods", "priors,prior-only", "--prior-counts", "0,10,200"]);
    assert!(stdout.contains("| UDFNet (200 priors) | full |") && stdout.contains("| prior only"), "{stdout}");

    assert_eq!(report["schema"], "uwdepth-eval/1");
    assert_eq!(report["frames"]["evaluated"], 1);
    assert_eq!(report["config"]["weights"]["sha256"].as_str().unwrap().len(), 64);
    let udfnet = &report["methods"][0];
    assert_eq!(udfnet["name"], "udfnet_priors");
    // The same metric on the same pixels as the reference's loss terms (spec §4): L2 = RMSE over the valid
    // pixels, "L2 log" = RMSE of the logs, "L2 close" = RMSE below 5 m, L1 = mean absolute error.
    let frame = &udfnet["per_frame"][0];
    assert_eq!(frame["stem"], "0000");
    let full = &frame["test_py"][0]["metrics"];
    let below_5m = &frame["test_py"][1]["metrics"];
    close(&full["rmse_lin"], fx.tensor("loss_l2").scalar(), "loss_l2");
    close(&full["rmse_log"], fx.tensor("loss_l2_log").scalar(), "loss_l2_log");
    close(&full["mae"], fx.tensor("loss_l1").scalar(), "loss_l1");
    close(&below_5m["rmse_lin"], fx.tensor("loss_l2_close").scalar(), "loss_l2_close");
    // One frame is one test.py batch: the protocol's mean is the frame's value.
    close(&udfnet["test_py"]["ranges"][0]["mean"]["rmse_lin"], fx.tensor("loss_l2").scalar(), "batch mean");
    // Per-image protocol at the ground truth's 968x608.
    let window = &udfnet["per_image"]["windows"][0];
    assert_eq!((window["max_depth_m"].as_f64(), window["images"].as_u64()), (Some(10.0), Some(1)));
    assert!(window["mean"]["pixels"].as_u64().unwrap() > 300_000);

    let sweep = report["prior_sweep"].as_array().unwrap();
    assert_eq!(sweep.len(), 3);
    assert_eq!((sweep[0]["requested"].as_str(), sweep[0]["prior_only"].is_null()), (Some("0"), true));
    assert_eq!(sweep[1]["mean_priors_used"], 10.0);
    // 200 priors is the main run: the same numbers.
    assert_eq!(sweep[2]["model"]["test_py_full"], udfnet["test_py"]["ranges"][0]["mean"]);

    let panel = read_rgb(&out.join("panels/panel_000.png")).unwrap();
    assert!(panel.width() > 320 && panel.height() > 6 * 240, "panel {}x{}", panel.width(), panel.height());
    for plot in ["error_vs_depth", "error_vs_priors", "predicted_vs_true", "sparsification"] {
        assert!(read_rgb(&out.join(format!("plots/{plot}.png"))).is_ok(), "{plot}");
    }

    // σ of the model with priors (not of the prior-only baseline): a finite rank correlation, AUSE ≥ 0 (the
    // oracle's curve is the lowest), curves of 20 points starting at the method's error over all scored pixels.
    let sigma = report["uncertainty"].as_array().unwrap();
    assert_eq!(sigma.len(), 1);
    assert_eq!((sigma[0]["name"].as_str(), sigma[0]["frames"].as_u64()), (Some("udfnet_priors"), Some(1)));
    let rho = sigma[0]["spearman_abs_error"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&rho), "{rho}");
    assert!(sigma[0]["ause_rmse_m"].as_f64().unwrap() >= 0.0 && sigma[0]["ause_abs_rel"].as_f64().unwrap() >= 0.0);
    let by_sigma = sigma[0]["rmse_by_sigma_m"].as_array().unwrap();
    assert_eq!(by_sigma.len(), 20);
    // Nothing removed: the same pixels, summed in another order.
    let (a, b) = (by_sigma[0].as_f64().unwrap(), sigma[0]["rmse_oracle_m"][0].as_f64().unwrap());
    assert!((a - b).abs() <= 1e-12 * b, "{a} vs {b}");
    assert!(stdout.contains("| udfnet_priors | 1 |"), "{stdout}");
}

#[test]
fn bad_frames_are_reported_and_counted_and_the_seed_fixes_the_run() {
    uwdepth_testkit::require_shared!("bad_frames_are_reported_and_counted_and_the_seed_fixes_the_run");
    let dir = scratch("eval-bad");
    let zero_depth = dir.join("zero_depth.tif");
    write_depth(&zero_depth, &Grid::filled(968, 608, 0.0f32).unwrap(), DepthFormat::Tiff).unwrap();
    let empty_priors = dir.join("empty_features.csv");
    std::fs::write(&empty_priors, "row,column,depth\n").unwrap();
    let good = |n: &str| (example(&format!("rgb/{n}.tiff")), example(&format!("depth/{n}_depth.tif")));
    let features = |n: &str| example(&format!("features/{n}_features.csv"));
    let lines = [
        format!("{},{},{}", good("0000").0, good("0000").1, features("0000")),
        format!("{},,{}", good("0002").0, features("0002")),
        format!("{},{},{}", good("0003").0, s(&zero_depth), features("0003")),
        format!("{},{},{}", good("0004").0, good("0004").1, s(&empty_priors)),
        format!("{},{},{}", dir.join("missing.tiff").display(), good("0005").1, features("0005")),
    ];
    let index = dir.join("index.csv");
    std::fs::write(&index, lines.join("\n")).unwrap();
    let eval = |seed: &str, out: &str| {
        run_eval(&index, &dir.join(out), &["--methods", "prior-only", "--prior-counts", "none", "--seed", seed]).1
    };
    let a = eval("3", "a");
    assert_eq!((a["frames"]["listed"].as_u64(), a["frames"]["evaluated"].as_u64()), (Some(5), Some(1)));
    let reasons: Vec<String> = a["frames"]["skipped"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| format!("{} {}", k["stem"].as_str().unwrap(), k["reason"].as_str().unwrap()))
        .collect();
    assert_eq!(reasons.len(), 4, "{reasons:?}");
    assert!(reasons[0].starts_with("0002 ") && reasons[0].contains("no ground-truth"), "{reasons:?}");
    assert!(reasons[1].starts_with("0003 ") && reasons[1].contains("zero_depth.tif"), "{reasons:?}");
    assert!(reasons[2].starts_with("0004 ") && reasons[2].contains("empty_features.csv"), "{reasons:?}");
    assert!(reasons[3].starts_with("missing ") && reasons[3].contains("missing.tiff"), "{reasons:?}");

    // Frame 0 has 410 prior rows, so the 200-point subset depends on the seed, and only on the seed.
    let metric = |r: &Value| r["methods"][0]["test_py"]["ranges"][0]["mean"]["rmse_lin"].as_f64().unwrap();
    let again = eval("3", "b");
    let other = eval("4", "c");
    assert_eq!(metric(&a), metric(&again));
    assert_ne!(metric(&a), metric(&other));
}

#[test]
fn test_py_batching_on_the_example_frames() {
    uwdepth_testkit::require_shared!("test_py_batching_on_the_example_frames");
    // The prior-only row on the 12 example frames: with --drop-last one batch (frames 0-7) as test.py, without it
    // a second batch of frames 8-11. The batch value is the metric of the 8 frames' valid pixels pooled.
    let dir = scratch("eval-batching");
    let index = examples_dir().join("dataset.csv");
    let eval = |extra: &[&str], out: &str| {
        let mut args = vec!["--methods", "prior-only", "--prior-counts", "none", "--no-panels", "--no-plots"];
        args.extend(extra);
        run_eval(&index, &dir.join(out), &args).1
    };
    let dropped = eval(&["--drop-last"], "dropped");
    let all = eval(&[], "all");
    let t = |r: &Value| r["methods"][0]["test_py"].clone();
    assert_eq!(
        (t(&dropped)["ranges"][0]["batches"].as_u64(), t(&dropped)["frames_dropped"].as_u64()),
        (Some(1), Some(4))
    );
    assert_eq!((t(&all)["ranges"][0]["batches"].as_u64(), t(&all)["frames_dropped"].as_u64()), (Some(2), Some(0)));
    assert_eq!(t(&dropped)["ranges"][0]["per_batch"][0], t(&all)["ranges"][0]["per_batch"][0]);

    let data = uwdepth_data::index::read_index_csv(&index).unwrap();
    let options = uwdepth_data::LoadOptions::default();
    let (mut pred, mut target, mut mask) = (Vec::new(), Vec::new(), Vec::new());
    for (i, files) in data.samples.iter().take(8).enumerate() {
        let sample = uwdepth_data::load_sample(files, i, &options).unwrap();
        let truth = sample.target.unwrap();
        pred.extend_from_slice(sample.prior_maps.s1_depth_m.as_slice());
        target.extend_from_slice(truth.depth_m.as_slice());
        mask.extend_from_slice(truth.mask.as_slice());
    }
    for (r, range) in [None, Some(5.0), Some(1.0)].into_iter().enumerate() {
        let want = uwdepth_metrics::pooled::pooled_metrics(&pred, &target, &mask, range).unwrap().unwrap();
        let got = &t(&dropped)["ranges"][r]["per_batch"][0];
        assert_eq!(got["pixels"].as_u64(), Some(want.pixels as u64), "range {range:?}");
        close(&got["rmse_lin"], want.rmse_lin, "rmse_lin");
        close(&got["rmse_silog"], want.rmse_silog, "rmse_silog");
        close(&got["mare"], want.mare, "mare");
    }
}
