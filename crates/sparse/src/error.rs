//! Errors of the sparse-prior crate.

/// What can go wrong while extracting sparse priors.
#[derive(Debug, thiserror::Error)]
pub enum SparseError {
    /// Reading or decoding a file failed (the inner error names the file).
    #[error(transparent)]
    Core(#[from] uwdepth_core::CoreError),
    /// A depth map does not fit its image.
    #[error(transparent)]
    Data(#[from] uwdepth_data::DataError),
    /// The SIFT detector refused its input.
    #[error("SIFT on a {width}x{height} patch failed: {reason}")]
    Sift {
        /// Patch width.
        width: usize,
        /// Patch height.
        height: usize,
        /// The detector's message.
        reason: String,
    },
    /// Two inputs that must agree do not.
    #[error("{what}: {found}, expected {expected}")]
    Mismatch {
        /// What disagrees.
        what: &'static str,
        /// What was found.
        found: String,
        /// What was expected.
        expected: String,
    },
    /// The two images of a stereo pair are not a rectified LEFT RIGHT pair.
    #[error("not a rectified LEFT RIGHT stereo pair: {reason}")]
    StereoPair {
        /// What the matches showed.
        reason: String,
    },
    /// An image does not have the size its camera or its stereo partner has.
    #[error("{0}")]
    ImageSize(String),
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
}
