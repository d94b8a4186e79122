//! Errors of the model crate.

use std::path::PathBuf;

/// An error loading weights or running the model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The weights file could not be read or parsed.
    #[error("{}: cannot read weights: {reason}", path.display())]
    Read {
        /// The weights file.
        path: PathBuf,
        /// The reader's message.
        reason: String,
    },
    /// The file is readable but is not a UDFNet checkpoint (keys or shapes do not match).
    #[error("{}: not a UDFNet checkpoint: {reason}", path.display())]
    Architecture {
        /// The weights file.
        path: PathBuf,
        /// What does not match.
        reason: String,
    },
    /// An input tensor has a size the network cannot take.
    #[error("invalid input: {0}")]
    Input(String),
    /// The model cannot be saved: it was loaded for inference on the CPU, which keeps some weights only in the
    /// kernels' packed and transformed form.
    #[error("cannot export the model: {0}")]
    NotExportable(String),
    /// Writing a checkpoint failed.
    #[error("{}: cannot write: {reason}", path.display())]
    Write {
        /// The target file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

/// The result type of the model crate.
pub type Result<T, E = ModelError> = std::result::Result<T, E>;
