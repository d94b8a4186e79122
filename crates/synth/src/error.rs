//! Errors of the synthetic-data crate.

use std::path::PathBuf;

/// What can go wrong while building a scene or writing a sequence.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A parameter is outside its range.
    #[error("invalid {name} {value}: expected {expected}")]
    InvalidParameter {
        /// Which parameter.
        name: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: String,
    },
    /// The scene would need more memory than allowed.
    #[error("the {what} would need {needed_mb} MB, more than the {limit_mb} MB limit: {hint}")]
    TooLarge {
        /// What is too large.
        what: &'static str,
        /// Needed megabytes.
        needed_mb: usize,
        /// The limit.
        limit_mb: usize,
        /// How to make it fit.
        hint: &'static str,
    },
    /// Writing an output file or building an image failed.
    #[error(transparent)]
    Core(#[from] uwdepth_core::CoreError),
    /// Creating an output folder failed.
    #[error("cannot create folder {path}: {source}")]
    CreateDir {
        /// The folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A value could not be written as JSON.
    #[error("cannot serialise {what}: {reason}")]
    Serialise {
        /// The type.
        what: &'static str,
        /// The cause.
        reason: String,
    },
    /// Reading a file failed.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A pose file line is malformed.
    #[error("{path}, line {line}: {reason}")]
    BadPoseFile {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}
