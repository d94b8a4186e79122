//! Bilinear resize with `align_corners=True` (PyTorch's `F.interpolate(..., mode="bilinear", align_corners=True)`),
//! with PyTorch's CPU arithmetic in f32: source index `i·(in-1)/(out-1)`, two taps per axis.

use rayon::prelude::*;

use crate::KernelError;

/// One axis: for each output index, the two source indices and the weight of the second.
fn taps(input: usize, output: usize) -> Vec<(usize, usize, f32)> {
    let scale = if output > 1 { (input as f32 - 1.0) / (output as f32 - 1.0) } else { 0.0 };
    (0..output)
        .map(|i| {
            let src = scale * i as f32;
            let i0 = (src as usize).min(input - 1);
            let i1 = (i0 + 1).min(input - 1);
            (i0, i1, src - i0 as f32)
        })
        .collect()
}

/// Resizes `planes` row-major planes of `in_h x in_w` to `out_h x out_w`.
///
/// # Shapes
/// `[planes, in_h, in_w]` → `[planes, out_h, out_w]`
pub fn resize_bilinear_aligned(
    src: &[f32],
    planes: usize,
    (in_h, in_w): (usize, usize),
    (out_h, out_w): (usize, usize),
) -> Result<Vec<f32>, KernelError> {
    if src.len() != planes * in_h * in_w || (in_h * in_w == 0 && out_h * out_w > 0) {
        return Err(KernelError::Shape(format!("resize of {planes} planes of {in_h}x{in_w} got {} values", src.len())));
    }
    if (in_h, in_w) == (out_h, out_w) {
        return Ok(src.to_vec());
    }
    let rows = taps(in_h, out_h);
    let cols = taps(in_w, out_w);
    let mut out = vec![0f32; planes * out_h * out_w];
    if out.is_empty() {
        return Ok(out);
    }
    out.par_chunks_mut(out_w).enumerate().for_each(|(index, out_row)| {
        let (plane, y) = (index / out_h, index % out_h);
        let (r0, r1, ly) = rows[y];
        let base = &src[plane * in_h * in_w..][..in_h * in_w];
        let (a, b) = (&base[r0 * in_w..][..in_w], &base[r1 * in_w..][..in_w]);
        let h0 = 1.0 - ly;
        for (o, &(c0, c1, lx)) in out_row.iter_mut().zip(&cols) {
            let w0 = 1.0 - lx;
            *o = h0 * (w0 * a[c0] + lx * a[c1]) + ly * (w0 * b[c0] + lx * b[c1]);
        }
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_are_kept_and_midpoints_interpolated() {
        // 2x2 → 3x3: corners exact, centre the mean.
        let src = [0.0, 1.0, 2.0, 3.0];
        let out = resize_bilinear_aligned(&src, 1, (2, 2), (3, 3)).unwrap();
        assert_eq!(out, vec![0.0, 0.5, 1.0, 1.0, 1.5, 2.0, 2.0, 2.5, 3.0]);
        // 1 output pixel: the source's first.
        assert_eq!(resize_bilinear_aligned(&src, 1, (2, 2), (1, 1)).unwrap(), vec![0.0]);
        assert!(resize_bilinear_aligned(&src, 2, (2, 2), (3, 3)).is_err());
    }
}
