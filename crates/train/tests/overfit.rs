//! Learning works: `train` overfits two example frames at reduced resolution (256x320 input, 128x160 target)
//! from the fixture weights, augmentations on, and the objective falls by a stated margin in a bounded number of
//! steps (measured: 6.57 -> 3.94 in 12 steps, 0.60x; 0.59x without augmentations). The run
//! folder then holds the logs, the configuration and a checkpoint that loads for inference.
#![allow(clippy::unwrap_used)]

use uwdepth_data::index::read_index_csv;
use uwdepth_data::{LoadOptions, load_priors, load_sample};
use uwdepth_dense_priors::PriorMapConfig;
use uwdepth_model::{UdfNet, default_device};
use uwdepth_testkit::{examples_dir, reference_path};
use uwdepth_train::trainer::{Run, TrainConfig, TrainSample, files, read_state, train};

/// Steps of the run (one batch of both frames per epoch).
const STEPS: usize = 12;
/// The last step's objective must be below this fraction of the first.
const REQUIRED_FALL: f64 = 0.7;

#[test]
fn two_frames_are_overfitted() {
    uwdepth_testkit::require_shared!("two_frames_are_overfitted");
    let scratch = uwdepth_testkit::ScratchDir::new("train-overfit");
    let dir = scratch.join("run");
    let index = read_index_csv(&examples_dir().join("dataset.csv")).unwrap();
    let options = LoadOptions {
        input_size: (320, 256),
        prior: PriorMapConfig { height: 128, width: 160, ..PriorMapConfig::default() },
        ..LoadOptions::default()
    };
    let set: Vec<TrainSample> = (0..2)
        .map(|i| {
            let files = &index.samples[i];
            let sample = load_sample(files, i, &options).unwrap();
            let all_priors = load_priors(files, i, &LoadOptions { max_priors: usize::MAX, ..options }).unwrap().points;
            TrainSample { sample, all_priors, index: i }
        })
        .collect();
    let device = default_device().autodiff();
    let (model, _) = UdfNet::load_for_training(&reference_path("uw_1.pth"), &device).unwrap();
    let config = TrainConfig {
        epochs: STEPS,
        batch_size: 2,
        lr0: 1e-3,
        dropout_p: 0.0,
        input_size: options.input_size,
        ..TrainConfig::default()
    };
    let mut losses = Vec::new();
    let run = Run { config: &config, dir: &dir, resume: None, device: &device };
    train(model, set.as_slice(), set.as_slice(), &run, |r| losses.push(r.total)).unwrap();
    println!("objective per step: {losses:?}");
    assert_eq!(losses.len(), STEPS);
    let (first, last) = (losses[0], losses[STEPS - 1]);
    assert!(last < REQUIRED_FALL * first, "objective {first} -> {last}");

    let steps = std::fs::read_to_string(dir.join(files::STEPS)).unwrap();
    assert_eq!(steps.lines().count(), STEPS);
    let epochs = std::fs::read_to_string(dir.join(files::EPOCHS)).unwrap();
    assert!(epochs.lines().all(|l| l.contains("\"val_rmse_m\":")), "{epochs}");
    let curves = uwdepth_core::io::rgb::read_rgb(&dir.join(files::CURVES)).unwrap();
    assert!(curves.width() > 1000 && curves.height() > 400);
    let state = read_state(&dir).unwrap().unwrap();
    assert_eq!((state.epochs_done, state.steps_done), (STEPS, STEPS));
    let (reloaded, _) = UdfNet::load(&dir.join(&state.checkpoint), &default_device()).unwrap();
    assert_eq!(reloaded.config().n_bins, 80);
}
