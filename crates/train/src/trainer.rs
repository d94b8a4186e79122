//! The training loop (spec §5): epochs over shuffled batches with a fresh seeded prior subset and augmentation per
//! sample and epoch, `lr = lr0 · 0.9^epoch`, validation after every epoch, JSON-lines logs and atomic checkpoints.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};
use uwdepth_core::SparsePoint;
use uwdepth_core::io::atomic::{write_atomic_via_path, write_bytes_atomic};
use uwdepth_core::kill_points;
use uwdepth_core::rng::SplitMix64;
use uwdepth_data::augment::{Augmentation, DEPTH_FACTOR_RANGE};
use uwdepth_data::photometric::Photometric;
use uwdepth_data::prior_holes::{draw_holes, outside_holes};
use uwdepth_data::sample::{INPUT_HEIGHT, INPUT_WIDTH};
use uwdepth_data::{Sample, sample_seed};
use uwdepth_dense_priors::{DEFAULT_MAX_PRIORS, PriorMapConfig, prior_maps, select_priors};
use uwdepth_metrics::pooled::PooledEvaluation;
use uwdepth_model::transformer::TRAIN_DROPOUT;
use uwdepth_model::{Device, UdfNet};

use crate::TrainError;
use crate::batch::{TrainInput, batch_of, training_batch};
use crate::loss::{bin_centers, objective};
use crate::optim::{LEARNING_RATE, learning_rate, param_ids, reference_adamw, with_param_ids};
use crate::step::{StepLosses, StepOptions, train_step};

/// The reference's batch size.
pub const BATCH_SIZE: usize = 6;
/// The reference's number of epochs.
pub const EPOCHS: usize = 25;

/// What a run does; saved as `config.json` in the run folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Epochs to train (in total, counting resumed ones).
    pub epochs: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Learning rate of epoch 0 (decayed by 0.9 per epoch).
    pub lr0: f64,
    /// Re-create AdamW at every epoch, as the reference's train.py does (its moments restart each epoch). Off by
    /// default: the reset throws away the moment estimates, which looks unintended in the reference.
    pub reset_optimizer_each_epoch: bool,
    /// Train the RGB-only model: every prior is the all-zero null prior.
    pub null_priors: bool,
    /// Add the 0.02-weighted terms of the invalid pixels (train.py at HEAD; the e22 checkpoint was trained
    /// without them).
    pub inf_guidance: bool,
    /// Transformer dropout.
    pub dropout_p: f64,
    /// The reference's augmentations (ColorJitter, depth factor, horizontal flip; `uwdepth_data::augment`).
    pub augment: bool,
    /// Also the strong photometric augmentation (`uwdepth_data::photometric`; not in the reference), after the
    /// reference's, on its own seeded stream.
    #[serde(default)]
    pub photometric_augment: bool,
    /// The augmentation's depth factor on target and S1 is uniform in `[lo, hi)`; the reference's is
    /// [`DEPTH_FACTOR_RANGE`]. Wider, it hides the scene's scale from the image, so that it must come from the
    /// priors.
    #[serde(default = "reference_depth_factors")]
    pub depth_factor_range: (f32, f32),
    /// Remove the priors in random rectangles before the subset is drawn (`uwdepth_data::prior_holes`; not in
    /// the reference).
    #[serde(default)]
    pub prior_holes: bool,
    /// Priors per sample (a fresh seeded subset per epoch).
    pub max_priors: usize,
    /// Seed of shuffling and prior subsets.
    pub seed: u64,
    /// Also checkpoint every this many steps (0: only at the end of each epoch).
    pub checkpoint_every_steps: usize,
    /// Step checkpoints kept (the newest; a step checkpoint with its AdamW state is about 190 MB). Epoch
    /// checkpoints are all kept.
    pub keep_step_checkpoints: usize,
    /// Network input size (width, height); the target and prior grid are half of it. Recorded for resuming;
    /// the samples given to [`train`] must have been loaded at this size.
    #[serde(default = "reference_input_size")]
    pub input_size: (usize, usize),
    /// Where the training samples come from (recorded so that a resumed run reads the same data; `None` in run
    /// folders written before it was recorded).
    #[serde(default)]
    pub data: Option<DataSource>,
    /// Where the validation samples come from (`None`: no validation, or not recorded).
    #[serde(default)]
    pub validation: Option<DataSource>,
}

