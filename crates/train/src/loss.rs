//! The reference's losses (spec §4, `depth_estimation/utils/loss.py`) on burn tensors, differentiable.
//!
//! Masks are 0/1 weights: a masked mean is `sum(w · x) / count`, which equals the reference's mean over
//! `x[M]` and gives exactly zero gradient outside the mask.

use burn::tensor::{Bool, Tensor, TensorData};
use uwdepth_model::Device;

use crate::TrainError;

/// `eps` inside the logarithms of `SILogLoss`.
pub const LOG_EPS: f64 = 1e-10;
/// SILog's variance weight λ in training (and the paper).
pub const SILOG_LAMBDA: f64 = 0.85;
/// SILog's scaling β in training.
pub const SILOG_SCALE: f64 = 10.0;
/// Chamfer's factor (`10 · mean over images`).
pub const CHAMFER_SCALE: f64 = 10.0;
/// Weight of the "infguidance" terms on invalid pixels (train.py at HEAD).
pub const INF_GUIDANCE_WEIGHT: f64 = 0.02;
/// Objective weights: SILog, Chamfer, RMSE.
pub const OBJECTIVE_WEIGHTS: (f64, f64, f64) = (0.6, 0.1, 0.3);
/// "L2 close" (a logged extra) covers targets below this depth, metres.
pub const CLOSE_RANGE_M: f64 = 5.0;

/// A pixel mask as 0/1 weights of the prediction's shape `[N, 1, H, W]`, with its count.
#[derive(Clone, Debug)]
pub struct PixelMask {
    /// 1 where the pixel counts.
    pub weight: Tensor<4>,
    /// 1 where it does not.
    pub excluded: Tensor<4, Bool>,
    /// Pixels that count, per image.
    pub count_per_image: Vec<usize>,
}

impl PixelMask {
    /// From one bool per pixel (row-major `[N, 1, H, W]`).
    pub fn from_bools(values: &[bool], shape: [usize; 4], device: &Device) -> Result<Self, TrainError> {
        let n: usize = shape.iter().product();
        if values.len() != n || shape[1] != 1 {
            return Err(TrainError::Input {
                what: "mask",
                reason: format!("{} values for shape {shape:?} (want N x 1 x H x W)", values.len()),
            });
        }
        let per_image = n / shape[0].max(1);
        let count_per_image = values.chunks(per_image.max(1)).map(|c| c.iter().filter(|&&v| v).count()).collect();
        let w: Vec<f32> = values.iter().map(|&v| if v { 1.0 } else { 0.0 }).collect();
        let ex: Vec<bool> = values.iter().map(|&v| !v).collect();
        Ok(Self {
            weight: Tensor::from_data(TensorData::new(w, shape), device),
            excluded: Tensor::from_data(TensorData::new(ex, shape), device),
            count_per_image,
        })
    }

    /// The complementary mask (the reference's `~M`).
    pub fn complement(&self) -> Self {
        let sizes = self.weight.dims();
        let per_image = sizes[1] * sizes[2] * sizes[3];
        Self {
            weight: self.weight.clone().neg().add_scalar(1.0),
            excluded: self.excluded.clone().bool_not(),
            count_per_image: self.count_per_image.iter().map(|&c| per_image - c).collect(),
        }
    }

    /// Pixels that count over the batch.
    pub fn count(&self) -> usize {
        self.count_per_image.iter().sum()
    }

    /// `sum(w · x) / count` over the batch (`None` for an empty mask, where the reference gives NaN).
    fn mean(&self, x: Tensor<4>) -> Option<Tensor<1>> {
        let n = self.count();
        (n > 0).then(|| (x * self.weight.clone()).sum().div_scalar(n as f64))
    }
}

/// `SILogLoss(λ, β)`: `β · sqrt(mean(d²) - λ · mean(d)²)`, `d = ln(p + eps) - ln(t + eps)` over the mask.
pub fn silog(pred: &Tensor<4>, target: &Tensor<4>, mask: &PixelMask, lambda: f64, scale: f64) -> Option<Tensor<1>> {
    let d = pred.clone().add_scalar(LOG_EPS).log() - target.clone().add_scalar(LOG_EPS).log();
    let mean_d = mask.mean(d.clone())?;
    let mean_d2 = mask.mean(d.powi_scalar(2))?;
    Some((mean_d2 - mean_d.powi_scalar(2).mul_scalar(lambda)).sqrt().mul_scalar(scale))
}

