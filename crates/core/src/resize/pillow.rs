//! Pillow's resampling, re-implemented exactly (Pillow `libImaging/Resample.c` and `Geometry.c`).

use crate::error::Result;
use crate::image::check_size;
use crate::image::{Grid, RGB_CHANNELS, RgbImage};

/// Fixed-point precision of Pillow's 8-bit convolution (`PRECISION_BITS = 32 - 8 - 2`).
const PRECISION_BITS: u32 = 22;
/// Support (half-width in input pixels at scale 1) of Pillow's bicubic filter.
const BICUBIC_SUPPORT: f64 = 2.0;
/// The Keys cubic's `a` parameter used by Pillow.
const BICUBIC_A: f64 = -0.5;

/// Pillow's `bicubic_filter`.
fn bicubic_filter(x: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 {
        ((BICUBIC_A + 2.0) * x - (BICUBIC_A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * BICUBIC_A
    } else {
        0.0
    }
}

/// The taps of one output sample: the first input index and the fixed-point weights.
struct Taps {
    first: usize,
    weights: Vec<i32>,
}

/// Pillow's `precompute_coeffs` followed by `normalize_coeffs_8bpc`, for an axis of `in_size` → `out_size`.
fn bicubic_taps(in_size: usize, out_size: usize) -> Vec<Taps> {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = BICUBIC_SUPPORT * filterscale;
    let inv_filterscale = 1.0 / filterscale;
    (0..out_size)
        .map(|i| {
            let center = (i as f64 + 0.5) * scale;
            // C's `(int)` truncates toward zero; both bounds are clamped to the image.
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
            let raw: Vec<f64> =
                (xmin..xmax).map(|x| bicubic_filter((x as f64 - center + 0.5) * inv_filterscale)).collect();
            let total: f64 = raw.iter().sum();
            let weights = raw
                .iter()
                .map(|&w| {
                    let w = if total != 0.0 { w / total } else { w };
                    let scaled = w * f64::from(1u32 << PRECISION_BITS);
                    (if w < 0.0 { scaled - 0.5 } else { scaled + 0.5 }) as i32
                })
                .collect();
            Taps { first: xmin, weights }
        })
        .collect()
}

/// Pillow's `clip8` on a fixed-point accumulator.
fn clip8(acc: i32) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Pillow `Image.resize((width, height), Image.BICUBIC)` of an 8-bit RGB image (also Pillow's default filter).
///
/// Separable, horizontal pass first into an 8-bit intermediate, then vertical (spec §2.2). Bit-exact with Pillow.
pub fn resize_bicubic_rgb(src: &RgbImage, width: usize, height: usize) -> Result<RgbImage> {
    check_size("Pillow bicubic resize", width, height)?;
    let rounding = 1i32 << (PRECISION_BITS - 1);
    let mut horizontal = src.as_raw().to_vec();
    let mut cur_width = src.width();
    if width != src.width() {
        let taps = bicubic_taps(src.width(), width);
        let mut out = vec![0u8; src.height() * width * RGB_CHANNELS];
        for (src_row, out_row) in
            src.as_raw().chunks_exact(src.width() * RGB_CHANNELS).zip(out.chunks_exact_mut(width * RGB_CHANNELS))
        {
            for (col, t) in taps.iter().enumerate() {
                for c in 0..RGB_CHANNELS {
                    let acc =
                        t.weights.iter().enumerate().fold(rounding, |acc, (k, &w)| {
                            acc + i32::from(src_row[(t.first + k) * RGB_CHANNELS + c]) * w
                        });
                    out_row[col * RGB_CHANNELS + c] = clip8(acc);
                }
            }
        }
        horizontal = out;
        cur_width = width;
    }
    if height == src.height() {
        return RgbImage::new(cur_width, height, horizontal);
    }
    let taps = bicubic_taps(src.height(), height);
    let stride = cur_width * RGB_CHANNELS;
    let mut out = vec![0u8; height * stride];
    for (t, out_row) in taps.iter().zip(out.chunks_exact_mut(stride)) {
        for (x, value) in out_row.iter_mut().enumerate() {
            let acc = t
                .weights
                .iter()
                .enumerate()
                .fold(rounding, |acc, (k, &w)| acc + i32::from(horizontal[(t.first + k) * stride + x]) * w);
            *value = clip8(acc);
        }
    }
    RgbImage::new(cur_width, height, out)
}

/// Source indices of Pillow's NEAREST for one axis: `trunc(o_i)` with `o_0 = s/2`, `o_{i+1} = o_i + s`
/// accumulated in double precision (the closed form `floor((i + 0.5) * s)` differs in some rows, spec §2.3).
pub fn nearest_indices(in_size: usize, out_size: usize) -> Vec<usize> {
    let scale = in_size as f64 / out_size as f64;
    let mut pos = scale * 0.5;
    (0..out_size)
        .map(|_| {
            let idx = (pos as usize).min(in_size - 1);
            pos += scale;
            idx
        })
        .collect()
}

/// Pillow `Image.resize((width, height), Image.NEAREST)` of a single-channel grid (mode `F` for depth).
pub fn resize_nearest<T: Copy>(src: &Grid<T>, width: usize, height: usize) -> Result<Grid<T>> {
    check_size("Pillow nearest resize", width, height)?;
    let cols = nearest_indices(src.width(), width);
    let rows = nearest_indices(src.height(), height);
    gather(src, &rows, &cols)
}

/// `out[r][c] = src[rows[r]][cols[c]]`.
pub(crate) fn gather<T: Copy>(src: &Grid<T>, rows: &[usize], cols: &[usize]) -> Result<Grid<T>> {
    let data = src.as_slice();
    let mut out = Vec::with_capacity(rows.len() * cols.len());
    for &r in rows {
        let line = &data[r * src.width()..(r + 1) * src.width()];
        out.extend(cols.iter().map(|&c| line[c]));
    }
    Grid::new(cols.len(), rows.len(), out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bicubic_weights_sum_to_one_in_fixed_point() {
        for t in bicubic_taps(968, 640).iter().chain(&bicubic_taps(608, 480)) {
            let sum: i32 = t.weights.iter().sum();
            assert!((sum - (1 << PRECISION_BITS)).abs() <= t.weights.len() as i32, "{sum}");
        }
    }

    #[test]
    fn constant_image_stays_constant() {
        let src = RgbImage::new(9, 7, vec![77; 9 * 7 * 3]).unwrap();
        let out = resize_bicubic_rgb(&src, 5, 4).unwrap();
        assert!(out.as_raw().iter().all(|&v| v == 77));
    }

    #[test]
    fn nearest_rows_match_the_accumulated_sum_not_the_closed_form() {
        // Spec §2.3: for 608 -> 240 the closed form is wrong in rows 22, 37, 52, 67, 82 and 97.
        let idx = nearest_indices(608, 240);
        let s = 608.0 / 240.0;
        let differs: Vec<usize> = (0..240).filter(|&i| idx[i] != ((i as f64 + 0.5) * s).floor() as usize).collect();
        assert_eq!(differs, vec![22, 37, 52, 67, 82, 97]);
    }

    #[test]
    fn zero_target_size_is_an_error() {
        let src = RgbImage::new(2, 2, vec![0; 12]).unwrap();
        assert!(resize_bicubic_rgb(&src, 0, 2).is_err());
    }
}