/// Where a run's samples come from, as recorded in `config.json`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DataSource {
    /// An index CSV.
    IndexCsv(PathBuf),
    /// An FLSea root folder and the split taken from it (`train`, `test` or `all`).
    Flsea {
        /// The root folder.
        root: PathBuf,
        /// The split.
        split: String,
    },
}

impl std::fmt::Display for DataSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::IndexCsv(path) => write!(f, "index CSV {}", path.display()),
            Self::Flsea { root, split } => write!(f, "FLSea {} (split {split})", root.display()),
        }
    }
}

fn reference_depth_factors() -> (f32, f32) {
    DEPTH_FACTOR_RANGE
}

fn reference_input_size() -> (usize, usize) {
    (INPUT_WIDTH, INPUT_HEIGHT)
}

/// Kill point ([`uwdepth_core::kill_points`]): a step has updated the weights in memory, nothing of it is written.
pub const KILL_STEP_UPDATED: &str = "train-step-updated";
/// Kill point: a step's log line is written, its checkpoint (if any) is not.
pub const KILL_STEP_LOGGED: &str = "train-step-logged";

/// Step checkpoints kept by default.
pub const KEEP_STEP_CHECKPOINTS: usize = 2;

impl Default for TrainConfig {
    /// The reference (spec §5): 25 epochs of batch 6, lr 1e-4 · 0.9^epoch, infguidance, dropout 0.1, 200 priors.
    fn default() -> Self {
        Self {
            epochs: EPOCHS,
            batch_size: BATCH_SIZE,
            lr0: LEARNING_RATE,
            reset_optimizer_each_epoch: false,
            null_priors: false,
            inf_guidance: true,
            dropout_p: TRAIN_DROPOUT,
            augment: true,
            photometric_augment: false,
            depth_factor_range: DEPTH_FACTOR_RANGE,
            prior_holes: false,
            max_priors: DEFAULT_MAX_PRIORS,
            seed: 0,
            checkpoint_every_steps: 0,
            keep_step_checkpoints: KEEP_STEP_CHECKPOINTS,
            input_size: reference_input_size(),
            data: None,
            validation: None,
        }
    }
}

/// A training sample: the loaded sample and every usable prior of its CSV (subsets are drawn per epoch).
#[derive(Clone, Debug)]
pub struct TrainSample {
    /// The sample (RGB, target; its prior maps are replaced per epoch).
    pub sample: Sample,
    /// Every usable prior, in file order.
    pub all_priors: Vec<SparsePoint>,
    /// Position in the data set (seeds its prior subsets).
    pub index: usize,
}

/// One line of `steps.jsonl`.
#[derive(Clone, Debug, Serialize)]
pub struct StepRecord {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Global step (1-based, counting resumed steps).
    pub step: usize,
    /// Learning rate.
    pub lr: f64,
    /// SILog term.
    pub silog: f64,
    /// Chamfer term.
    pub chamfer: f64,
    /// RMSE term.
    pub l2: f64,
    /// The objective.
    pub total: f64,
    /// Wall time of the step, seconds.
    pub seconds: f64,
}

/// One line of `epochs.jsonl`.
#[derive(Clone, Debug, Serialize)]
pub struct EpochRecord {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Learning rate.
    pub lr: f64,
    /// Mean over the epoch's steps of the training objective.
    pub train_objective: f64,
    /// Validation objective (no infguidance), mean over validation batches.
    pub val_objective: Option<f64>,
    /// Validation RMSE, test.py protocol (mean over batches), metres.
    pub val_rmse_m: Option<f64>,
    /// Validation MARE, test.py protocol.
    pub val_mare: Option<f64>,
}

/// Where a run stands; `state.json`, rewritten atomically after every checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Epochs fully done.
    pub epochs_done: usize,
    /// Steps done in total.
    pub steps_done: usize,
    /// Steps done in the unfinished epoch `epochs_done` (0 at an epoch boundary).
    pub steps_into_epoch: usize,
    /// Sum of the training objective over those steps (for the epoch's mean).
    pub epoch_objective_sum: f64,
    /// The checkpoint holding the weights of this state, relative to the run folder.
    pub checkpoint: String,
    /// The AdamW state (burnpack), relative to the run folder.
    pub optimizer: String,
    /// The ids of the model's parameters in traversal order, which key the AdamW state.
    pub param_ids: Vec<u64>,
}

