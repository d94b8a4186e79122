//! `uwdepth train`: trains or fine-tunes UDFNet as the authors' train.py does (spec §3–§5).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use uwdepth_data::LoadOptions;
use uwdepth_model::UdfNet;
use uwdepth_train::lazy::LazySamples;
use uwdepth_train::trainer::{DataSource, Run, TrainSamples, checkpoint_path, files, read_state, train};

use crate::compute::{ComputeArgs, load_model};
use crate::input::DatasetArgs;
use crate::progress;

mod recipe;

/// The run folder of a new run without --out.
const DEFAULT_RUN_DIR: &str = "out/train";

/// Arguments of `uwdepth train`. The recipe options are `Option`s without clap defaults so that `--resume` can
/// tell a flag that was given (and must agree with the saved recipe) from one that was not (the saved value is used).
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    data: DatasetArgs,
    /// Validation index CSV (default: no validation, or with --flsea the paper's test split).
    #[arg(long, value_name = "CSV")]
    val_dataset: Option<PathBuf>,
    /// Initial weights: a UDFNet checkpoint (the authors' .pth or ours) to fine-tune.
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// Initialise the encoder from a torchvision `mobilenet_v2` state dict (e.g. the ImageNet weights saved with
    /// `torch.save(mobilenet_v2(weights="IMAGENET1K_V1").state_dict(), "mobilenet_v2.pth")`), the rest with
    /// PyTorch's default initialisation, as the authors trained UDFNet.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["weights", "resume", "from_scratch"])]
    encoder: Option<PathBuf>,
    /// Initialise everything with PyTorch's default initialisation (seeded by --seed).
    #[arg(long, conflicts_with_all = ["weights", "resume"])]
    from_scratch: bool,
    /// Bins of a freshly initialised model (--encoder, --from-scratch) [default: 80].
    #[arg(long, conflicts_with = "resume")]
    n_bins: Option<usize>,
    /// Run folder: config.json, state.json, steps.jsonl, epochs.jsonl, checkpoints/ [default: out/train].
    #[arg(long, conflicts_with = "resume")]
    out: Option<PathBuf>,
    /// Continue the run in DIR from its last complete checkpoint (weights, AdamW state, position) with the recipe
    /// saved in its config.json. Only --epochs, --threads and --device may change; other options may be repeated
    /// but not changed.
    #[arg(long, value_name = "DIR", conflicts_with = "weights")]
    resume: Option<PathBuf>,
    /// Epochs in total [default: 25].
    #[arg(long)]
    epochs: Option<usize>,
    /// Samples per step [default: 6].
    #[arg(long, value_parser = crate::counts::parse_count)]
    batch_size: Option<usize>,
    /// Learning rate of epoch 0 (× 0.9 per epoch) [default: 0.0001].
    #[arg(long, allow_negative_numbers = true)]
    lr: Option<f64>,
    /// Re-create AdamW every epoch, as the reference's train.py does.
    #[arg(long)]
    reset_optimizer_each_epoch: bool,
    /// Train the RGB-only model (all-zero priors).
    #[arg(long)]
    null_priors: bool,
    /// Leave out the 0.02-weighted terms on invalid pixels (how the authors' e22 checkpoint was trained).
    #[arg(long)]
    no_inf_guidance: bool,
    /// No augmentations (the reference trains with ColorJitter, a depth factor and horizontal flips).
    #[arg(long)]
    no_augment: bool,
    /// Also randomise each sample's gamma, colour gains, exposure, contrast and veil, and make a fifth of them grey (not in
    /// the reference): for training on synthetic water, so that the model cannot read range from its colour.
    #[arg(long)]
    photometric_augment: bool,
    /// The augmentation's depth factor (on target and S1) is uniform in [LO, HI) [default: 0.8,1.2, the
    /// reference's]. Wider, it hides the scene's scale from the image, so that it must come from the priors.
    #[arg(long, value_name = "LO,HI", value_parser = parse_factor_range)]
    depth_factor_range: Option<(f32, f32)>,
    /// Remove the priors inside one or two random rectangles of half the samples before their subset is drawn (not
    /// in the reference): so that a region without priors does not mean "far", as it does in rendered dives.
    #[arg(long)]
    prior_holes: bool,
    /// Transformer dropout [default: 0.1].
    #[arg(long, allow_negative_numbers = true)]
    dropout: Option<f64>,
    /// Priors per sample (a fresh seeded subset every epoch) [default: 200].
    #[arg(long, value_parser = crate::counts::parse_count)]
    max_priors: Option<usize>,
    /// Seed of shuffling and prior subsets [default: 0].
    #[arg(long)]
    seed: Option<u64>,
    /// Network input size WIDTHxHEIGHT (default 640x480, the reference's; the target and prior grid are half of
    /// it). Both must be multiples of 32.
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    input_size: Option<(usize, usize)>,
    /// Also checkpoint every N steps [default: 0, only at the end of each epoch].
    #[arg(long)]
    checkpoint_every: Option<usize>,
    /// Step checkpoints kept (the newest); each is about 190 MB with its AdamW state [default: 2].
    #[arg(long)]
    keep_step_checkpoints: Option<usize>,
    #[command(flatten)]
    compute: ComputeArgs,
}

