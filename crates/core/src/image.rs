//! In-memory images: interleaved 8-bit RGB, and single-channel grids (depth in metres, masks).
//!
//! Pixel coordinates are `(row, col)` with `row` in `0..height` (top to bottom) and `col` in `0..width`
//! (left to right); buffers are row-major, so pixel `(row, col)` is at `row * width + col`.

use crate::error::{CoreError, Result};

/// Number of interleaved channels of an [`RgbImage`].
pub const RGB_CHANNELS: usize = 3;

/// An 8-bit RGB image, interleaved `R, G, B` per pixel, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl RgbImage {
    /// Wraps an interleaved buffer of `width * height * 3` bytes.
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Result<Self> {
        check_size("RGB image", width, height)?;
        let expected = width * height * RGB_CHANNELS;
        if data.len() != expected {
            return Err(CoreError::SizeMismatch { what: "RGB buffer", found: data.len(), expected });
        }
        Ok(Self { width, height, data })
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The interleaved bytes (`height * width * 3`, HWC order).
    pub fn as_raw(&self) -> &[u8] {
        &self.data
    }

    /// Consumes the image, returning its interleaved bytes.
    pub fn into_raw(self) -> Vec<u8> {
        self.data
    }

    /// The `[r, g, b]` value at `(row, col)`; `None` outside the image.
    pub fn pixel(&self, row: usize, col: usize) -> Option<[u8; 3]> {
        if row >= self.height || col >= self.width {
            return None;
        }
        let i = (row * self.width + col) * RGB_CHANNELS;
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }
}

/// 8-bit RGB to [0, 1] (`IntPILToTensor`, spec §2.2: no mean/std).
pub const RGB_SCALE: f32 = 255.0;

/// RGB as three planes of `f32` in [0, 1]: the network's input layout (CHW), and what augmentations work on.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbPlanes {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// `3 · height · width` values: R plane, G plane, B plane, each row-major.
    pub data: Vec<f32>,
}

impl RgbPlanes {
    /// `v / 255` per channel, as the reference builds the network input.
    pub fn from_u8(image: &RgbImage) -> Self {
        let raw = image.as_raw();
        let mut data = Vec::with_capacity(raw.len());
        for c in 0..RGB_CHANNELS {
            data.extend(raw.iter().skip(c).step_by(RGB_CHANNELS).map(|&v| f32::from(v) / RGB_SCALE));
        }
        Self { width: image.width(), height: image.height(), data }
    }
}

/// A single-channel row-major grid of values.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

/// A depth map in metres along the optical axis; 0, negative and non-finite values mean "invalid".
pub type DepthMap = Grid<f32>;

/// A per-pixel boolean mask (`true` = valid).
pub type Mask = Grid<bool>;

impl<T: Copy> Grid<T> {
    /// Wraps a row-major buffer of `width * height` values.
    pub fn new(width: usize, height: usize, data: Vec<T>) -> Result<Self> {
        check_size("grid", width, height)?;
        let expected = width * height;
        if data.len() != expected {
            return Err(CoreError::SizeMismatch { what: "grid buffer", found: data.len(), expected });
        }
        Ok(Self { width, height, data })
    }

    /// A grid with every value equal to `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Result<Self> {
        Self::new(width, height, vec![value; width * height])
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The row-major values.
    pub fn as_slice(&self) -> &[T] {
        &self.data
    }

    /// The row-major values, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consumes the grid, returning its row-major values.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The value at `(row, col)`; `None` outside the grid.
    pub fn get(&self, row: usize, col: usize) -> Option<T> {
        (row < self.height && col < self.width).then(|| self.data[row * self.width + col])
    }

    /// A grid of the same size with `f` applied to every value.
    pub fn map<U: Copy>(&self, f: impl Fn(T) -> U) -> Grid<U> {
        Grid { width: self.width, height: self.height, data: self.data.iter().map(|&v| f(v)).collect() }
    }
}

impl Grid<f32> {
    /// `(min, max)` over all values, ignoring NaN; `(inf, -inf)` when every value is NaN.
    pub fn value_range(&self) -> (f32, f32) {
        self.data.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
    }
}

/// Rejects empty sizes.
pub(crate) fn check_size(what: &'static str, width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(CoreError::InvalidSize { what, width, height });
    }
    Ok(())
}
