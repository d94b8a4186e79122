//! `uwdepth train` end to end on two example frames: one epoch writes the logs, the config, a checkpoint and the
//! state; `--resume` continues with the next epoch; `uwdepth infer` loads the checkpoint.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth};
use uwdepth_testkit::{examples_dir, reference_path};

/// An index CSV of example frames `stems` in `dir`.
fn example_index(dir: &std::path::Path, stems: &[&str]) -> std::path::PathBuf {
    let examples = examples_dir();
    let p = |rel: String| examples.join(rel).to_str().unwrap().to_string();
    let lines: Vec<String> = stems
        .iter()
        .map(|n| {
            format!(
                "{},{},{}",
                p(format!("rgb/{n}.tiff")),
                p(format!("depth/{n}_depth.tif")),
                p(format!("features/{n}_features.csv"))
            )
        })
        .collect();
    let index = dir.join("index.csv");
    std::fs::write(&index, lines.join("\n")).unwrap();
    index
}

#[test]
fn train_checkpoints_resumes_and_infer_loads_the_checkpoint() {
    let dir = scratch("train");
    let index = example_index(&dir, &["0000", "0001"]);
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

    // A flag that contradicts the saved recipe is refused, each one named; repeating the saved values is fine.
    let changed = uwdepth(&["train", "--resume", s(&run), "--batch-size", "1", "--seed", "4", "--no-augment"]);
    let stderr = String::from_utf8_lossy(&changed.stderr);
    assert!(!changed.status.success(), "{stderr}");
    assert!(
        stderr.contains("--batch-size 1 (the run has 2)") && stderr.contains("--seed 4 (the run has 0)"),
        "{stderr}"
    );
    assert!(stderr.contains("--no-augment") && stderr.contains("only --epochs, --threads and --device"), "{stderr}");
    let other_data = uwdepth(&["train", "--resume", s(&run), "--dataset", s(&examples_dir().join("dataset.csv"))]);
    assert!(String::from_utf8_lossy(&other_data.stderr).contains("(the run trains on index CSV"));
    let config = std::fs::read_to_string(run.join("config.json")).unwrap();
    assert!(config.contains("\"input_size\": [\n    640,\n    480\n  ]") && config.contains("index.csv"), "{config}");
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
    let image = examples_dir().join("rgb/0000.tiff");
    let priors = examples_dir().join("features/0000_features.csv");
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

#[test]
fn a_run_killed_at_a_random_moment_resumes_to_the_same_weights() {
    let dir = scratch("train-kill");
    let index = example_index(&dir, &["0002", "0003"]);
    let weights = reference_path("uw_1.pth");
    // 2 epochs of 2 steps, a checkpoint after every step; dropout stays on (it is seeded per step).
    let shared = [
        "--dataset",
        s(&index),
        "--batch-size",
        "1",
        "--epochs",
        "2",
        "--input-size",
        "320x256",
        "--checkpoint-every",
        "1",
        "--threads",
        "1",
        "--seed",
        "5",
    ];
    let reference = dir.join("reference");
    let mut args = vec!["train", "--weights", s(&weights), "--out", s(&reference)];
    args.extend(shared);
    let out = uwdepth(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let killed = dir.join("killed");
    let mut args = vec!["train", "--weights", s(&weights), "--out", s(&killed)];
    args.extend(shared);
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_uwdepth"))
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for the first checkpoint, then kill (SIGKILL) after a random delay of up to 3 s.
    while !killed.join("state.json").exists() && child.try_wait().unwrap().is_none() {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos();
    std::thread::sleep(std::time::Duration::from_millis(u64::from(nanos % 3000)));
    let finished_before_kill = child.try_wait().unwrap().is_some();
    child.kill().unwrap_or(());
    child.wait().unwrap();
    let state = std::fs::read_to_string(killed.join("state.json")).unwrap();
    println!("killed after {} ms (finished first: {finished_before_kill}); state: {state}", nanos % 3000);

    // A checkpoint write killed earlier left its temporary file; the resume removes it.
    let stale = killed.join("checkpoints/.step_000099.safetensors.tmp-99999999");
    std::fs::write(&stale, b"partial").unwrap();
    // The recipe (seed, batch size, input size, step checkpoints, data) comes from the run's config.json: no flag
    // but the thread count, which is not part of it.
    let out = uwdepth(&["train", "--resume", s(&killed), "--threads", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!stale.exists() && String::from_utf8_lossy(&out.stderr).contains("left by a killed run"));
    let last = "checkpoints/epoch_001.safetensors";
    let a = std::fs::read(reference.join(last)).unwrap();
    let b = std::fs::read(killed.join(last)).unwrap();
    assert!(a == b, "the resumed run's final weights differ from the uninterrupted run's");
    let losses = |run: &std::path::Path| -> Vec<String> {
        std::fs::read_to_string(run.join("steps.jsonl"))
            .unwrap()
            .lines()
            .map(|l| l.split(",\"seconds\"").next().unwrap().to_string())
            .collect()
    };
    assert_eq!(losses(&reference), losses(&killed));
    assert_eq!(losses(&reference).len(), 4);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn training_from_scratch_runs_and_a_wrong_encoder_file_is_named() {
    let dir = scratch("train-scratch");
    let index = example_index(&dir, &["0004"]);
    let run = dir.join("run");
    let args = ["--dataset", s(&index), "--batch-size", "1", "--epochs", "1", "--input-size", "320x256"];
    let mut scratch_args = vec!["train", "--from-scratch", "--seed", "3", "--out", s(&run)];
    scratch_args.extend(args);
    let out = uwdepth(&scratch_args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(run.join("checkpoints/epoch_000.safetensors").is_file());

    let weights = reference_path("uw_1.pth");
    let wrong_out = dir.join("wrong");
    let mut wrong = vec!["train", "--encoder", s(&weights), "--out", s(&wrong_out)];
    wrong.extend(args);
    let out = uwdepth(&wrong);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("uw_1.pth") && stderr.contains("mobilenet_v2"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
