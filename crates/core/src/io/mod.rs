//! File I/O: RGB images, depth maps, sparse-prior CSVs, `.npy` arrays, and atomic writes.
//!
//! Every reader returns a [`CoreError`](crate::CoreError) naming the file and what is wrong with it; none panics
//! on corrupt, truncated or empty input. Every writer writes to a temporary file in the target folder, flushes
//! and fsyncs it, and renames it over the target, so a crash never leaves a half-written file.

pub mod atomic;
pub mod depth;
pub mod npy;
pub mod prior_csv;
pub mod rgb;

use std::path::Path;

/// Compression of written TIFF files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TiffCompression {
    /// LZW, as FLSea's files (RGB with the horizontal predictor).
    #[default]
    Lzw,
    /// Deflate at its fastest level: several times faster to write than LZW, and smaller.
    Deflate,
    /// No compression.
    None,
}

impl From<TiffCompression> for tiff::encoder::Compression {
    fn from(c: TiffCompression) -> Self {
        match c {
            TiffCompression::Lzw => Self::Lzw,
            TiffCompression::Deflate => Self::Deflate(tiff::encoder::DeflateLevel::Fast),
            TiffCompression::None => Self::Uncompressed,
        }
    }
}

use crate::error::{CoreError, Result};

/// Reads a whole file; an empty file is [`CoreError::Empty`].
pub(crate) fn read_nonempty(path: &Path) -> Result<Vec<u8>> {
    let bytes = std::fs::read(path).map_err(|e| CoreError::io(path, "read", e))?;
    if bytes.is_empty() {
        return Err(CoreError::Empty { path: path.to_path_buf() });
    }
    Ok(bytes)
}

/// The lower-case extension of `path`, or an empty string.
pub(crate) fn extension(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default()
}