/// File names inside a run folder.
pub mod files {
    /// The configuration.
    pub const CONFIG: &str = "config.json";
    /// The resume point.
    pub const STATE: &str = "state.json";
    /// Per-step log (JSON lines).
    pub const STEPS: &str = "steps.jsonl";
    /// Per-epoch log (JSON lines).
    pub const EPOCHS: &str = "epochs.jsonl";
    /// Checkpoints folder.
    pub const CHECKPOINTS: &str = "checkpoints";
    /// Training and validation curves (PNG), redrawn after every epoch.
    pub const CURVES: &str = "curves.png";
}

/// The points of the training curves, rebuilt from the logs on resume.
#[derive(Default)]
struct Curves {
    steps: Vec<(f64, f64)>,
    epoch_train: Vec<(f64, f64)>,
    epoch_val: Vec<(f64, f64)>,
}

impl Curves {
    /// The curves of the (already truncated) logs of a run folder.
    fn from_logs(run_dir: &Path) -> Self {
        let lines = |name: &str| -> Vec<serde_json::Value> {
            std::fs::read_to_string(run_dir.join(name))
                .unwrap_or_default()
                .lines()
                .filter_map(|l| serde_json::from_str(l).ok())
                .collect()
        };
        let num = |v: &serde_json::Value, k: &str| v.get(k).and_then(serde_json::Value::as_f64);
        let mut curves = Self::default();
        for v in lines(files::STEPS) {
            if let (Some(step), Some(total)) = (num(&v, "step"), num(&v, "total")) {
                curves.steps.push((step, total));
            }
        }
        for v in lines(files::EPOCHS) {
            let Some(epoch) = num(&v, "epoch") else { continue };
            if let Some(t) = num(&v, "train_objective") {
                curves.epoch_train.push((epoch, t));
            }
            if let Some(val) = num(&v, "val_objective") {
                curves.epoch_val.push((epoch, val));
            }
        }
        curves
    }

    fn draw(&self, run_dir: &Path) -> Result<(), TrainError> {
        let path = run_dir.join(files::CURVES);
        uwdepth_eval::plots::training_curves(&self.steps, &self.epoch_train, &self.epoch_val, &path)
            .map_err(|e| io_err(&path, e))
    }
}

/// Keeps the first `keep` lines of a JSON-lines log (a resumed run drops what came after its checkpoint).
fn truncate_log(path: &Path, keep: usize) -> Result<(), TrainError> {
    if !path.exists() {
        return Ok(());
    }
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    let kept: String = text.lines().take(keep).map(|l| format!("{l}\n")).collect();
    write_bytes_atomic(path, kept.as_bytes()).map_err(|e| io_err(path, e))
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io { path: path.to_path_buf(), reason: e.to_string() }
}

fn append_line(path: &Path, record: &impl Serialize) -> Result<(), TrainError> {
    let line = serde_json::to_string(record).map_err(|e| io_err(path, e))?;
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| io_err(path, e))?;
    writeln!(f, "{line}").map_err(|e| io_err(path, e))
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), TrainError> {
    let bytes = serde_json::to_vec_pretty(value).map_err(|e| io_err(path, e))?;
    write_bytes_atomic(path, &bytes).map_err(|e| io_err(path, e))
}

/// The state of a run folder, if it has one.
pub fn read_state(run_dir: &Path) -> Result<Option<RunState>, TrainError> {
    read_json_if_present(&run_dir.join(files::STATE))
}

/// The configuration a run folder was trained with (`config.json`), if it has one.
pub fn read_config(run_dir: &Path) -> Result<Option<TrainConfig>, TrainError> {
    read_json_if_present(&run_dir.join(files::CONFIG))
}

fn read_json_if_present<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Option<T>, TrainError> {
    if !path.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    serde_json::from_slice(&bytes).map(Some).map_err(|e| io_err(path, e))
}

/// The sample order of `epoch`: a seeded shuffle (Fisher–Yates).
fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng = SplitMix64::new(sample_seed(seed, epoch));
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.below(i as u64 + 1) as usize);
    }
    order
}

