//! Errors of uwdepth-rerun.

use std::path::PathBuf;

/// What went wrong writing a recording.
#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    /// The Rerun SDK refused to create, log to or flush the recording.
    #[error("{path}: {what}: {reason}")]
    Sdk {
        /// The recording's target path.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The SDK's error.
        reason: String,
    },
    /// A frame that cannot be logged as given (sizes that do not agree).
    #[error("{path}: frame {frame}: {reason}")]
    Frame {
        /// The recording's target path.
        path: PathBuf,
        /// The frame's name.
        frame: String,
        /// What is wrong.
        reason: String,
    },
    /// Renaming or syncing the file.
    #[error(transparent)]
    Core(#[from] uwdepth_core::CoreError),
}

/// Result of uwdepth-rerun.
pub type Result<T> = std::result::Result<T, RerunError>;
