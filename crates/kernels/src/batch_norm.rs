//! BatchNorm with batch statistics (train mode), optionally followed by ReLU6, and its backward pass: MobileNetV2's
//! `Conv → BatchNorm → ReLU6` in training, two passes over the activations each way instead of burn's chain of
//! reductions and element-wise operations (each a new tensor).
//!
//! Forward, per channel over its `N·H·W` values: `x̂ = (x - mean)·invstd` with the biased variance,
//! `z = γ·x̂ + β`, `y = clamp(z, 0, 6)` with ReLU6. Backward (PyTorch's): `dz = dy` where `0 < z < 6` (ReLU6's
//! gradient, zero at the clamp edges) and
//! `dx = γ·invstd/M · (M·dz - Σdz - x̂·Σ(dz·x̂))`, `dγ = Σ dz·x̂`, `dβ = Σ dz`.

use rayon::prelude::*;

use crate::KernelError;

/// ReLU6's upper clamp.
const RELU6_MAX: f32 = 6.0;

/// `N` images of `C` channel planes of `plane` values (NCHW).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelShape {
    /// Images.
    pub batch: usize,
    /// Channels.
    pub channels: usize,
    /// Values per channel plane (`H·W`).
    pub plane: usize,
}

impl ChannelShape {
    fn len(&self) -> usize {
        self.batch * self.channels * self.plane
    }

    fn check(&self, what: &str, values: usize, per_channel: &[usize]) -> Result<(), KernelError> {
        if values != self.len() || per_channel.iter().any(|&n| n != self.channels) || self.len() == 0 {
            return Err(KernelError::Shape(format!(
                "batch norm {what} over {self:?}: {values} values, per-channel lengths {per_channel:?}"
            )));
        }
        Ok(())
    }

    /// The planes of channel `c`, image by image.
    fn planes<'a>(&self, values: &'a [f32], c: usize) -> impl Iterator<Item = &'a [f32]> {
        (0..self.batch).map(move |n| &values[(n * self.channels + c) * self.plane..][..self.plane])
    }
}

/// Per channel, the batch mean and the biased variance (two passes: the mean, then the squared deviations).
pub fn channel_stats(x: &[f32], shape: ChannelShape) -> Result<(Vec<f32>, Vec<f32>), KernelError> {
    shape.check("statistics", x.len(), &[])?;
    let count = (shape.batch * shape.plane) as f64;
    let stats: Vec<(f32, f32)> = (0..shape.channels)
        .into_par_iter()
        .map(|c| {
            let sum: f64 = shape.planes(x, c).map(|p| sums(p, p, |v, _| (v, 0.0)).0).sum();
            let mean = (sum / count) as f32;
            let squares: f64 = shape
                .planes(x, c)
                .map(|p| {
                    sums(p, p, |v, _| {
                        let d = v - mean;
                        (d * d, 0.0)
                    })
                    .0
                })
                .sum();
            (mean, (squares / count) as f32)
        })
        .collect();
    Ok(stats.into_iter().unzip())
}

/// `(Σ u_i, Σ v_i)` with `(u_i, v_i) = f(a_i, b_i)`, in f64 over chunks summed in f32 (eight lanes, so that it
/// vectorises).
fn sums(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> (f32, f32)) -> (f64, f64) {
    const LANES: usize = 8;
    const CHUNK: usize = 256;
    let (mut total_u, mut total_v) = (0f64, 0f64);
    for (ca, cb) in a.chunks(CHUNK).zip(b.chunks(CHUNK)) {
        let (mut su, mut sv) = ([0f32; LANES], [0f32; LANES]);
        for (i, (&x, &y)) in ca.iter().zip(cb).enumerate() {
            let (u, v) = f(x, y);
            su[i % LANES] += u;
            sv[i % LANES] += v;
        }
        total_u += su.iter().map(|&v| f64::from(v)).sum::<f64>();
        total_v += sv.iter().map(|&v| f64::from(v)).sum::<f64>();
    }
    (total_u, total_v)
}

/// `1 / sqrt(var + eps)` per channel.
fn inv_std(var: &[f32], eps: f64) -> Vec<f32> {
    var.iter().map(|&v| (1.0 / (f64::from(v) + eps).sqrt()) as f32).collect()
}

