//! Bilinear resize with `align_corners=True` (PyTorch's `F.interpolate(..., mode="bilinear", align_corners=True)`),
//! with PyTorch's CPU arithmetic in f32: source index `i·(in-1)/(out-1)`, two taps per axis; and its backward
//! pass (the transposed map: each output gradient value spread over its four source pixels).

use rayon::prelude::*;

use crate::KernelError;

/// One output index's two source indices and the weight of the second.
pub(crate) type Tap = (usize, usize, f32);

/// One axis: for each output index, the two source indices and the weight of the second.
pub(crate) fn taps(input: usize, output: usize) -> Vec<Tap> {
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
    let mut out = crate::buffers::for_overwrite(planes * out_h * out_w);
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

/// The input gradient of [`resize_bilinear_aligned`]: `grad` `[planes, out_h, out_w]` spread back over the
/// `in_h x in_w` source planes with the forward's weights (rows first summed along x into a row buffer, then
/// added to the two source rows).
///
/// # Shapes
/// `[planes, out_h, out_w]` → `[planes, in_h, in_w]`
pub fn resize_bilinear_aligned_backward(
    grad: &[f32],
    planes: usize,
    (in_h, in_w): (usize, usize),
    (out_h, out_w): (usize, usize),
) -> Result<Vec<f32>, KernelError> {
    if grad.len() != planes * out_h * out_w || (in_h * in_w == 0 && out_h * out_w > 0) {
        return Err(KernelError::Shape(format!(
            "resize backward to {planes} planes of {in_h}x{in_w}: gradient has {} values, expected \
             {planes}x{out_h}x{out_w}",
            grad.len()
        )));
    }
    if (in_h, in_w) == (out_h, out_w) {
        return Ok(grad.to_vec());
    }
    let mut dx = crate::buffers::zeroed(planes * in_h * in_w);
    if dx.is_empty() || grad.is_empty() {
        return Ok(dx);
    }
    let rows = taps(in_h, out_h);
    let cols = taps(in_w, out_w);
    dx.par_chunks_mut(in_h * in_w).zip(grad.par_chunks(out_h * out_w)).for_each(|(dst, g)| {
        let mut row = vec![0f32; in_w];
        for (g_row, &(r0, r1, ly)) in g.chunks_exact(out_w).zip(&rows) {
            row.iter_mut().for_each(|v| *v = 0.0);
            for (&v, &(c0, c1, lx)) in g_row.iter().zip(&cols) {
                row[c0] += (1.0 - lx) * v;
                row[c1] += lx * v;
            }
            for (d, &v) in dst[r0 * in_w..][..in_w].iter_mut().zip(&row) {
                *d += (1.0 - ly) * v;
            }
            for (d, &v) in dst[r1 * in_w..][..in_w].iter_mut().zip(&row) {
                *d += ly * v;
            }
        }
    });
    Ok(dx)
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