/// Where and how a run goes.
pub struct Run<'a> {
    /// The configuration.
    pub config: &'a TrainConfig,
    /// The run folder (logs, checkpoints, state).
    pub dir: &'a Path,
    /// Continue after this state (`None`: start at epoch 0).
    pub resume: Option<&'a RunState>,
    /// The autodiff device the model lives on.
    pub device: &'a Device,
}

/// The training samples of a run: held in memory (a slice of [`TrainSample`]) or read from disk when a step needs
/// them ([`crate::lazy::LazySamples`]), so that memory does not grow with the data set.
pub trait TrainSamples: Sync {
    /// How many samples.
    fn len(&self) -> usize;
    /// Whether there is none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Sample `i` (0-based in this set).
    fn sample(&self, i: usize) -> Result<TrainSample, TrainError>;
}

impl TrainSamples for [TrainSample] {
    fn len(&self) -> usize {
        <[TrainSample]>::len(self)
    }

    fn sample(&self, i: usize) -> Result<TrainSample, TrainError> {
        self.get(i).cloned().ok_or_else(|| TrainError::Input {
            what: "training",
            reason: format!("no sample {i} in a set of {}", self.len()),
        })
    }
}

/// An error unless `sample` was loaded at the configuration's input size.
fn check_loaded_size(sample: &Sample, config: &TrainConfig) -> Result<(), TrainError> {
    let (w, h) = (sample.rgb.width(), sample.rgb.height());
    if (w, h) != config.input_size {
        let (cw, ch) = config.input_size;
        return Err(TrainError::Input {
            what: "training",
            reason: format!(
                "sample {} was loaded at {w}x{h}, the configuration's input size is {cw}x{ch}",
                sample.stem
            ),
        });
    }
    Ok(())
}

/// The network inputs of the samples `chunk` in `epoch`: loaded, given their prior subset of the epoch, augmented.
fn load_batch<S: TrainSamples + ?Sized>(
    set: &S,
    chunk: &[usize],
    config: &TrainConfig,
    epoch: usize,
) -> Result<Vec<TrainInput>, TrainError> {
    chunk
        .iter()
        .map(|&i| {
            let mut sample = set.sample(i)?;
            check_loaded_size(&sample.sample, config)?;
            refresh_priors(&mut sample, config, epoch)?;
            training_input(&sample, config, epoch)
        })
        .collect()
}

