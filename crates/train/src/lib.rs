//! # uwdepth-train
//!
//! Training UDFNet as the authors' `train.py` does (spec §3–§5), on burn with autodiff (`Device::autodiff()`).
//!
//! * [`loss`]: SILog, RMSE, scale-invariant Chamfer, MARE and the train/validation objectives, differentiable,
//!   matching the reference's values and gradients (`losses.safetensors`).
//! * [`optim`]: the reference's AdamW and learning-rate schedule.
//! * [`step`]: one training step (train-mode forward, objective, backward, AdamW, BatchNorm statistics).
//! * [`trainer`]: the loop: epochs, fresh prior subsets, validation, logs, atomic checkpoints, resume.
//!
//! Together with `UdfNet::forward_train` they reproduce one reference training step (`train_step.safetensors`):
//! the objective, the gradients and the weights after the step.

pub mod batch;
pub mod lazy;
pub mod loss;
pub mod optim;
pub mod step;
pub mod trainer;

/// A training error.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Inputs of a loss do not fit together.
    #[error("{what}: {reason}")]
    Input {
        /// Which computation.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A run file could not be written or read.
    #[error("{}: {reason}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The model failed.
    #[error(transparent)]
    Model(#[from] uwdepth_model::ModelError),
}
