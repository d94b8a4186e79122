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
/// Values summed in f32 before the sum goes into f64.
const SUM_BLOCK: usize = 1024;
/// Independent f32 accumulators in a block (four AVX2 or two AVX-512 registers).
const SUM_LANES: usize = 32;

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

/// `(Σ u_i, Σ v_i)` with `(u_i, v_i) = f(a_i, b_i)` (`a` and `b` of one length): blocks of [`SUM_BLOCK`] values
/// summed in f32 over [`SUM_LANES`] independent lanes (so that it vectorises), the blocks' sums added in f64.
fn sums(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> (f32, f32)) -> (f64, f64) {
    let (mut total_u, mut total_v) = (0f64, 0f64);
    for (ca, cb) in a.chunks(SUM_BLOCK).zip(b.chunks(SUM_BLOCK)) {
        let (lanes_a, rest_a) = ca.as_chunks::<SUM_LANES>();
        let (lanes_b, rest_b) = cb.as_chunks::<SUM_LANES>();
        let (mut su, mut sv) = ([0f32; SUM_LANES], [0f32; SUM_LANES]);
        for (xa, xb) in lanes_a.iter().zip(lanes_b) {
            for l in 0..SUM_LANES {
                let (u, v) = f(xa[l], xb[l]);
                su[l] += u;
                sv[l] += v;
            }
        }
        for (&x, &y) in rest_a.iter().zip(rest_b) {
            let (u, v) = f(x, y);
            su[0] += u;
            sv[0] += v;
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

/// A channel's normalisation as one multiply-add, `z = x·scale + shift` (`scale = γ·invstd`,
/// `shift = β - mean·scale`), the same in the forward pass and in the backward's ReLU6 mask.
#[derive(Clone, Copy)]
struct Affine {
    scale: f32,
    shift: f32,
}

impl Affine {
    fn per_channel(gamma: &[f32], beta: &[f32], mean: &[f32], var: &[f32], eps: f64) -> Vec<Self> {
        let invstd = inv_std(var, eps);
        (0..gamma.len())
            .map(|c| {
                let scale = gamma[c] * invstd[c];
                Affine { scale, shift: beta[c] - mean[c] * scale }
            })
            .collect()
    }

    /// `dz` from `dy` at input `v`: ReLU6 passes the gradient where `0 < z < 6`.
    #[inline(always)]
    fn relu6_grad(self, v: f32, g: f32) -> f32 {
        let z = v * self.scale + self.shift;
        if z > 0.0 && z < RELU6_MAX { g } else { 0.0 }
    }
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
    let affine = Affine::per_channel(gamma, beta, mean, var, eps);
    let mut y = crate::buffers::zeroed(x.len());
    y.par_chunks_mut(shape.plane).zip(x.par_chunks(shape.plane)).enumerate().for_each(|(p, (out, src))| {
        let Affine { scale, shift } = affine[p % shape.channels];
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
    let affine = Affine::per_channel(gamma, beta, mean, var, eps);
    // Pass 1, per channel: Σdz and Σdz·(x - mean), with dz = dy where ReLU6 passes it (z recomputed from x).
    let reductions: Vec<(f64, f64)> = (0..shape.channels)
        .into_par_iter()
        .map(|c| {
            let (mut sum, mut sum_dev) = (0f64, 0f64);
            let (af, m) = (affine[c], mean[c]);
            for (xp, gp) in shape.planes(x, c).zip(shape.planes(dy, c)) {
                let (s, q) = if relu6 {
                    sums(gp, xp, |g, v| {
                        let d = af.relu6_grad(v, g);
                        (d, d * (v - m))
                    })
                } else {
                    sums(gp, xp, |g, v| (g, g * (v - m)))
                };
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
    let mut dx = crate::buffers::zeroed(x.len());
    dx.par_chunks_mut(shape.plane).enumerate().for_each(|(p, out)| {
        let c = p % shape.channels;
        let ((a, b, k), af, m) = (coefficients[c], affine[c], mean[c]);
        let (xp, gp) = (&x[p * shape.plane..][..shape.plane], &dy[p * shape.plane..][..shape.plane]);
        let values = out.iter_mut().zip(xp).zip(gp);
        if relu6 {
            values.for_each(|((o, &v), &g)| *o = a * af.relu6_grad(v, g) - b - k * (v - m));
        } else {
            values.for_each(|((o, &v), &g)| *o = a * g - b - k * (v - m));
        }
    });
    Ok((dx, d_gamma, d_beta))
}