/// Trains `model` (loaded for training on an autodiff device) and returns it. `on_step` sees every step (for a
/// progress bar). The next batch is loaded on another thread while a step runs. Checkpoints and logs go to the
/// run folder; with a resume state the run continues after it.
pub fn train<S: TrainSamples + ?Sized, V: TrainSamples + ?Sized>(
    mut model: UdfNet,
    train_set: &S,
    val_set: &V,
    run: &Run,
    mut on_step: impl FnMut(&StepRecord),
) -> Result<UdfNet, TrainError> {
    let (config, run_dir, resume, device) = (run.config, run.dir, run.resume, run.device);
    if config.batch_size == 0 || train_set.is_empty() {
        return Err(TrainError::Input { what: "training", reason: "need at least one sample and batch size 1".into() });
    }
    let ckpt_dir = run_dir.join(files::CHECKPOINTS);
    std::fs::create_dir_all(&ckpt_dir).map_err(|e| io_err(&ckpt_dir, e))?;
    write_json(&run_dir.join(files::CONFIG), config)?;
    let mut optim: ModuleOptimizer = reference_adamw();
    let (first_epoch, mut step, mut skip, mut resumed_sum) = match resume {
        None => {
            // A new run starts its logs afresh (a run killed before its first checkpoint left lines behind).
            truncate_log(&run_dir.join(files::STEPS), 0)?;
            truncate_log(&run_dir.join(files::EPOCHS), 0)?;
            (0, 0, 0, 0.0)
        }
        Some(state) => {
            model = with_param_ids(model, &state.param_ids).ok_or_else(|| TrainError::Input {
                what: "resume",
                reason: format!("{}: the checkpoint does not match the run's parameters", state.checkpoint),
            })?;
            let path = run_dir.join(&state.optimizer);
            optim = optim.load(&path).map_err(|e| io_err(&path, format!("{e:?}")))?;
            truncate_log(&run_dir.join(files::STEPS), state.steps_done)?;
            truncate_log(&run_dir.join(files::EPOCHS), state.epochs_done)?;
            (state.epochs_done, state.steps_done, state.steps_into_epoch, state.epoch_objective_sum)
        }
    };
    let mut curves = Curves::from_logs(run_dir);
    for epoch in first_epoch..config.epochs {
        let lr = learning_rate(config.lr0, epoch);
        if config.reset_optimizer_each_epoch && skip == 0 {
            optim = reference_adamw();
        }
        let order = epoch_order(train_set.len(), config.seed, epoch);
        let options = StepOptions { lr, inf_guidance: config.inf_guidance, dropout_p: config.dropout_p };
        let mut sum = std::mem::take(&mut resumed_sum);
        let mut steps_in_epoch = std::mem::take(&mut skip);
        let chunks: Vec<&[usize]> = order.chunks(config.batch_size).skip(steps_in_epoch).collect();
        let mut prefetched: Option<Vec<TrainInput>> = None;
        for (k, chunk) in chunks.iter().enumerate() {
            let inputs = match prefetched.take() {
                Some(inputs) => inputs,
                None => load_batch(train_set, chunk, config, epoch)?,
            };
            let batch = batch_of(&inputs, device)?;
            drop(inputs);
            let start = Instant::now();
            // Dropout draws from the device's generator: seeding it per step makes a resumed run repeat the
            // uninterrupted one.
            device.seed(sample_seed(config.seed, step));
            let (stepped, next_batch) = std::thread::scope(|scope| {
                let loader = chunks.get(k + 1).map(|next| scope.spawn(|| load_batch(train_set, next, config, epoch)));
                let stepped = train_step(model, &mut optim, &batch, options);
                (stepped, loader.map(|l| l.join()))
            });
            prefetched = match next_batch {
                Some(Ok(loaded)) => Some(loaded?),
                Some(Err(_)) => {
                    return Err(TrainError::Input {
                        what: "training",
                        reason: "the sample loader thread panicked".into(),
                    });
                }
                None => None,
            };
            let (next, losses): (UdfNet, StepLosses) = stepped?;
            model = next;
            kill_points::reached(KILL_STEP_UPDATED);
            step += 1;
            steps_in_epoch += 1;
            sum += losses.total;
            let record = StepRecord {
                epoch,
                step,
                lr,
                silog: losses.silog,
                chamfer: losses.chamfer,
                l2: losses.l2,
                total: losses.total,
                seconds: start.elapsed().as_secs_f64(),
            };
            append_line(&run_dir.join(files::STEPS), &record)?;
            kill_points::reached(KILL_STEP_LOGGED);
            curves.steps.push((step as f64, losses.total));
            on_step(&record);
            if config.checkpoint_every_steps > 0 && step % config.checkpoint_every_steps == 0 {
                let at = Progress { epochs_done: epoch, steps_done: step, steps_into_epoch: steps_in_epoch, sum };
                checkpoint(&model, &optim, run_dir, &format!("step_{step:07}"), at)?;
                prune_step_checkpoints(&ckpt_dir, config.keep_step_checkpoints.max(1))?;
            }
        }
        let val = validate(&model, val_set, config, device)?;
        let record = EpochRecord {
            epoch,
            lr,
            train_objective: sum / steps_in_epoch.max(1) as f64,
            val_objective: val.objective,
            val_rmse_m: val.rmse_m,
            val_mare: val.mare,
        };
        append_line(&run_dir.join(files::EPOCHS), &record)?;
        curves.epoch_train.push((epoch as f64, record.train_objective));
        if let Some(v) = record.val_objective {
            curves.epoch_val.push((epoch as f64, v));
        }
        curves.draw(run_dir)?;
        let at = Progress { epochs_done: epoch + 1, steps_done: step, steps_into_epoch: 0, sum: 0.0 };
        checkpoint(&model, &optim, run_dir, &format!("epoch_{epoch:03}"), at)?;
    }
    Ok(model)
}

/// Where a checkpoint is taken.
struct Progress {
    epochs_done: usize,
    steps_done: usize,
    steps_into_epoch: usize,
    sum: f64,
}

