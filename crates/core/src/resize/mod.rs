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

use crate::error::Result;
use crate::image::check_size;

/// Bilinear resize of a float grid with half-pixel centres (`align_corners=False`, edges clamped), e.g. to bring
/// a 320x240 depth prediction back to the camera's resolution.
pub fn resize_bilinear_f32(src: &crate::Grid<f32>, width: usize, height: usize) -> Result<crate::Grid<f32>> {
    check_size("bilinear resize", width, height)?;
    let taps = |in_size: usize, out_size: usize| -> Vec<(usize, usize, f32)> {
        let scale = in_size as f64 / out_size as f64;
        (0..out_size)
            .map(|i| {
                let pos = ((i as f64 + 0.5) * scale - 0.5).max(0.0);
                let i0 = (pos.floor() as usize).min(in_size - 1);
                let i1 = (i0 + 1).min(in_size - 1);
                (i0, i1, (pos - i0 as f64) as f32)
            })
            .collect()
    };
    let (xs, ys) = (taps(src.width(), width), taps(src.height(), height));
    let data = src.as_slice();
    let w_in = src.width();
    let mut out = Vec::with_capacity(width * height);
    for &(y0, y1, fy) in &ys {
        let (r0, r1) = (&data[y0 * w_in..(y0 + 1) * w_in], &data[y1 * w_in..(y1 + 1) * w_in]);
        for &(x0, x1, fx) in &xs {
            let top = r0[x0] + (r0[x1] - r0[x0]) * fx;
            let bottom = r1[x0] + (r1[x1] - r1[x0]) * fx;
            out.push(top + (bottom - top) * fy);
        }
    }
    crate::Grid::new(width, height, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_keeps_constants_and_interpolates_linearly() {
        let g = crate::Grid::new(2, 1, vec![1.0f32, 3.0]).unwrap();
        let up = resize_bilinear_f32(&g, 4, 2).unwrap();
        // Half-pixel centres: outputs at 0.25, 0.75 → clamped 1.0, then 1.5, 2.5, 3.0.
        assert_eq!(up.as_slice(), &[1.0, 1.5, 2.5, 3.0, 1.0, 1.5, 2.5, 3.0]);
    }
}
