//! The recipe of a run: from the flags for a new run, from the run's `config.json` on `--resume`. A resumed run
//! keeps its recipe: only `--epochs` (and `--threads`, `--device`, which are not part of it) may change, and a flag
//! that contradicts the saved recipe is an error naming it, so a resume never switches seed, batch size, input size
//! or data silently.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::ValueEnum as _;
use uwdepth_data::DatasetIndex;
use uwdepth_data::flsea::read_flsea;
use uwdepth_data::index::read_index_csv;
use uwdepth_train::optim::LEARNING_RATE;
use uwdepth_train::trainer::{BATCH_SIZE, DataSource, EPOCHS, KEEP_STEP_CHECKPOINTS, TrainConfig, files, read_config};

use super::Args;
use crate::input::{DatasetArgs, SplitArg};

/// The recipe of a new run: the flags given, the reference's values for the others.
pub fn fresh(args: &Args) -> Result<TrainConfig> {
    let data = data_from_flags(&args.data)?.context("give the training data: --dataset CSV or --flsea DIR")?;
    let defaults = TrainConfig::default();
    Ok(TrainConfig {
        epochs: args.epochs.unwrap_or(EPOCHS),
        batch_size: args.batch_size.unwrap_or(BATCH_SIZE),
        lr0: args.lr.unwrap_or(LEARNING_RATE),
        reset_optimizer_each_epoch: args.reset_optimizer_each_epoch,
        null_priors: args.null_priors,
        inf_guidance: !args.no_inf_guidance,
        dropout_p: args.dropout.unwrap_or(defaults.dropout_p),
        augment: !args.no_augment,
        photometric_augment: args.photometric_augment,
        depth_factor_range: args.depth_factor_range.unwrap_or(defaults.depth_factor_range),
        prior_holes: args.prior_holes,
        max_priors: args.max_priors.unwrap_or(defaults.max_priors),
        seed: args.seed.unwrap_or(defaults.seed),
        checkpoint_every_steps: args.checkpoint_every.unwrap_or(0),
        keep_step_checkpoints: args.keep_step_checkpoints.unwrap_or(KEEP_STEP_CHECKPOINTS),
        input_size: args.input_size.unwrap_or(defaults.input_size),
        validation: validation_from_flags(args)?,
        data: Some(data),
    })
}

