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
    uwdepth_testkit::require_shared!("train_checkpoints_resumes_and_infer_loads_the_checkpoint");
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
    let changed = uwdepth(&[
        "train",
        "--resume",
        s(&run),
        "--batch-size",
        "1",
        "--seed",
        "4",
        "--no-augment",
        "--photometric-augment",
        "--prior-holes",
        "--depth-factor-range",
        "0.5,2",
    ]);
    let stderr = String::from_utf8_lossy(&changed.stderr);
    assert!(!changed.status.success(), "{stderr}");
    assert!(
        stderr.contains("--batch-size 1 (the run has 2)") && stderr.contains("--seed 4 (the run has 0)"),
        "{stderr}"
    );
    assert!(stderr.contains("--no-augment") && stderr.contains("only --epochs, --threads and --device"), "{stderr}");
    assert!(stderr.contains("--photometric-augment (the run has it off)"), "{stderr}");
    assert!(stderr.contains("--prior-holes (the run has it off)"), "{stderr}");
    assert!(stderr.contains("--depth-factor-range 0.5,2 (the run has 0.8,1.2)"), "{stderr}");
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

/// Where the crash-safety test stops a run: `(UWDEPTH_KILL_AT point, visit)`. With `--checkpoint-every 1` the run's
/// atomic writes are: 1 config.json, then per step checkpoint 2 weights, 3 their config JSON, 4 AdamW state,
/// 5 state.json (visits 2-5: the first checkpoint, before any state exists; 6-9: the second, which replaces a
/// state), then the epoch's curves and checkpoint.
const KILLS: &[(&str, usize)] = &[
    ("atomic-begin", 2),
    ("atomic-written", 2),
    ("atomic-fsynced", 3),
    ("atomic-renamed", 4),
    ("atomic-begin", 5),
    ("atomic-renamed", 5),
    ("atomic-written", 6),
    ("atomic-fsynced", 7),
    ("atomic-renamed", 8),
    ("atomic-begin", 9),
    ("atomic-written", 9),
    ("atomic-fsynced", 9),
    ("atomic-renamed", 9),
    ("atomic-fsynced", 11),
    ("atomic-renamed", 14),
    ("train-step-updated", 1),
    ("train-step-logged", 2),
    ("train-step-updated", 3),
];

#[test]
fn a_run_killed_at_every_phase_of_a_checkpoint_resumes_to_the_same_weights() {
    uwdepth_testkit::require_shared!("a_run_killed_at_every_phase_of_a_checkpoint_resumes_to_the_same_weights");
    let dir = scratch("train-kill");
    let index = example_index(&dir, &["0002", "0003"]);
    let weights = reference_path("uw_1.pth");
    // 2 epochs of 2 steps, a checkpoint after every step; dropout stays on (it is seeded per step).
    let recipe = [
        "--dataset",
        s(&index),
        "--batch-size",
        "1",
        "--epochs",
        "2",
        "--input-size",
        "256x224",
        "--checkpoint-every",
        "1",
        "--seed",
        "5",
    ];
    let train = |out: &std::path::Path, kill: Option<String>| {
        let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_uwdepth"));
        command.args(["train", "--weights", s(&weights), "--out", s(out), "--threads", "1"]).args(recipe);
        if let Some(point) = kill {
            command.env(uwdepth_core::kill_points::ENV, point);
        }
        command.output().unwrap()
    };
    let reference = dir.join("reference");
    let out = train(&reference, None);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let last = "checkpoints/epoch_001.safetensors";
    let want = std::fs::read(reference.join(last)).unwrap();
    let losses = |run: &std::path::Path| -> Vec<String> {
        std::fs::read_to_string(run.join("steps.jsonl"))
            .unwrap()
            .lines()
            .map(|l| l.split(",\"seconds\"").next().unwrap().to_string())
            .collect()
    };
    let want_losses = losses(&reference);
    assert_eq!(want_losses.len(), 4);
    assert_eq!(KILLS.len(), 18, "the README and docs/reliability.md quote 18 kill points");

    for (k, (point, visit)) in KILLS.iter().enumerate() {
        let killed = dir.join(format!("killed_{k:02}"));
        let out = train(&killed, Some(format!("{point}:{visit}")));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(&format!("stopping at {point}")), "{point}:{visit}: {stderr}");
        assert!(!killed.join(last).exists(), "{point}:{visit}: the run finished before the kill");
        // Before the first state.json there is nothing to resume: the run is started again in the same folder.
        let again = if killed.join("state.json").exists() {
            uwdepth(&["train", "--resume", s(&killed), "--threads", "1"])
        } else {
            train(&killed, None)
        };
        assert!(again.status.success(), "{point}:{visit}: {}", String::from_utf8_lossy(&again.stderr));
        let got = std::fs::read(killed.join(last)).unwrap();
        assert!(got == want, "{point}:{visit}: the final weights differ from the uninterrupted run's");
        assert_eq!(losses(&killed), want_losses, "{point}:{visit}");
        let leftovers: Vec<_> = std::fs::read_dir(killed.join("checkpoints"))
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
            .filter(|name| name.contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty(), "{point}:{visit}: {leftovers:?}");
        let _ = std::fs::remove_dir_all(&killed);
    }
    // A new run into a folder that holds one is refused.
    let out = train(&reference, None);
    assert!(String::from_utf8_lossy(&out.stderr).contains("holds a run (state.json): continue it with --resume"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn training_from_scratch_runs_and_a_wrong_encoder_file_is_named() {
    uwdepth_testkit::require_shared!("training_from_scratch_runs_and_a_wrong_encoder_file_is_named");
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