/// Writes `checkpoints/<name>.safetensors` (+ config JSON) and `checkpoints/<name>.optim.bpk` (the AdamW state),
/// then points `state.json` at them. Every write is atomic, and the state moves only once both files are
/// complete, so a kill at any moment leaves the previous state and its files intact.
fn checkpoint(
    model: &UdfNet,
    optim: &ModuleOptimizer,
    run_dir: &Path,
    name: &str,
    at: Progress,
) -> Result<(), TrainError> {
    let checkpoint = format!("{}/{name}.safetensors", files::CHECKPOINTS);
    model.save(&run_dir.join(&checkpoint))?;
    let optimizer = format!("{}/{name}.optim.bpk", files::CHECKPOINTS);
    let optim_path = run_dir.join(&optimizer);
    write_atomic_via_path(&optim_path, |tmp| optim.save(tmp).map_err(|e| format!("{e:?}")))
        .map_err(|e| io_err(&optim_path, e))?;
    let state = RunState {
        epochs_done: at.epochs_done,
        steps_done: at.steps_done,
        steps_into_epoch: at.steps_into_epoch,
        epoch_objective_sum: at.sum,
        checkpoint,
        optimizer,
        param_ids: param_ids(model),
    };
    write_json(&run_dir.join(files::STATE), &state)
}

/// Deletes the files of all but the newest `keep` step checkpoints (`step_NNNNNNN.*`) in `dir`. Called after
/// `state.json` points at the newest, so the state's files are never deleted.
fn prune_step_checkpoints(dir: &Path, keep: usize) -> Result<(), TrainError> {
    let entries = std::fs::read_dir(dir).map_err(|e| io_err(dir, e))?;
    let mut files: Vec<(u64, PathBuf)> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| {
            let name = p.file_name()?.to_str()?.to_string();
            let step = name.strip_prefix("step_")?.split('.').next()?.parse::<u64>().ok()?;
            Some((step, p))
        })
        .collect();
    let mut steps: Vec<u64> = files.iter().map(|(s, _)| *s).collect();
    steps.sort_unstable();
    steps.dedup();
    let Some(&oldest_kept) = steps.len().checked_sub(keep.max(1)).map_or(steps.first(), |i| steps.get(i)) else {
        return Ok(());
    };
    files.retain(|(s, _)| *s < oldest_kept);
    for (_, path) in files {
        std::fs::remove_file(&path).map_err(|e| io_err(&path, e))?;
    }
    Ok(())
}

/// The checkpoint path of a state.
pub fn checkpoint_path(run_dir: &Path, state: &RunState) -> PathBuf {
    run_dir.join(&state.checkpoint)
}

/// Salt of the augmentation streams, so they are independent of the shuffle and prior-subset streams.
const AUGMENT_STREAM: u64 = 0x9E37_79B9_7F4A_7C15;

/// Salt of the prior holes' streams.
const PRIOR_HOLE_STREAM: u64 = 0x94D0_49BB_1331_11EB;

/// Salt of the photometric augmentation's streams.
const PHOTOMETRIC_STREAM: u64 = 0xD1B5_4A32_D192_ED03;

/// The random stream of sample `index` in `epoch` for one augmentation, `salt` telling the augmentations apart.
fn sample_rng(config: &TrainConfig, salt: u64, epoch: usize, index: usize) -> SplitMix64 {
    SplitMix64::new(sample_seed(config.seed ^ salt.wrapping_mul(epoch as u64 + 1), index))
}

/// A sample's network input in `epoch`: augmented (seeded by seed, epoch and sample) unless switched off.
fn training_input(s: &TrainSample, config: &TrainConfig, epoch: usize) -> Result<TrainInput, TrainError> {
    let mut input = TrainInput::of(&s.sample)?;
    if config.augment {
        let mut rng = sample_rng(config, AUGMENT_STREAM, epoch, s.index);
        Augmentation::draw_with_depth_factors(&mut rng, config.depth_factor_range).apply(
            &mut input.rgb,
            &mut input.target,
            &mut input.prior,
        );
    }
    if config.photometric_augment {
        Photometric::draw(&mut sample_rng(config, PHOTOMETRIC_STREAM, epoch, s.index)).apply(&mut input.rgb);
    }
    Ok(input)
}

