//! `uwdepth train` end to end on two example frames: one epoch writes the logs, the config, a checkpoint and the
//! state; `--resume` continues with the next epoch; `uwdepth infer` loads the checkpoint.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth};
use uwdepth_testkit::{examples_dir, reference_path};

#[test]
fn train_checkpoints_resumes_and_infer_loads_the_checkpoint() {
    let dir = scratch("train");
    let examples = examples_dir();
    let index = dir.join("index.csv");
    let lines: Vec<String> = ["0000", "0001"]
        .iter()
        .map(|n| {
            let p = |rel: String| examples.join(rel).to_str().unwrap().to_string();
            format!(
                "{},{},{}",
                p(format!("rgb/{n}.tiff")),
                p(format!("depth/{n}_depth.tif")),
                p(format!("features/{n}_features.csv"))
            )
        })
        .collect();
    std::fs::write(&index, lines.join("\n")).unwrap();
    let run = dir.join("run");
    let weights = reference_path("uw_1.pth");
    let common_args = ["--dataset", s(&index), "--batch-size", "2", "--val-dataset", s(&index)];
    let mut first = vec!["train", "--weights", s(&weights), "--out", s(&run), "--epochs", "1"];
    first.extend(common_args);
    let out = uwdepth(&first);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let state = std::fs::read_to_string(run.join("state.json")).unwrap();
    assert!(state.contains("\"epochs_done\": 1") && state.contains("epoch_000.safetensors"), "{state}");
    assert!(run.join("config.json").is_file());

    let mut resume = vec!["train", "--resume", s(&run), "--epochs", "2"];
    resume.extend(common_args);
    let out = uwdepth(&resume);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let steps = std::fs::read_to_string(run.join("steps.jsonl")).unwrap();
    let epochs: Vec<&str> = steps.lines().map(|l| if l.contains("\"epoch\":0") { "0" } else { "1" }).collect();
    assert_eq!(epochs, ["0", "1"], "{steps}");
    let state = std::fs::read_to_string(run.join("state.json")).unwrap();
    assert!(state.contains("\"epochs_done\": 2") && state.contains("\"steps_done\": 2"), "{state}");
    let val = std::fs::read_to_string(run.join("epochs.jsonl")).unwrap();
    assert_eq!(val.lines().count(), 2);
    assert!(val.lines().all(|l| l.contains("\"val_rmse_m\":") && !l.contains("\"val_rmse_m\":null")), "{val}");

    let ckpt = run.join("checkpoints/epoch_001.safetensors");
    let image = examples.join("rgb/0000.tiff");
    let priors = examples.join("features/0000_features.csv");
    let infer_out = dir.join("infer");
    let out = uwdepth(&[
        "infer",
        "--weights",
        s(&ckpt),
        "--image",
        s(&image),
        "--priors",
        s(&priors),
        "--out",
        s(&infer_out),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(infer_out.join("0000_depth.tif").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}
