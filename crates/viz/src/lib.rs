//! # uwdepth-viz
//!
//! Depth maps as colour images, the way the authors' `inference.py` draws them (spec §8), plus a fixed-range mode.
//!
//! * [`Colormap`]: matplotlib's `inferno` and `inferno_r` (near = bright yellow, far = dark with `inferno_r`).
//! * [`Normalisation::MinMax`]: per-image min-max over all pixels, exactly as the reference; a video of such
//!   heatmaps flickers because every frame has its own scale.
//! * [`Normalisation::Fixed`]: a fixed depth range in metres, so colours mean the same depth in every frame;
//!   invalid pixels (0, negative, NaN) are drawn in the "bad" colour (black).
//!
//! Colour values are quantised like torchvision's `save_image`: `trunc(clamp(v · 255 + 0.5, 0, 255))`.

mod inferno_lut;

use uwdepth_core::{Grid, RgbImage};

pub use inferno_lut::INFERNO;

/// Entries of the colour tables.
pub const LUT_SIZE: usize = 256;
/// Colour of undefined values (NaN, e.g. a constant image under min-max): matplotlib's default "bad" colour.
pub const BAD_COLOUR: [u8; 3] = [0, 0, 0];

/// A colour table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Colormap {
    /// matplotlib `inferno`: 0 = black, 1 = pale yellow.
    Inferno,
    /// matplotlib `inferno_r`: 0 = pale yellow, 1 = black (the reference's depth heatmaps: near is bright).
    InfernoR,
}

impl Colormap {
    /// The RGB (in [0, 1]) of table entry `i` (`i < 256`).
    pub fn entry(self, i: usize) -> [f64; 3] {
        match self {
            Self::Inferno => INFERNO[i],
            Self::InfernoR => INFERNO[LUT_SIZE - 1 - i],
        }
    }

    /// matplotlib's lookup of a normalised value: `int(x · 256)` in float32, 1.0 → 255, values below 0 → entry 0,
    /// above 1 → entry 255 (matplotlib's under/over colours default to the ends), NaN → `None` (bad).
    pub fn lookup(self, x: f32) -> Option<[f64; 3]> {
        if x.is_nan() {
            return None;
        }
        let scaled = x * LUT_SIZE as f32;
        let i = if scaled < 0.0 { 0 } else { (scaled as usize).min(LUT_SIZE - 1) };
        Some(self.entry(i))
    }
}

/// How depth values map to [0, 1] before the colour lookup.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Normalisation {
    /// `(v - min) / (max - min)` over all pixels of the image, in float32 (the reference).
    MinMax,
    /// `(v - near_m) / (far_m - near_m)`, clamped; invalid depths are drawn as [`BAD_COLOUR`].
    Fixed {
        /// Depth drawn at colour-map position 0, metres.
        near_m: f32,
        /// Depth drawn at colour-map position 1, metres.
        far_m: f32,
    },
}

/// `save_image`'s quantisation of a value in [0, 1].
pub fn quantise(v: f64) -> u8 {
    (v * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// The normalised value in [0, 1] (or NaN) of every pixel.
pub fn normalise(depth: &Grid<f32>, norm: Normalisation) -> Vec<f32> {
    let values = depth.as_slice();
    match norm {
        Normalisation::MinMax => {
            let (min, max) = depth.value_range();
            values.iter().map(|&v| (v - min) / (max - min)).collect()
        }
        Normalisation::Fixed { near_m, far_m } => {
            values
                .iter()
                .map(|&v| {
                    if v.is_finite() && v > 0.0 { ((v - near_m) / (far_m - near_m)).clamp(0.0, 1.0) } else { f32::NAN }
                })
                .collect()
        }
    }
}

/// A depth map as an 8-bit RGB heatmap of the same size.
pub fn heatmap(depth: &Grid<f32>, colormap: Colormap, norm: Normalisation) -> uwdepth_core::Result<RgbImage> {
    let data: Vec<u8> = normalise(depth, norm)
        .into_iter()
        .flat_map(|x| colormap.lookup(x).map_or(BAD_COLOUR, |c| c.map(quantise)))
        .collect();
    RgbImage::new(depth.width(), depth.height(), data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup_edges_follow_matplotlib() {
        assert_eq!(Colormap::InfernoR.lookup(0.0), Some(INFERNO[255]));
        assert_eq!(Colormap::InfernoR.lookup(1.0), Some(INFERNO[0]));
        assert_eq!(Colormap::Inferno.lookup(0.999), Some(INFERNO[255]));
        assert_eq!(Colormap::Inferno.lookup(f32::NAN), None);
    }

    #[test]
    fn constant_image_is_bad_colour_under_minmax() {
        let g = Grid::filled(2, 2, 3.0f32).unwrap();
        let img = heatmap(&g, Colormap::InfernoR, Normalisation::MinMax).unwrap();
        assert!(img.as_raw().iter().all(|&v| v == 0));
    }

    #[test]
    fn fixed_range_is_frame_independent_and_marks_invalid() {
        let a = Grid::new(3, 1, vec![1.0f32, 5.0, 0.0]).unwrap();
        let b = Grid::new(3, 1, vec![1.0f32, 9.0, 20.0]).unwrap();
        let norm = Normalisation::Fixed { near_m: 1.0, far_m: 9.0 };
        let (ia, ib) = (heatmap(&a, Colormap::InfernoR, norm).unwrap(), heatmap(&b, Colormap::InfernoR, norm).unwrap());
        assert_eq!(ia.pixel(0, 0), ib.pixel(0, 0));
        assert_eq!(ia.pixel(0, 2), Some(BAD_COLOUR));
        assert_eq!(ib.pixel(0, 1), ib.pixel(0, 2)); // beyond far clamps to far
    }
}
