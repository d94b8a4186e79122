//! An RGB pixel buffer that plotters draws into (text, axes) and that images are copied into; written as PNG with
//! the core crate's atomic writer.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::{BitMapBackend, DrawingArea, IntoDrawingArea};
use uwdepth_core::RgbImage;
use uwdepth_core::io::rgb::write_rgb_png;

use crate::EvalError;

/// A white RGB canvas.
pub struct Canvas {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl Canvas {
    /// A white canvas of `width x height` pixels.
    pub fn new(width: usize, height: usize) -> Self {
        crate::font::ensure_registered();
        Self { width, height, data: vec![255; width * height * 3] }
    }

    /// Copies `image` with its top-left corner at (`x0`, `y0`); what falls outside is cut off.
    pub fn blit(&mut self, image: &RgbImage, x0: usize, y0: usize) {
        let w = image.width().min(self.width.saturating_sub(x0));
        for row in 0..image.height().min(self.height.saturating_sub(y0)) {
            let src = &image.as_raw()[row * image.width() * 3..][..w * 3];
            let dst = ((y0 + row) * self.width + x0) * 3;
            self.data[dst..dst + w * 3].copy_from_slice(src);
        }
    }

    /// Sets one pixel (ignored outside the canvas).
    pub fn put(&mut self, x: usize, y: usize, rgb: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            self.data[i..i + 3].copy_from_slice(&rgb);
        }
    }

    /// Lets plotters draw on the canvas; `draw` returns plotters' error as text.
    pub fn draw(
        &mut self,
        what: &'static str,
        draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
    ) -> Result<(), EvalError> {
        let (w, h) = (self.width as u32, self.height as u32);
        let root = BitMapBackend::with_buffer(&mut self.data, (w, h)).into_drawing_area();
        draw(&root).map_err(|reason| EvalError::Plot { what, reason })?;
        root.present().map_err(|e| EvalError::Plot { what, reason: e.to_string() })
    }

    /// The pixels as an image.
    pub fn into_image(self) -> Result<RgbImage, EvalError> {
        Ok(RgbImage::new(self.width, self.height, self.data)?)
    }

    /// Writes the canvas as PNG (atomically).
    pub fn write_png(self, path: &Path) -> Result<(), EvalError> {
        Ok(write_rgb_png(path, &self.into_image()?)?)
    }
}

/// Turns a plotters error into text.
pub fn plot_err(e: impl std::fmt::Display) -> String {
    e.to_string()
}