pub fn run(args: &Args) -> Result<()> {
    let (run_dir, state, config) = match &args.resume {
        Some(dir) => {
            let state =
                read_state(dir)?.with_context(|| format!("{}: no {} to resume from", dir.display(), files::STATE))?;
            (dir.clone(), Some(state), recipe::resumed(args, dir)?)
        }
        None => {
            let dir = args.out.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_RUN_DIR));
            if dir.join(files::STATE).exists() {
                bail!(
                    "{} holds a run ({}): continue it with --resume {0}, or give another --out",
                    dir.display(),
                    files::STATE
                );
            }
            (dir, None, recipe::fresh(args)?)
        }
    };
    // A run killed while writing a checkpoint leaves its temporary files (up to 190 MB each); nothing else removes them.
    for dir in [run_dir.clone(), run_dir.join(files::CHECKPOINTS)] {
        for stale in uwdepth_core::io::atomic::remove_stale_temporaries(&dir)? {
            eprintln!("removed {}, left by a killed run", stale.display());
        }
    }
    let device = args.compute.device()?.autodiff();
    let model = match (&state, &args.weights) {
        (Some(s), _) => load_model(&checkpoint_path(&run_dir, s), &device, true)?,
        (None, Some(w)) => load_model(w, &device, true)?,
        (None, None) if args.encoder.is_some() || args.from_scratch => {
            let n_bins = args.n_bins.unwrap_or(uwdepth_model::udfnet::CHECKPOINT_BINS);
            UdfNet::init_for_training(args.encoder.as_deref(), n_bins, config.seed, &device)
                .context("initialising the model")?
                .0
        }
        (None, None) => bail!(
            "give --weights (a UDFNet checkpoint to fine-tune), --encoder (a torchvision mobilenet_v2 .pth), \
             --from-scratch, or --resume DIR"
        ),
    };

    let (w, h) = config.input_size;
    let mut options = LoadOptions { max_priors: config.max_priors, seed: config.seed, ..LoadOptions::default() };
    options.input_size = (w, h);
    options.prior = uwdepth_dense_priors::PriorMapConfig::scaled(w / 2, h / 2);
    let source = config.data.as_ref().context("the recipe names no training data")?;
    if matches!(source, DataSource::Flsea { split, .. } if split == "all") {
        eprintln!(
            "warning: training on every FLSea location, the test locations (u_canyon, sub_pier) included; \
             --split train is the paper's split"
        );
    }
    let index = recipe::load_index(source)?;
    // Samples are read again when a step needs them (and the next batch while a step runs): memory stays flat
    // over any data set size. The scan reads each once now, so bad files are reported before training.
    let mut skipped = 0usize;
    let bar = progress::bar(index.samples.len(), "check");
    let train_set = LazySamples::scan(&index, options, |files, why| {
        if let Some(why) = why {
            skipped += 1;
            progress::warn_skipped(&bar, files.stem(), why);
        }
        bar.inc(1);
    });
    bar.finish_and_clear();
    // Validation samples are read a batch at a time too.
    let val_set = match &config.validation {
        Some(source) => LazySamples::scan(&recipe::load_index(source)?, options, |files, why| {
            if let Some(why) = why {
                eprintln!("warning: validation {}: skipped: {}", files.stem(), crate::progress::error_text(why));
            }
        }),
        None => LazySamples::empty(options),
    };
    println!(
        "training on {} sample(s) ({skipped} skipped), validating on {}; run folder {}",
        train_set.len(),
        val_set.len(),
        run_dir.display()
    );
    let steps_per_epoch = train_set.len().div_ceil(config.batch_size);
    let done = state.as_ref().map_or(0, |s| s.epochs_done);
    let total_steps = steps_per_epoch * config.epochs.saturating_sub(done);
    let bar = progress::bar(total_steps, "train");
    let run = Run { config: &config, dir: &run_dir, resume: state.as_ref(), device: &device };
    train(model, &train_set, &val_set, &run, |r| {
        bar.set_message(format!("epoch {} loss {:.4}", r.epoch, r.total));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    println!("done: {} epoch(s); checkpoints in {}", config.epochs, run_dir.join(files::CHECKPOINTS).display());
    Ok(())
}

/// `LO,HI` with `0 < LO <= HI`, both finite.
fn parse_factor_range(s: &str) -> Result<(f32, f32), String> {
    let (lo, hi) = s.split_once(',').ok_or_else(|| format!("`{s}`: expected LO,HI, e.g. 0.5,2"))?;
    let parse = |v: &str| v.trim().parse::<f32>().map_err(|e| format!("`{s}`: {e}"));
    let (lo, hi) = (parse(lo)?, parse(hi)?);
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
        return Err(format!("`{s}`: the factors must be finite with 0 < LO <= HI"));
    }
    Ok((lo, hi))
}