/// Draws the sample's prior subset for `epoch` (or the null prior; with prior holes, from the priors outside
/// them) and rebuilds its maps.
fn refresh_priors(s: &mut TrainSample, config: &TrainConfig, epoch: usize) -> Result<(), TrainError> {
    let grid = PriorMapConfig::scaled(s.sample.prior_maps.s1_depth_m.width(), s.sample.prior_maps.s1_depth_m.height());
    let points = if config.null_priors {
        Vec::new()
    } else {
        let outside;
        let pool = if config.prior_holes {
            let holes = draw_holes(&mut sample_rng(config, PRIOR_HOLE_STREAM, epoch, s.index), grid.height, grid.width);
            outside = outside_holes(&s.all_priors, &holes);
            &outside
        } else {
            &s.all_priors
        };
        select_priors(pool, config.max_priors, sample_seed(config.seed ^ (epoch as u64 + 1), s.index))
    };
    s.sample.prior_maps = prior_maps(&points, &grid)
        .map_err(|e| TrainError::Input { what: "prior maps", reason: format!("{}: {e}", s.sample.stem) })?;
    Ok(())
}

/// Validation numbers of one epoch.
#[derive(Clone, Copy, Debug, Default)]
struct Validation {
    objective: Option<f64>,
    rmse_m: Option<f64>,
    mare: Option<f64>,
}

fn values(t: Tensor<4>) -> Result<Vec<f32>, TrainError> {
    t.into_data().try_into_vec::<f32>().map_err(|e| TrainError::Input { what: "validation", reason: format!("{e:?}") })
}

/// Validation: the objective without infguidance and the test.py metrics, eval mode, over `val_set` read a batch at
/// a time (validation sets are not held in memory either).
fn validate<V: TrainSamples + ?Sized>(
    model: &UdfNet,
    val_set: &V,
    config: &TrainConfig,
    device: &Device,
) -> Result<Validation, TrainError> {
    if val_set.is_empty() {
        return Ok(Validation::default());
    }
    // Off the autodiff device: forward passes there record a graph that is only freed by a backward pass, about
    // 190 MB per 256x224 batch of 2 (a run with 80 validation frames peaked at 8.7 GB). `valid` also puts the
    // model in evaluation mode, as `forward` runs it.
    let model = model.valid();
    let device = device.clone().inner();
    let mut eval = PooledEvaluation::new(&[None]);
    let (mut sum, mut n) = (0.0, 0usize);
    for start in (0..val_set.len()).step_by(config.batch_size) {
        let end = (start + config.batch_size).min(val_set.len());
        let chunk = (start..end).map(|i| val_set.sample(i).map(|t| t.sample)).collect::<Result<Vec<Sample>, _>>()?;
        for sample in &chunk {
            check_loaded_size(sample, config)?;
        }
        let batch = training_batch(&chunk, &device)?;
        let out = model.forward(batch.rgb, batch.prior)?;
        let depth = out.depth_m.detach();
        let centers = bin_centers(&out.bin_edges_m.detach());
        let obj = objective(&depth, &batch.target_m, &centers, &batch.mask, false)?;
        sum += f64::from(obj.total.into_scalar::<f32>());
        n += 1;
        let mask: Vec<bool> = chunk
            .iter()
            .flat_map(|s| s.target.as_ref().map(|t| t.mask.as_slice().to_vec()).unwrap_or_default())
            .collect();
        eval.add_batch(&values(depth)?, &values(batch.target_m)?, &mask)
            .map_err(|e| TrainError::Input { what: "validation", reason: e.to_string() })?;
    }
    let full = eval.results().next().map(|(_, r)| (r.rmse_lin().mean, r.mare().mean));
    Ok(Validation { objective: Some(sum / n as f64), rmse_m: full.map(|f| f.0), mare: full.map(|f| f.1) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_newest_step_checkpoints_are_kept() {
        let dir = uwdepth_testkit::ScratchDir::new("prune");
        for step in [1, 2, 3, 10] {
            for ext in ["safetensors", "json", "optim.bpk"] {
                std::fs::write(dir.join(format!("step_{step:07}.{ext}")), b"x").unwrap();
            }
        }
        std::fs::write(dir.join("epoch_000.safetensors"), b"x").unwrap();
        prune_step_checkpoints(&dir, 2).unwrap();
        let mut left: Vec<String> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        left.sort();
        assert_eq!(left.len(), 7, "{left:?}");
        assert!(left.iter().all(|n| n.starts_with("epoch_") || n.contains("0000003") || n.contains("0000010")));
    }
}