/// The recipe saved in `run_dir/config.json`, with `--epochs` if given. Any other recipe flag must repeat the
/// saved value; every one that does not is listed in the error.
pub fn resumed(args: &Args, run_dir: &Path) -> Result<TrainConfig> {
    let config_path = run_dir.join(files::CONFIG);
    let saved =
        read_config(run_dir)?.with_context(|| format!("{}: no such file to resume from", config_path.display()))?;
    let Some(saved_data) = &saved.data else {
        eprintln!(
            "warning: {} was written by an older uwdepth that did not record the data or the input size: the flags \
             given are the recipe of the resumed run",
            config_path.display()
        );
        return fresh(args).map(|fresh| TrainConfig { epochs: args.epochs.unwrap_or(saved.epochs), ..fresh });
    };
    let mut conflicts = Vec::new();
    let mut value = |flag: &str, given: Option<String>, saved: String| {
        if let Some(given) = given.filter(|g| *g != saved) {
            conflicts.push(format!("{flag} {given} (the run has {saved})"));
        }
    };
    value("--batch-size", args.batch_size.map(|v| v.to_string()), saved.batch_size.to_string());
    value("--lr", args.lr.map(|v| v.to_string()), saved.lr0.to_string());
    value("--dropout", args.dropout.map(|v| v.to_string()), saved.dropout_p.to_string());
    value("--max-priors", args.max_priors.map(|v| v.to_string()), saved.max_priors.to_string());
    value("--seed", args.seed.map(|v| v.to_string()), saved.seed.to_string());
    let range = |(lo, hi): (f32, f32)| format!("{lo},{hi}");
    value("--depth-factor-range", args.depth_factor_range.map(range), range(saved.depth_factor_range));
    let size = |(w, h): (usize, usize)| format!("{w}x{h}");
    value("--input-size", args.input_size.map(size), size(saved.input_size));
    value("--checkpoint-every", args.checkpoint_every.map(|v| v.to_string()), saved.checkpoint_every_steps.to_string());
    value(
        "--keep-step-checkpoints",
        args.keep_step_checkpoints.map(|v| v.to_string()),
        saved.keep_step_checkpoints.to_string(),
    );
    let switches = [
        ("--reset-optimizer-each-epoch", args.reset_optimizer_each_epoch && !saved.reset_optimizer_each_epoch),
        ("--null-priors", args.null_priors && !saved.null_priors),
        ("--no-inf-guidance", args.no_inf_guidance && saved.inf_guidance),
        ("--no-augment", args.no_augment && saved.augment),
        ("--photometric-augment", args.photometric_augment && !saved.photometric_augment),
        ("--prior-holes", args.prior_holes && !saved.prior_holes),
    ];
    conflicts.extend(
        switches.iter().filter(|(_, differs)| *differs).map(|(flag, _)| format!("{flag} (the run has it off)")),
    );
    if let Some(given) = data_from_flags(&args.data)?.filter(|g| g != saved_data) {
        conflicts.push(format!("--dataset/--flsea: {given} (the run trains on {saved_data})"));
    }
    if let Some(csv) = &args.val_dataset {
        let given = DataSource::IndexCsv(absolute(csv)?);
        if saved.validation.as_ref() != Some(&given) {
            let has = saved.validation.as_ref().map_or("no validation".to_string(), |v| v.to_string());
            conflicts.push(format!("--val-dataset {} (the run has {has})", csv.display()));
        }
    }
    if !conflicts.is_empty() {
        bail!(
            "{}: a resumed run keeps its recipe; only --epochs, --threads and --device may change. Leave out or \
             correct:\n  {}",
            config_path.display(),
            conflicts.join("\n  ")
        );
    }
    Ok(TrainConfig { epochs: args.epochs.unwrap_or(saved.epochs), ..saved })
}

/// The samples of a recorded data source.
pub fn load_index(source: &DataSource) -> Result<DatasetIndex> {
    match source {
        DataSource::IndexCsv(csv) => read_index_csv(csv).with_context(|| format!("reading index {}", csv.display())),
        DataSource::Flsea { root, split } => {
            let Ok(split) = SplitArg::from_str(split, false) else {
                bail!("unknown FLSea split {split:?} in the run's config (expected train, test or all)");
            };
            read_flsea(root, split.split()).with_context(|| format!("scanning FLSea root {}", root.display()))
        }
    }
}

/// The training data the flags name, with absolute paths (a resumed run may start from another folder).
fn data_from_flags(data: &DatasetArgs) -> Result<Option<DataSource>> {
    data.check_split()?;
    Ok(match (&data.dataset, &data.flsea) {
        (Some(csv), _) => Some(DataSource::IndexCsv(absolute(csv)?)),
        (None, Some(root)) => Some(DataSource::Flsea { root: absolute(root)?, split: data.split().name().into() }),
        (None, None) => None,
    })
}

/// The validation data: --val-dataset, else with --flsea the paper's test split, else none.
fn validation_from_flags(args: &Args) -> Result<Option<DataSource>> {
    Ok(match (&args.val_dataset, &args.data.flsea) {
        (Some(csv), _) => Some(DataSource::IndexCsv(absolute(csv)?)),
        (None, Some(root)) => Some(DataSource::Flsea { root: absolute(root)?, split: SplitArg::Test.name().into() }),
        (None, None) => None,
    })
}

fn absolute(path: &Path) -> Result<PathBuf> {
    std::fs::canonicalize(path).with_context(|| format!("{}: cannot find it", path.display()))
}
