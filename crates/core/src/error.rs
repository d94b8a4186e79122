//! The error type of the core crate: every variant names the file (or the operation) and what is wrong.

use std::path::PathBuf;

/// An error from reading, writing or validating images, depth maps and prior files.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// The file could not be opened, read or written.
    #[error("{}: {action} failed: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done ("open", "read", "write", "rename", ...).
        action: &'static str,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file exists but holds nothing.
    #[error("{}: file is empty", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// Encoding a file failed for a reason other than I/O (an I/O failure, a full disk included, is [`Io`]).
    ///
    /// [`Io`]: CoreError::Io
    #[error("{}: cannot encode {format}: {reason}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// The format.
        format: &'static str,
        /// What the encoder said.
        reason: String,
    },
    /// The file is not a valid file of its format (corrupt, truncated, wrong magic).
    #[error("{}: not a valid {format} file: {reason}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The format it was read as.
        format: &'static str,
        /// The decoder's message.
        reason: String,
    },
    /// The file is valid but holds a kind of data this reader does not accept (channels, bit depth, dtype).
    #[error("{}: unsupported {what}: found {found}, expected {expected}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What property is unsupported ("colour type", "dtype", "extension", ...).
        what: &'static str,
        /// What the file has.
        found: String,
        /// What is accepted.
        expected: String,
    },
    /// A line of a CSV file is malformed.
    #[error("{}: line {line}: {reason}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with that line.
        reason: String,
    },
    /// A buffer does not match the declared image size.
    #[error("size mismatch: {what} has {found} values, expected {expected}")]
    SizeMismatch {
        /// Which buffer.
        what: &'static str,
        /// Values present.
        found: usize,
        /// Values expected.
        expected: usize,
    },
    /// An image or grid size is not usable (zero, or too large for the operation).
    #[error("invalid size {width}x{height} for {what}")]
    InvalidSize {
        /// The operation or buffer.
        what: &'static str,
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
    },
    /// Camera intrinsics (a file or values) that cannot be used, or an image they do not fit.
    #[error("{source_name}: {reason}")]
    Camera {
        /// The intrinsics file, or what the values are for.
        source_name: String,
        /// What is wrong.
        reason: String,
    },
    /// A depth map has no valid pixel (every value is 0, negative or non-finite).
    #[error("{what}: no valid depth pixel (all values are 0, negative or non-finite)")]
    NoValidDepth {
        /// The depth map's origin (usually a file path).
        what: String,
    },
}

impl CoreError {
    /// An I/O error on `path` during `action`.
    pub fn io(path: impl Into<PathBuf>, action: &'static str, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), action, source }
    }

    /// A TIFF encoder's error: an I/O error (a full disk: "No space left on device") as [`CoreError::Io`], used
    /// to read "not a valid TIFF file".
    pub fn tiff_encode(path: &std::path::Path, e: tiff::TiffError) -> Self {
        match e {
            tiff::TiffError::IoError(source) => Self::io(path, "write", source),
            other => Self::Encode { path: path.to_path_buf(), format: "TIFF", reason: other.to_string() },
        }
    }

    /// A PNG encoder's error, as [`CoreError::tiff_encode`].
    pub fn png_encode(path: &std::path::Path, e: png::EncodingError) -> Self {
        match e {
            png::EncodingError::IoError(source) => Self::io(path, "write", source),
            other => Self::Encode { path: path.to_path_buf(), format: "PNG", reason: other.to_string() },
        }
    }

    /// A decode error on `path` read as `format`.
    pub fn decode(path: impl Into<PathBuf>, format: &'static str, reason: impl ToString) -> Self {
        Self::Decode { path: path.into(), format, reason: reason.to_string() }
    }
}

/// The result type of the core crate.
pub type Result<T, E = CoreError> = std::result::Result<T, E>;

#[cfg(test)]
mod encode_tests {
    use super::*;

    #[test]
    fn a_full_disk_while_encoding_is_an_io_error_not_an_invalid_file() {
        let path = std::path::Path::new("out/0000_s1.tif");
        let full = || std::io::Error::from(std::io::ErrorKind::StorageFull);
        let tiff = CoreError::tiff_encode(path, tiff::TiffError::IoError(full())).to_string();
        let png = CoreError::png_encode(path, png::EncodingError::IoError(full())).to_string();
        for text in [tiff, png] {
            assert!(text.starts_with("out/0000_s1.tif: write failed: "), "{text}");
            assert!(!text.contains("not a valid"), "{text}");
        }
    }
}
