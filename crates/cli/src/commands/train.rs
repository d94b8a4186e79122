//! `uwdepth train`: trains or fine-tunes UDFNet as the authors' train.py does (spec §3–§5).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use uwdepth_data::{LoadOptions, Sample, load_sample, load_sample_full};
use uwdepth_model::UdfNet;
use uwdepth_train::trainer::{
    BATCH_SIZE, EPOCHS, Run, TrainConfig, TrainSample, checkpoint_path, files, read_state, train,
};

use crate::compute::{ComputeArgs, load_model};
use crate::input::DatasetArgs;
use crate::progress;

/// Arguments of `uwdepth train`.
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
    /// Bins of a freshly initialised model (--encoder, --from-scratch).
    #[arg(long, default_value_t = uwdepth_model::udfnet::CHECKPOINT_BINS)]
    n_bins: usize,
    /// Run folder: config.json, state.json, steps.jsonl, epochs.jsonl, checkpoints/.
    #[arg(long, default_value = "out/train")]
    out: PathBuf,
    /// Continue the run in DIR from its last complete checkpoint (weights, AdamW state, position).
    #[arg(long, value_name = "DIR", conflicts_with = "weights")]
    resume: Option<PathBuf>,
    /// Epochs in total.
    #[arg(long, default_value_t = EPOCHS)]
    epochs: usize,
    /// Samples per step.
    #[arg(long, default_value_t = BATCH_SIZE, value_parser = crate::counts::parse_count)]
    batch_size: usize,
    /// Learning rate of epoch 0 (× 0.9 per epoch).
    #[arg(long, allow_negative_numbers = true, default_value_t = uwdepth_train::optim::LEARNING_RATE)]
    lr: f64,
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
    /// Transformer dropout.
    #[arg(long, allow_negative_numbers = true, default_value_t = uwdepth_model::transformer::TRAIN_DROPOUT)]
    dropout: f64,
    /// Priors per sample (a fresh seeded subset every epoch).
    #[arg(long, default_value_t = uwdepth_dense_priors::DEFAULT_MAX_PRIORS, value_parser = crate::counts::parse_count)]
    max_priors: usize,
    /// Seed of shuffling and prior subsets.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Network input size WIDTHxHEIGHT (default 640x480, the reference's; the target and prior grid are half of
    /// it). Both must be multiples of 32.
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    input_size: Option<(usize, usize)>,
    /// Also checkpoint every N steps.
    #[arg(long, default_value_t = 0)]
    checkpoint_every: usize,
    /// Step checkpoints kept (the newest); each is about 190 MB with its AdamW state.
    #[arg(long, default_value_t = uwdepth_train::trainer::KEEP_STEP_CHECKPOINTS)]
    keep_step_checkpoints: usize,
    #[command(flatten)]
    compute: ComputeArgs,
}

pub fn run(args: &Args) -> Result<()> {
    let config = TrainConfig {
        epochs: args.epochs,
        batch_size: args.batch_size,
        lr0: args.lr,
        reset_optimizer_each_epoch: args.reset_optimizer_each_epoch,
        null_priors: args.null_priors,
        inf_guidance: !args.no_inf_guidance,
        dropout_p: args.dropout,
        augment: !args.no_augment,
        max_priors: args.max_priors,
        seed: args.seed,
        checkpoint_every_steps: args.checkpoint_every,
        keep_step_checkpoints: args.keep_step_checkpoints,
    };
    let run_dir = args.resume.clone().unwrap_or_else(|| args.out.clone());
    let state = match &args.resume {
        Some(dir) => {
            Some(read_state(dir)?.with_context(|| format!("{}: no {} to resume from", dir.display(), files::STATE))?)
        }
        None => None,
    };
    let device = args.compute.device()?.autodiff();
    let model = match (&state, &args.weights) {
        (Some(s), _) => load_model(&checkpoint_path(&run_dir, s), &device, true)?,
        (None, Some(w)) => load_model(w, &device, true)?,
        (None, None) if args.encoder.is_some() || args.from_scratch => {
            UdfNet::init_for_training(args.encoder.as_deref(), args.n_bins, args.seed, &device)
                .context("initialising the model")?
                .0
        }
        (None, None) => bail!(
            "give --weights (a UDFNet checkpoint to fine-tune), --encoder (a torchvision mobilenet_v2 .pth), \
             --from-scratch, or --resume DIR"
        ),
    };

    let mut options = LoadOptions { max_priors: args.max_priors, seed: args.seed, ..LoadOptions::default() };
    if let Some((w, h)) = args.input_size {
        options.input_size = (w, h);
        options.prior.width = w / 2;
        options.prior.height = h / 2;
    }
    if args.data.flsea.is_some() && args.data.split() == crate::input::SplitArg::All {
        eprintln!(
            "warning: training on every FLSea location, the test locations (u_canyon, sub_pier) included; \
             --split train is the paper's split"
        );
    }
    let index = args.data.load_unchecked()?;
    let mut train_set = Vec::new();
    let mut skipped = 0usize;
    let bar = progress::bar(index.samples.len(), "load");
    for (i, files) in index.samples.iter().enumerate() {
        let loaded = load_sample_full(files, i, &options).map_err(anyhow::Error::from).and_then(|full| {
            if full.sample.target.is_none() {
                bail!("no ground truth");
            }
            Ok(TrainSample { sample: full.sample, all_priors: full.all_priors, index: i })
        });
        match loaded {
            Ok(s) => train_set.push(s),
            Err(e) => {
                skipped += 1;
                progress::warn(&bar, &format!("{}: skipped: {e:#}", files.stem()));
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let val_set = load_validation(args, &options)?;
    println!(
        "training on {} sample(s) ({skipped} skipped), validating on {}; run folder {}",
        train_set.len(),
        val_set.len(),
        run_dir.display()
    );
    let steps_per_epoch = train_set.len().div_ceil(args.batch_size);
    let done = state.as_ref().map_or(0, |s| s.epochs_done);
    let total_steps = steps_per_epoch * args.epochs.saturating_sub(done);
    let bar = progress::bar(total_steps, "train");
    let run = Run { config: &config, dir: &run_dir, resume: state.as_ref(), device: &device };
    train(model, &mut train_set, &val_set, &run, |r| {
        bar.set_message(format!("epoch {} loss {:.4}", r.epoch, r.total));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    println!("done: {} epoch(s); checkpoints in {}", args.epochs, run_dir.join(files::CHECKPOINTS).display());
    Ok(())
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

fn load_validation(args: &Args, options: &LoadOptions) -> Result<Vec<Sample>> {
    let index = match (&args.val_dataset, &args.data.flsea) {
        (Some(csv), _) => {
            uwdepth_data::index::read_index_csv(csv).with_context(|| format!("reading {}", csv.display()))?
        }
        (None, Some(root)) => uwdepth_data::flsea::read_flsea(root, uwdepth_data::flsea::Split::Test)?,
        (None, None) => return Ok(Vec::new()),
    };
    let mut set = Vec::new();
    for (i, files) in index.samples.iter().enumerate() {
        match load_sample(files, i, options) {
            Ok(s) if s.target.is_some() => set.push(s),
            Ok(_) => eprintln!("warning: validation {}: no ground truth, skipped", files.stem()),
            Err(e) => eprintln!("warning: validation {}: skipped: {e:#}", files.stem()),
        }
    }
    Ok(set)
}
