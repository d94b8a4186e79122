//! The backward pass of UDFNet's head ([`BinHead`]: the 1x1 `conv_out`, the softmax over bins and the bin
//! mixture) for training, per pixel block without the `n_bins x H x W` probability tensor: the block's logits are
//! recomputed, and with `p = softmax(logits)`, `d = Σ_b p_b·c_b` and the depth gradient `g`,
//! `∂/∂logit_b = g·p_b·(c_b - d)`, `∂/∂c_b = Σ g·p_b`, the bias gradient the sum of the former, the weight
//! gradient `Σ ∂logits · featuresᵀ` and the feature gradient `Wᵀ · ∂logits`.

use rayon::prelude::*;

use crate::KernelError;
use crate::gemm::{COL_ALIGN, PackedLhs, gemm};
use crate::head::{BinHead, PIXELS, exp_f32};

/// [`BinHead`] with the transposed weights its backward pass needs.
#[derive(Clone, Debug, PartialEq)]
pub struct BinHeadTrain {
    head: BinHead,
    weight_t: PackedLhs,
}

/// The gradients of [`BinHead::forward`] for one image.
#[derive(Clone, Debug, PartialEq)]
pub struct BinHeadGrads {
    /// Of the features, `[channels, pixels]`.
    pub features: Vec<f32>,
    /// Of `conv_out`'s weight, `[n_bins, channels]`.
    pub weight: Vec<f32>,
    /// Of its bias, `[n_bins]`.
    pub bias: Vec<f32>,
    /// Of the bin centres, `[n_bins]`.
    pub centers: Vec<f32>,
}

/// One block's share of the gradients: its feature gradient `[channels, width]`, the weight gradient
/// `[n_bins (padded), channels (padded to the GEMM width)]`, the bias and centre gradients.
type BlockGrads = (Vec<f32>, Vec<f32>, Vec<f64>, Vec<f64>);

impl BinHeadTrain {
    /// As [`BinHead::new`].
    pub fn new(n_bins: usize, channels: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        let head = BinHead::new(n_bins, channels, weight, bias)?;
        let weight_t = PackedLhs::from_fn(channels, n_bins, |c, b| weight[b * channels + c]);
        Ok(Self { head, weight_t })
    }

    /// The head itself, for the forward pass.
    pub fn head(&self) -> &BinHead {
        &self.head
    }

    /// The gradients from the depth gradient `grad` of one image.
    ///
    /// # Shapes
    /// features `[channels, pixels]`, centres `[n_bins]`, grad `[pixels]` → [`BinHeadGrads`]
    pub fn backward(
        &self,
        features: &[f32],
        pixels: usize,
        centers: &[f32],
        grad: &[f32],
    ) -> Result<BinHeadGrads, KernelError> {
        let (n_bins, channels) = (self.head.weight.rows(), self.head.weight.depth());
        if features.len() != channels * pixels || centers.len() != n_bins || grad.len() != pixels {
            return Err(KernelError::Shape(format!(
                "head backward expects {channels}x{pixels} features, {n_bins} centres and {pixels} gradients, got \
                 {}, {} and {}",
                features.len(),
                centers.len(),
                grad.len()
            )));
        }
        let ch_cols = channels.div_ceil(COL_ALIGN) * COL_ALIGN;
        let blocks: Vec<BlockGrads> = (0..pixels.div_ceil(PIXELS))
            .into_par_iter()
            .map(|i| self.block(features, pixels, centers, grad, i * PIXELS))
            .collect();
        let mut out = BinHeadGrads {
            features: crate::buffers::for_overwrite(channels * pixels),
            weight: vec![0f32; n_bins * channels],
            bias: vec![0f32; n_bins],
            centers: vec![0f32; n_bins],
        };
        // Each channel's row of the feature gradient gathered from the blocks by its own task (serial, this
        // was a 15 MB copy on the calling thread per step).
        out.features.par_chunks_exact_mut(pixels.max(1)).enumerate().for_each(|(c, row)| {
            for (dst, (dfeat, ..)) in row.chunks_mut(PIXELS).zip(&blocks) {
                let width = dst.len();
                dst.copy_from_slice(&dfeat[c * width..][..width]);
            }
        });
        let (mut weight, mut bias, mut cent) = (vec![0f64; n_bins * ch_cols], vec![0f64; n_bins], vec![0f64; n_bins]);
        for (_, dw, db, dc) in &blocks {
            weight.iter_mut().zip(dw).for_each(|(a, &v)| *a += f64::from(v));
            bias.iter_mut().zip(db).for_each(|(a, v)| *a += v);
            cent.iter_mut().zip(dc).for_each(|(a, v)| *a += v);
        }
        for (row, sums) in out.weight.chunks_exact_mut(channels).zip(weight.chunks_exact(ch_cols)) {
            row.iter_mut().zip(sums).for_each(|(v, &s)| *v = s as f32);
        }
        out.bias = bias.iter().map(|&v| v as f32).collect();
        out.centers = cent.iter().map(|&v| v as f32).collect();
        Ok(out)
    }