/// The train-mode BatchNorm (+ ReLU6) output for the batch statistics `mean`, `var`.
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_forward(
    x: &[f32],
    shape: ChannelShape,
    gamma: &[f32],
    beta: &[f32],
    (mean, var): (&[f32], &[f32]),
    eps: f64,
    relu6: bool,
) -> Result<Vec<f32>, KernelError> {
    shape.check("forward", x.len(), &[gamma.len(), beta.len(), mean.len(), var.len()])?;
    let invstd = inv_std(var, eps);
    let mut y = vec![0f32; x.len()];
    y.par_chunks_mut(shape.plane).zip(x.par_chunks(shape.plane)).enumerate().for_each(|(p, (out, src))| {
        let c = p % shape.channels;
        let scale = gamma[c] * invstd[c];
        let shift = beta[c] - mean[c] * scale;
        for (o, &v) in out.iter_mut().zip(src) {
            let z = v * scale + shift;
            *o = if relu6 { z.clamp(0.0, RELU6_MAX) } else { z };
        }
    });
    Ok(y)
}

/// `(dx, dγ, dβ)`: the gradients of the input `[N, C, H, W]`, of γ and of β (`[C]` each).
pub type BatchNormGrads = (Vec<f32>, Vec<f32>, Vec<f32>);

/// The gradients `(dx, dγ, dβ)` of [`batch_norm_forward`] from the output gradient `dy`.
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_backward(
    x: &[f32],
    dy: &[f32],
    shape: ChannelShape,
    gamma: &[f32],
    beta: &[f32],
    (mean, var): (&[f32], &[f32]),
    eps: f64,
    relu6: bool,
) -> Result<BatchNormGrads, KernelError> {
    shape.check("backward", x.len(), &[gamma.len(), beta.len(), mean.len(), var.len()])?;
    shape.check("backward (output gradient)", dy.len(), &[])?;
    let invstd = inv_std(var, eps);
    // dz where ReLU6 passes the gradient (0 < z < 6), with z recomputed from x.
    let dz = |c: usize, v: f32, g: f32| {
        if relu6 {
            let z = (v - mean[c]) * invstd[c] * gamma[c] + beta[c];
            if z > 0.0 && z < RELU6_MAX { g } else { 0.0 }
        } else {
            g
        }
    };
    // Pass 1, per channel: Σdz and Σdz·(x - mean).
    let reductions: Vec<(f64, f64)> = (0..shape.channels)
        .into_par_iter()
        .map(|c| {
            let (mut sum, mut sum_dev) = (0f64, 0f64);
            for (xp, gp) in shape.planes(x, c).zip(shape.planes(dy, c)) {
                let (s, q) = sums(gp, xp, |g, v| {
                    let d = dz(c, v, g);
                    (d, d * (v - mean[c]))
                });
                sum += s;
                sum_dev += q;
            }
            (sum, sum_dev)
        })
        .collect();
    let count = (shape.batch * shape.plane) as f64;
    let mut d_gamma = vec![0f32; shape.channels];
    let mut d_beta = vec![0f32; shape.channels];
    // dx = a·dz - b - k·(x - mean) with a = γ·invstd, b = a·Σdz/M, k = a·invstd·Σ(dz·x̂)/M.
    let mut coefficients = vec![(0f32, 0f32, 0f32); shape.channels];
    for (c, &(sum, sum_dev)) in reductions.iter().enumerate() {
        let is = f64::from(invstd[c]);
        let sum_xhat = is * sum_dev;
        d_beta[c] = sum as f32;
        d_gamma[c] = sum_xhat as f32;
        let a = f64::from(gamma[c]) * is;
        coefficients[c] = (a as f32, (a * sum / count) as f32, (a * is * sum_xhat / count) as f32);
    }
    let mut dx = vec![0f32; x.len()];
    dx.par_chunks_mut(shape.plane).enumerate().for_each(|(p, out)| {
        let c = p % shape.channels;
        let (a, b, k) = coefficients[c];
        let (xp, gp) = (&x[p * shape.plane..][..shape.plane], &dy[p * shape.plane..][..shape.plane]);
        for ((o, &v), &g) in out.iter_mut().zip(xp).zip(gp) {
            *o = a * dz(c, v, g) - b - k * (v - mean[c]);
        }
    });
    Ok((dx, d_gamma, d_beta))
}
