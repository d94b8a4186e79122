//! Resizes that reproduce the reference's libraries bit for bit.
//!
//! * [`pillow`]: Pillow's `BICUBIC` for the network's RGB input (968x608 → 640x480, spec §2.2) and Pillow's
//!   `NEAREST` for the depth target (→ 320x240, spec §2.3).
//! * [`opencv`]: OpenCV's `INTER_LINEAR` (RGB → 640x480) and `INTER_NEAREST` (depth → 320x240), which the
//!   feature extractor uses (spec §6).
//!
//! The two "nearest" variants pick different source pixels (Pillow: accumulated `(i + 0.5) * s`,
//! OpenCV: `floor(i * s)`), so they are not interchangeable.

pub mod opencv;
pub mod pillow;

use crate::error::{CoreError, Result};

/// Rejects a zero-sized target.
fn check_target(what: &'static str, width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(CoreError::InvalidSize { what, width, height });
    }
    Ok(())
}
