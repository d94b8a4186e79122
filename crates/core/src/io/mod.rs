//! File I/O: RGB images, depth maps, sparse-prior CSVs, `.npy` arrays, PLY point clouds, and atomic writes.
//!
//! Every reader returns a [`CoreError`](crate::CoreError) naming the file and what is wrong with it; none panics
//! on corrupt, truncated or empty input. Every writer writes to a temporary file in the target folder, flushes
//! and fsyncs it, and renames it over the target, so a crash never leaves a half-written file.

pub mod atomic;
pub mod depth;
pub mod map_points;
pub mod npy;
pub mod ply;
pub mod prior_csv;
pub mod rgb;
pub mod text;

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

/// The most pixels an image or depth file may declare (100 megapixels: a 12000x8000 frame, 300 MB as RGB).
/// Readers check the header against it before they allocate, so a few bytes of header claiming a huge image
/// give an error instead of an allocation failure.
pub const MAX_IMAGE_PIXELS: u64 = 100_000_000;

/// An error unless `width x height` (from `path`'s `format` header) is non-empty and at most
/// [`MAX_IMAGE_PIXELS`].
pub(crate) fn check_pixels(path: &Path, format: &'static str, width: u64, height: u64) -> Result<()> {
    let pixels = width.saturating_mul(height);
    if pixels == 0 || pixels > MAX_IMAGE_PIXELS {
        return Err(CoreError::decode(
            path,
            format,
            format!("the header declares {width}x{height} pixels (allowed: 1 to {MAX_IMAGE_PIXELS})"),
        ));
    }
    Ok(())
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pixel_limit_is_100_megapixels() {
        let path = Path::new("frame.png");
        assert!(check_pixels(path, "PNG", 10_000, 10_000).is_ok());
        assert!(check_pixels(path, "PNG", 1, 1).is_ok());
        for (w, h) in [(10_001, 10_000), (0, 5), (u64::MAX, u64::MAX)] {
            let err = check_pixels(path, "PNG", w, h).unwrap_err().to_string();
            assert!(err.contains("frame.png") && err.contains(&format!("{w}x{h}")), "{err}");
        }
    }
}