/// `WIDTHxHEIGHT`, both positive multiples of 32 (the encoder downsamples 32x).
fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("`{s}`: expected WIDTHxHEIGHT, e.g. 320x256"))?;
    let parse = |v: &str| v.trim().parse::<usize>().map_err(|e| format!("`{s}`: {e}"));
    let (w, h) = (parse(w)?, parse(h)?);
    if w == 0 || h == 0 || w % 32 != 0 || h % 32 != 0 {
        return Err(format!("`{s}`: width and height must be positive multiples of 32"));
    }
    // The decoder output (half the input) must give the mViT a patch count it has positional encodings for; checked
    // here so that a huge size is refused before any frame is loaded at that size.
    uwdepth_model::mvit::MiniVit::check_input(h / 2, w / 2).map_err(|e| format!("`{s}`: {e}"))?;
    Ok((w, h))
}

#[cfg(test)]
mod tests {
    use clap::Args as _;

    use super::*;

    /// The recipe options have no clap defaults (see [`Args`]); their help states the defaults, which must be the
    /// ones `recipe::fresh` uses.
    #[test]
    fn the_stated_defaults_are_the_ones_used() {
        let command = Args::augment_args(clap::Command::new("train"));
        let config = uwdepth_train::trainer::TrainConfig::default();
        let stated = [
            ("epochs", config.epochs.to_string()),
            ("batch_size", config.batch_size.to_string()),
            ("lr", config.lr0.to_string()),
            ("dropout", config.dropout_p.to_string()),
            ("max_priors", config.max_priors.to_string()),
            ("seed", config.seed.to_string()),
            ("keep_step_checkpoints", config.keep_step_checkpoints.to_string()),
            ("checkpoint_every", config.checkpoint_every_steps.to_string()),
            ("n_bins", uwdepth_model::udfnet::CHECKPOINT_BINS.to_string()),
            ("out", DEFAULT_RUN_DIR.to_string()),
        ];
        for (id, value) in stated {
            let arg = command.get_arguments().find(|a| a.get_id() == id).unwrap();
            let help = arg.get_help().unwrap().to_string();
            assert!(help.contains(&format!("[default: {value}")), "--{id}: {help}");
        }
        assert_eq!(config.input_size, (640, 480), "the --input-size help says 640x480");
        let range = command.get_arguments().find(|a| a.get_id() == "depth_factor_range").unwrap();
        let (lo, hi) = config.depth_factor_range;
        assert!(range.get_help().unwrap().to_string().contains(&format!("[default: {lo},{hi}")));
    }

    #[test]
    fn depth_factor_ranges_are_checked() {
        assert_eq!(parse_factor_range("0.5, 2"), Ok((0.5, 2.0)));
        for bad in ["2,0.5", "0,1", "-1,1", "1", "nan,1", "1,inf", "a,b"] {
            assert!(parse_factor_range(bad).is_err(), "{bad}");
        }
    }
}