/// `RMSELoss`: `sqrt(mean((p - t)²))` over the mask.
pub fn rmse(pred: &Tensor<4>, target: &Tensor<4>, mask: &PixelMask) -> Option<Tensor<1>> {
    Some(mask.mean((pred.clone() - target.clone()).powi_scalar(2))?.sqrt())
}

/// `MARELoss`: `mean(|p - t| / t)` over the mask.
pub fn mare(pred: &Tensor<4>, target: &Tensor<4>, mask: &PixelMask) -> Option<Tensor<1>> {
    mask.mean((pred.clone() - target.clone()).abs() / target.clone())
}

/// `ChamferDistanceLoss(scale_invariant=True)(target, bin_centers, mask)`: per image, targets and centres divided
/// by the image's largest valid target (a constant), `D(c, t) + D(t, c)` with `D(a, b)` the mean over `a` of the
/// squared distance to the nearest `b`; `10 ·` the mean over images. Gradients flow to the centres only.
///
/// The nearest neighbours, the value and the centres' gradient are computed from the values (f32 distances as
/// the reference's, sums in f64), without the reference's `n_bins x H x W` distance tensors; the result is
/// `value + Σ g · (c - c.detach())`, whose value is the loss and whose gradient is `g`.
///
/// # Shapes
/// target `[N, 1, H, W]`, bin_centers `[N, B]` → `[1]`
pub fn chamfer(target: &Tensor<4>, bin_centers: &Tensor<2>, mask: &PixelMask) -> Result<Tensor<1>, TrainError> {
    let [n, _, h, w] = target.dims();
    let bins = bin_centers.dims()[1];
    let pixels = h * w;
    let values = |t: TensorData| {
        t.try_into_vec::<f32>().map_err(|e| TrainError::Input { what: "chamfer", reason: format!("{e:?}") })
    };
    let (targets, weights) = (values(target.clone().into_data())?, values(mask.weight.clone().into_data())?);
    let centers = values(bin_centers.clone().into_data())?;
    let scale = CHAMFER_SCALE / n as f64;
    let (mut value, mut grad) = (0f64, vec![0f32; n * bins]);
    for i in 0..n {
        let valid = mask.count_per_image[i];
        if valid == 0 {
            return Err(TrainError::Input { what: "chamfer", reason: format!("image {i} has no valid target pixel") });
        }
        let (t, wt) = (&targets[i * pixels..][..pixels], &weights[i * pixels..][..pixels]);
        let c = &centers[i * bins..][..bins];
        let (image, g) = chamfer_image(t, wt, c, valid);
        value += scale * image;
        grad[i * bins..][..bins].iter_mut().zip(g).for_each(|(o, v)| *o = (scale * v) as f32);
    }
    let device = bin_centers.device();
    let g = Tensor::<2>::from_data(TensorData::new(grad, [n, bins]), &device);
    let delta = bin_centers.clone() - bin_centers.clone().detach(); // zero, with the centres' gradient
    Ok((delta * g).sum().add_scalar(value))
}

