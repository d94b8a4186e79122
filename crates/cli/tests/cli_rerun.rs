//! `--rerun FILE.rrd`. Built with the `rerun` feature: `synth --rerun` gives what the Rerun Python SDK read from
//! the same command's recording when the golden was made (`testdata/rerun/synth_read_by_python.json`, from
//! `tools/golden_rerun.py`, which checked it against the sequence's own files), read here with the Rust SDK's
//! decoder; `infer`, `eval` and `bag` record every frame they make. Without the feature, `--rerun` is a clear
//! error that says how to build it.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth};

#[cfg(not(feature = "rerun"))]
#[test]
fn without_the_feature_rerun_is_an_error_saying_how_to_build_it() {
    let dir = scratch("rerun-off");
    let run = uwdepth(&["synth", "--frames", "2", "--out", s(&dir.join("seq")), "--rerun", s(&dir.join("x.rrd"))]);
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("--features rerun") && stderr.contains("x.rrd"), "{stderr}");
    assert!(!dir.join("seq").exists(), "nothing is written before the error");
}

#[cfg(feature = "rerun")]
mod with_rerun {
    use std::collections::BTreeSet;
    use std::path::Path;

    use uwdepth_rerun::paths;
    use uwdepth_rerun::read::{LoggedRow, read_rows};

    use super::*;

    /// The golden's command (tools/golden_rerun.py `SYNTH_ARGS`).
    const SYNTH_ARGS: [&str; 11] =
        ["synth", "--frames", "3", "--size", "320x240", "--priors", "40", "--seed", "5", "--threads", "1"];

    fn rows_at<'a>(rows: &'a [LoggedRow], entity: &str, component: &str) -> Vec<&'a LoggedRow> {
        let entity = format!("/{entity}");
        rows.iter().filter(|r| r.entity == entity && r.instances.contains_key(component)).collect()
    }

    fn floats(bytes: &[u8]) -> Vec<f32> {
        bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
    }

    #[test]
    fn synth_recording_holds_what_the_python_sdk_read() {
        let dir = scratch("rerun-synth");
        let (seq, rrd) = (dir.join("seq"), dir.join("seq.rrd"));
        let mut args: Vec<&str> = SYNTH_ARGS.to_vec();
        args.extend(["--out", s(&seq), "--rerun", s(&rrd)]);
        let run = uwdepth(&args);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        assert!(String::from_utf8_lossy(&run.stdout).contains("(3 frames)"));
        let golden = uwdepth_testkit::project_root().join("testdata/rerun/synth_read_by_python.json");
        let python: serde_json::Value = serde_json::from_slice(&std::fs::read(golden).unwrap()).unwrap();
        let rows = read_rows(&rrd).unwrap();
        let temporal: BTreeSet<&str> = rows.iter().filter(|r| r.frame.is_some()).map(|r| r.entity.as_str()).collect();
        let python_entities: BTreeSet<&str> =
            python["entities"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        assert_eq!(temporal, python_entities);
        let depth = rows_at(&rows, paths::DEPTH, "DepthImage:buffer");
        let priors = rows_at(&rows, paths::PRIORS, "Points2D:positions");
        let points = rows_at(&rows, paths::WORLD_POINTS, "Points3D:positions");
        let frames = python["frames"].as_array().unwrap();
        assert_eq!((depth.len(), priors.len(), points.len(), frames.len()), (3, 3, 3, 3));
        for (f, p) in frames.iter().enumerate() {
            assert_eq!(depth[f].frame, Some(f as i64));
            let values = floats(depth[f].buffer.as_ref().unwrap());
            let valid: Vec<f64> = values.iter().filter(|v| !v.is_nan()).map(|&v| f64::from(v)).collect();
            assert_eq!(valid.len() as u64, p["depth_valid"].as_u64().unwrap(), "frame {f}");
            // The rendered depth is float32 from a seeded ray caster: equal sums, to f64 summation order.
            let (sum, want) = (valid.iter().sum::<f64>(), p["depth_sum"].as_f64().unwrap());
            assert!((sum - want).abs() <= 1e-9 * want, "frame {f}: depth sum {sum} against {want}");
            assert_eq!(priors[f].instances["Points2D:positions"] as u64, p["priors"].as_u64().unwrap());
            assert_eq!(points[f].instances["Points3D:positions"] as u64, p["points"].as_u64().unwrap());
        }
    }

    fn recorded_depth_frames(rrd: &Path) -> Vec<i64> {
        let rows = read_rows(rrd).unwrap();
        rows_at(&rows, paths::DEPTH, "DepthImage:buffer").iter().filter_map(|r| r.frame).collect()
    }

    #[test]
    fn infer_eval_and_bag_record_every_frame() {
        uwdepth_testkit::require_shared!("infer_eval_and_bag_record_every_frame");
        let dir = scratch("rerun-commands");
        let weights = uwdepth_testkit::reference_path("uw_1.pth");
        let (seq, seq_bag, dive) = (dir.join("seq"), dir.join("seq-bag"), dir.join("dive.mcap"));
        let (infer_out, eval_out, bag_out) = (dir.join("infer"), dir.join("eval"), dir.join("depth.mcap"));
        let small = ["synth", "--frames", "3", "--size", "160x120", "--priors", "100", "--out"];
        for extra in [vec![s(&seq)], vec![s(&seq_bag), "--bag", s(&dive)]] {
            let synth = uwdepth(&[small.as_slice(), &extra].concat());
            assert!(synth.status.success(), "{}", String::from_utf8_lossy(&synth.stderr));
        }
        let csv = seq.join("dataset.csv");
        let runs: [(&str, Vec<&str>); 3] = [
            ("infer", vec!["--dataset", s(&csv), "--out", s(&infer_out)]),
            ("eval", vec!["--dataset", s(&csv), "--out", s(&eval_out), "--prior-counts", "none"]),
            ("bag", vec!["--in", s(&dive), "--out", s(&bag_out)]),
        ];
        for (command, extra) in runs {
            let rrd = dir.join(format!("{command}.rrd"));
            let mut args = vec![command, "--weights", s(&weights), "--threads", "2", "--rerun", s(&rrd)];
            args.extend(extra);
            let run = uwdepth(&args);
            assert!(run.status.success(), "{command}: {}", String::from_utf8_lossy(&run.stderr));
            assert_eq!(recorded_depth_frames(&rrd), vec![0, 1, 2], "{command}");
            let rows = read_rows(&rrd).unwrap();
            assert_eq!(rows_at(&rows, paths::S1, "DepthImage:buffer").len(), 3, "{command}: S1");
            if command == "eval" {
                assert_eq!(rows_at(&rows, paths::ABS_ERROR, "DepthImage:buffer").len(), 3, "eval: the error");
            } else {
                assert_eq!(rows_at(&rows, paths::SIGMA, "DepthImage:buffer").len(), 3, "{command}: σ");
            }
            if command == "bag" {
                assert_eq!(rows_at(&rows, paths::CAMERA_POINTS, "Points3D:positions").len(), 3, "bag: clouds");
                assert!(rows.iter().any(
                    |r| r.entity == "/world/camera/depth" && r.instances.contains_key("Pinhole:image_from_camera")
                ));
            }
        }
    }
}
