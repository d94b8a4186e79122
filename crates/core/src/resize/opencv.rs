//! OpenCV's `cv::resize` for `INTER_LINEAR` (8-bit, fixed point) and `INTER_NEAREST`, re-implemented exactly
//! (OpenCV `modules/imgproc/src/resize.cpp`).

use crate::error::Result;
use crate::image::check_size;
use crate::image::{Grid, RGB_CHANNELS, RgbImage};
use crate::resize::pillow::gather;

/// `INTER_RESIZE_COEF_BITS`: interpolation weights are fixed point with this many fractional bits.
const COEF_BITS: u32 = 11;
/// `INTER_RESIZE_COEF_SCALE`.
const COEF_SCALE: f32 = (1u32 << COEF_BITS) as f32;

/// For each output index: the left/top source index and its two fixed-point weights, as `cv::resize`
/// computes them: `f = (float)((i + 0.5) * scale - 0.5)`, `s = floor(f)`, borders clamp with weight 0.
fn linear_taps(in_size: usize, out_size: usize) -> Vec<(usize, [i32; 2])> {
    // OpenCV keeps `inv_scale = out / in` and then uses `1 / inv_scale`.
    let scale = 1.0 / (out_size as f64 / in_size as f64);
    (0..out_size)
        .map(|i| {
            let f = ((i as f64 + 0.5) * scale - 0.5) as f32;
            let mut s = f.floor() as i64;
            let mut frac = f - s as f32;
            if s < 0 {
                s = 0;
                frac = 0.0;
            }
            if s >= in_size as i64 - 1 {
                s = in_size as i64 - 1;
                frac = 0.0;
            }
            // `saturate_cast<short>(float)` rounds half to even.
            let w0 = ((1.0 - frac) * COEF_SCALE).round_ties_even() as i32;
            let w1 = (frac * COEF_SCALE).round_ties_even() as i32;
            (s as usize, [w0, w1])
        })
        .collect()
}

/// OpenCV's SIMD vertical pass for 8-bit output (`VResizeLinearVec_32s8u`), which `cv::resize` uses for whole
/// vector blocks of a row: `((S0 >> 4) * b0 >> 16) + ((S1 >> 4) * b1 >> 16)`, then a rounding shift by 2.
fn vertical_8u(s0: i32, s1: i32, b0: i32, b1: i32) -> u8 {
    let hi = |s: i32, b: i32| ((s >> 4) * b) >> 16;
    ((hi(s0, b0) + hi(s1, b1) + 2) >> 2).clamp(0, 255) as u8
}

/// `cv::resize(src, (width, height), interpolation=INTER_LINEAR)` of an 8-bit RGB (or BGR) image.
pub fn resize_linear_rgb(src: &RgbImage, width: usize, height: usize) -> Result<RgbImage> {
    check_size("OpenCV linear resize", width, height)?;
    let (in_w, in_h) = (src.width(), src.height());
    let xs = linear_taps(in_w, width);
    let ys = linear_taps(in_h, height);
    let data = src.as_raw();
    let stride_in = in_w * RGB_CHANNELS;
    let stride_out = width * RGB_CHANNELS;
    // Horizontal pass on one source row into `pixel * 2048`-scaled integers.
    let horizontal = |row: usize, buf: &mut Vec<i32>| {
        buf.clear();
        let line = &data[row * stride_in..(row + 1) * stride_in];
        for &(sx, [a0, a1]) in &xs {
            let next = (sx + 1).min(in_w - 1);
            for c in 0..RGB_CHANNELS {
                let v0 = i32::from(line[sx * RGB_CHANNELS + c]);
                let v1 = i32::from(line[next * RGB_CHANNELS + c]);
                buf.push(v0 * a0 + v1 * a1);
            }
        }
    };
    let mut out = vec![0u8; height * stride_out];
    let (mut top, mut bottom) = (Vec::with_capacity(stride_out), Vec::with_capacity(stride_out));
    for (out_row, &(sy, [b0, b1])) in out.chunks_exact_mut(stride_out).zip(&ys) {
        horizontal(sy, &mut top);
        horizontal((sy + 1).min(in_h - 1), &mut bottom);
        for ((v, &s0), &s1) in out_row.iter_mut().zip(&top).zip(&bottom) {
            *v = vertical_8u(s0, s1, b0, b1);
        }
    }
    RgbImage::new(width, height, out)
}

/// Source indices of `INTER_NEAREST` for one axis: `min(floor(i * (1 / (out / in))), in - 1)`.
pub fn nearest_indices(in_size: usize, out_size: usize) -> Vec<usize> {
    let inv = 1.0 / (out_size as f64 / in_size as f64);
    (0..out_size).map(|i| ((i as f64 * inv).floor() as usize).min(in_size - 1)).collect()
}

/// `cv::resize(src, (width, height), interpolation=INTER_NEAREST)` of a single-channel grid.
pub fn resize_nearest<T: Copy>(src: &Grid<T>, width: usize, height: usize) -> Result<Grid<T>> {
    check_size("OpenCV nearest resize", width, height)?;
    gather(src, &nearest_indices(src.height(), height), &nearest_indices(src.width(), width))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_the_coefficient_scale() {
        for (_, [a, b]) in linear_taps(968, 640).into_iter().chain(linear_taps(608, 480)) {
            assert_eq!(a + b, 1 << COEF_BITS);
        }
    }

    #[test]
    fn constant_image_stays_constant() {
        let src = RgbImage::new(11, 5, vec![200; 11 * 5 * 3]).unwrap();
        let out = resize_linear_rgb(&src, 7, 3).unwrap();
        assert!(out.as_raw().iter().all(|&v| v == 200));
    }

    #[test]
    fn nearest_floor_mapping() {
        assert_eq!(nearest_indices(968, 320)[..4], [0, 3, 6, 9]);
        assert_eq!(*nearest_indices(608, 240).last().unwrap(), 605);
    }
}