    /// The gradients of the block of pixels `p0 ..`.
    fn block(&self, features: &[f32], pixels: usize, centers: &[f32], grad: &[f32], p0: usize) -> BlockGrads {
        let (w, bias) = (&self.head.weight, &self.head.bias);
        let (n_bins, channels) = (w.rows(), w.depth());
        let width = PIXELS.min(pixels - p0);
        let ncols = width.div_ceil(COL_ALIGN) * COL_ALIGN;
        // The block's features, zero-padded to ncols columns, and its logits (bias not yet added).
        let mut feat = vec![0f32; channels * ncols];
        for (c, row) in feat.chunks_exact_mut(ncols).enumerate() {
            row[..width].copy_from_slice(&features[c * pixels + p0..][..width]);
        }
        let mut logits = vec![0f32; w.padded_rows() * ncols];
        gemm(w, &feat, ncols, ncols, &mut logits, ncols);
        let mut g = vec![0f32; ncols];
        g[..width].copy_from_slice(&grad[p0..p0 + width]);
        // Softmax statistics per pixel: the max, Σ e and the depth Σ e·c / Σ e.
        let mut max = vec![f32::NEG_INFINITY; ncols];
        for (row, &b) in logits.chunks_exact(ncols).zip(bias) {
            max.iter_mut().zip(row).for_each(|(m, &l)| *m = m.max(l + b));
        }
        let (mut sum, mut depth) = (vec![0f32; ncols], vec![0f32; ncols]);
        for ((row, &b), &c) in logits.chunks_exact(ncols).zip(bias).zip(centers) {
            for (((s, d), &m), &l) in sum.iter_mut().zip(depth.iter_mut()).zip(&max).zip(row) {
                let e = exp_f32(l + b - m);
                *s += e;
                *d += e * c;
            }
        }
        depth.iter_mut().zip(&sum).for_each(|(d, &s)| *d /= s);
        // ∂logits in place of the logits, and the bias and centre gradients.
        let (mut d_bias, mut d_cent) = (vec![0f64; n_bins], vec![0f64; n_bins]);
        for (b, row) in logits.chunks_exact_mut(ncols).take(n_bins).enumerate() {
            let (bb, cb) = (bias[b], centers[b]);
            let (mut sum_gp, mut sum_dl) = (0f32, 0f32);
            for ((((l, &m), &s), &d), &gv) in row.iter_mut().zip(&max).zip(&sum).zip(&depth).zip(&g) {
                let gp = gv * exp_f32(*l + bb - m) / s;
                *l = gp * (cb - d);
                sum_gp += gp;
                sum_dl += *l;
            }
            d_cent[b] = f64::from(sum_gp);
            d_bias[b] = f64::from(sum_dl);
        }
        // The feature gradient Wᵀ·∂logits.
        let mut d_feat = vec![0f32; self.weight_t.padded_rows() * ncols];
        let dl = &logits[..n_bins * ncols];
        let packed_dl = PackedLhs::from_fn(n_bins, ncols, |b, j| dl[b * ncols + j]);
        gemm(&self.weight_t, dl, ncols, ncols, &mut d_feat, ncols);
        let d_feat: Vec<f32> = d_feat.chunks_exact(ncols).take(channels).flat_map(|r| r[..width].to_vec()).collect();
        // The weight gradient ∂logits·featuresᵀ: [n_bins x ncols] · [ncols x channels (padded)].
        let ch_cols = channels.div_ceil(COL_ALIGN) * COL_ALIGN;
        let mut feat_t = vec![0f32; ncols * ch_cols];
        for (c, row) in feat.chunks_exact(ncols).enumerate() {
            for (j, &v) in row.iter().enumerate() {
                feat_t[j * ch_cols + c] = v;
            }
        }
        let mut dw = vec![0f32; packed_dl.padded_rows() * ch_cols];
        gemm(&packed_dl, &feat_t, ch_cols, ch_cols, &mut dw, ch_cols);
        (d_feat, dw, d_bias, d_cent)
    }
}
