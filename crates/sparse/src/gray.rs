//! 8-bit grey images and OpenCV's exact `COLOR_BGR2GRAY` conversion.

use uwdepth_core::RgbImage;

/// OpenCV 5's fixed-point luma weights for 8-bit images (`R·9798 + G·19235 + B·3735`, 15 fractional bits; they
/// sum to 2^15). OpenCV 4's 14-bit weights (4899, 9617, 1868) round 33 pixels of example frame 0 differently.
const LUMA_R: u32 = 9798;
const LUMA_G: u32 = 19235;
const LUMA_B: u32 = 3735;
const LUMA_SHIFT: u32 = 15;

/// An 8-bit single-channel image, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height * width` values.
    pub data: Vec<u8>,
}

impl GrayImage {
    /// OpenCV 5.1's `cvtColor(COLOR_BGR2GRAY)` of an 8-bit image, bit for bit:
    /// `(R·9798 + G·19235 + B·3735 + 2^14) >> 15`.
    pub fn from_rgb(rgb: &RgbImage) -> Self {
        let data = rgb
            .as_raw()
            .chunks_exact(3)
            .map(|p| {
                let (r, g, b) = (u32::from(p[0]), u32::from(p[1]), u32::from(p[2]));
                ((r * LUMA_R + g * LUMA_G + b * LUMA_B + (1 << (LUMA_SHIFT - 1))) >> LUMA_SHIFT) as u8
            })
            .collect();
        Self { width: rgb.width(), height: rgb.height(), data }
    }

    /// The rectangle of `height` rows from `row` and `width` columns from `col`, as float values 0..255 (what
    /// OpenCV's SIFT converts its input to).
    pub fn crop_f32(&self, row: usize, col: usize, width: usize, height: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(width * height);
        for r in row..row + height {
            let start = r * self.width + col;
            out.extend(self.data[start..start + width].iter().map(|&v| f32::from(v)));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn luma_matches_opencv_on_known_values() {
        // cv2.cvtColor(np.array([[[B, G, R]]], np.uint8), cv2.COLOR_BGR2GRAY) for these pixels.
        let rgb = RgbImage::new(4, 1, vec![255, 255, 255, 255, 0, 0, 0, 255, 0, 0, 0, 255]).unwrap();
        assert_eq!(GrayImage::from_rgb(&rgb).data, vec![255, 76, 150, 29]);
    }
}