/// One image's Chamfer term and its gradient with respect to the (unnormalised) centres `c`.
fn chamfer_image(t: &[f32], weight: &[f32], c: &[f32], valid: usize) -> (f64, Vec<f64>) {
    use rayon::prelude::*;
    let t_max = t.iter().zip(weight).map(|(&v, &w)| v * w).fold(f32::NEG_INFINITY, f32::max);
    let t_norm: Vec<f32> = t.iter().map(|&v| v / t_max).collect();
    let c_norm: Vec<f32> = c.iter().map(|&v| v / t_max).collect();
    // Per centre, the nearest valid target: the term (1/B)·Σ_b d_b and its gradient 2·(c_b - t*_b)/(B·t_max).
    let nearest: Vec<(f32, f32)> = c_norm
        .par_iter()
        .map(|&cb| {
            let mut best = (f32::INFINITY, 0.0);
            for (&tp, &wp) in t_norm.iter().zip(weight) {
                let d = (cb - tp) * (cb - tp);
                if wp > 0.0 && d < best.0 {
                    best = (d, tp);
                }
            }
            best
        })
        .collect();
    let bins = c.len() as f64;
    let mut value: f64 = nearest.iter().map(|&(d, _)| f64::from(d)).sum::<f64>() / bins;
    let inv_scale = 1.0 / f64::from(t_max);
    let mut grad: Vec<f64> =
        c_norm.iter().zip(&nearest).map(|(&cb, &(_, tb))| 2.0 * f64::from(cb - tb) * inv_scale / bins).collect();
    // Per valid pixel, the nearest centre: the term Σ_p w_p·d_p / valid and its gradient on that centre.
    let zeros = || (0f64, vec![0f64; c.len()]);
    let (sum, pixel_grad) = t_norm
        .par_chunks(PIXEL_CHUNK)
        .zip(weight.par_chunks(PIXEL_CHUNK))
        .fold(zeros, |(mut sum, mut g), (tc, wc)| {
            for (&tp, &wp) in tc.iter().zip(wc).filter(|&(_, &wp)| wp > 0.0) {
                let (mut best, mut at) = (f32::INFINITY, 0);
                for (b, &cb) in c_norm.iter().enumerate() {
                    let d = (cb - tp) * (cb - tp);
                    if d < best {
                        (best, at) = (d, b);
                    }
                }
                sum += f64::from(wp * best);
                g[at] += 2.0 * f64::from(wp) * f64::from(c_norm[at] - tp) * inv_scale;
            }
            (sum, g)
        })
        .reduce(zeros, |(s1, mut g1), (s2, g2)| {
            g1.iter_mut().zip(&g2).for_each(|(a, b)| *a += b);
            (s1 + s2, g1)
        });
    value += sum / valid as f64;
    grad.iter_mut().zip(&pixel_grad).for_each(|(g, p)| *g += p / valid as f64);
    (value, grad)
}

/// Pixels per parallel task of the Chamfer term.
const PIXEL_CHUNK: usize = 4096;

/// Bin centres from bin edges: `0.5 · (e[:, :-1] + e[:, 1:])` (spec §1.5).
///
/// # Shapes
/// edges `[N, B + 1]` → `[N, B]`
pub fn bin_centers(edges: &Tensor<2>) -> Tensor<2> {
    let bins = edges.dims()[1] - 1;
    (edges.clone().narrow(1, 0, bins) + edges.clone().narrow(1, 1, bins)).mul_scalar(0.5) // [N, B]
}

/// The three terms of the objective and their weighted sum.
#[derive(Clone, Debug)]
pub struct Objective {
    /// SILog(M) (+ 0.02 · SILog(~M) in training).
    pub silog: Tensor<1>,
    /// Chamfer(M).
    pub chamfer: Tensor<1>,
    /// RMSE(M) (+ 0.02 · RMSE(~M) in training).
    pub l2: Tensor<1>,
    /// `0.6 · silog + 0.1 · chamfer + 0.3 · l2`.
    pub total: Tensor<1>,
}

/// The objective of train.py. With `inf_guidance` (training at HEAD), the SILog and RMSE terms of the invalid
/// pixels are added with weight 0.02; a batch without invalid pixels skips them (the reference's loss would be NaN).
/// Validation uses `inf_guidance = false`.
pub fn objective(
    pred: &Tensor<4>,
    target: &Tensor<4>,
    bin_centers: &Tensor<2>,
    mask: &PixelMask,
    inf_guidance: bool,
) -> Result<Objective, TrainError> {
    let empty = || TrainError::Input { what: "objective", reason: "no valid target pixel in the batch".into() };
    let mut silog_term = silog(pred, target, mask, SILOG_LAMBDA, SILOG_SCALE).ok_or_else(empty)?;
    let mut l2 = rmse(pred, target, mask).ok_or_else(empty)?;
    if inf_guidance {
        let invalid = mask.complement();
        if let (Some(s), Some(r)) =
            (silog(pred, target, &invalid, SILOG_LAMBDA, SILOG_SCALE), rmse(pred, target, &invalid))
        {
            silog_term = silog_term + s.mul_scalar(INF_GUIDANCE_WEIGHT);
            l2 = l2 + r.mul_scalar(INF_GUIDANCE_WEIGHT);
        }
    }
    let cham = chamfer(target, bin_centers, mask)?;
    let (ws, wc, wl) = OBJECTIVE_WEIGHTS;
    let total = silog_term.clone().mul_scalar(ws) + cham.clone().mul_scalar(wc) + l2.clone().mul_scalar(wl);
    Ok(Objective { silog: silog_term, chamfer: cham, l2, total })
}
