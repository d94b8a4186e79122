//! The mini-ViT's transformer encoder layer on the packed GEMM: PyTorch's `nn.TransformerEncoderLayer` in eval
//! mode (post-norm, ReLU, no dropout), `x = LN1(x + MHA(x)); x = LN2(x + W2 relu(W1 x + b1) + b2)`, with
//! multi-head attention `softmax(Q Kᵀ / √d) V` per head.
//!
//! Tokens are kept feature-major, `[E][S]` (each feature a row over the sequence), so that every linear layer
//! is one GEMM with its packed weight as the left operand, and LayerNorm and softmax run along contiguous rows
//! or vectorise across tokens.

use crate::KernelError;
use rayon::prelude::*;

use crate::gemm::{COL_ALIGN, PackedLhs, gemm, gemm_parallel};
use crate::head::exp_f32;

/// A linear layer `y = W x + b` (PyTorch's `weight` `[out, in]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    weight: PackedLhs,
    bias: Vec<f32>,
}

impl Linear {
    /// From PyTorch's layout: `weight` `[d_out, d_in]` and `bias` `[d_out]`.
    pub fn new(d_in: usize, d_out: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        if d_in == 0 || d_out == 0 || weight.len() != d_in * d_out || bias.len() != d_out {
            return Err(KernelError::Shape(format!(
                "linear {d_in} -> {d_out}: weight {} values, bias {}",
                weight.len(),
                bias.len()
            )));
        }
        Ok(Self { weight: PackedLhs::from_fn(d_out, d_in, |o, i| weight[o * d_in + i]), bias: bias.to_vec() })
    }

    /// `out[o][t] = Σ_i W[o][i]·x[i][t] + b[o]` for `s` tokens; `x` and `out` are feature-major at row stride
    /// `ld` (at least `s` rounded up to [`COL_ALIGN`]).
    fn apply(&self, x: &[f32], s: usize, ld: usize, out: &mut Vec<f32>) {
        crate::grow(out, self.weight.padded_rows() * ld);
        gemm_parallel(&self.weight, x, ld, s, out, ld);
        for (row, &b) in out.chunks_exact_mut(ld).zip(&self.bias) {
            row[..s].iter_mut().for_each(|v| *v += b);
        }
    }
}

/// LayerNorm over the features of each token: `γ (x - mean) / √(var + eps) + β`, biased variance.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerNorm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    eps: f32,
}

impl LayerNorm {
    /// `gamma` and `beta` `[E]`.
    pub fn new(gamma: &[f32], beta: &[f32], eps: f32) -> Result<Self, KernelError> {
        if gamma.is_empty() || gamma.len() != beta.len() {
            return Err(KernelError::Shape(format!("layer norm: gamma {} values, beta {}", gamma.len(), beta.len())));
        }
        Ok(Self { gamma: gamma.to_vec(), beta: beta.to_vec(), eps })
    }

    /// `x` (`[E][ld]`, tokens `0..s`) normalised in place; `stats` is scratch.
    fn apply(&self, x: &mut [f32], s: usize, ld: usize, stats: &mut Vec<f32>) {
        let e = self.gamma.len();
        stats.clear();
        stats.resize(2 * s, 0.0);
        let (mean, var) = stats.split_at_mut(s);
        for row in x.chunks_exact(ld).take(e) {
            mean.iter_mut().zip(&row[..s]).for_each(|(m, &v)| *m += v);
        }
        let inv_e = 1.0 / e as f32;
        mean.iter_mut().for_each(|m| *m *= inv_e);
        for row in x.chunks_exact(ld).take(e) {
            var.iter_mut().zip(&row[..s]).zip(&*mean).for_each(|((q, &v), &m)| *q += (v - m) * (v - m));
        }
        // var becomes 1 / √(var + eps).
        var.iter_mut().for_each(|q| *q = 1.0 / (*q * inv_e + self.eps).sqrt());
        for ((row, &g), &b) in x.chunks_exact_mut(ld).zip(&self.gamma).zip(&self.beta) {
            let values = row[..s].iter_mut().zip(&*mean).zip(&*var);
            values.for_each(|((v, &m), &r)| *v = (*v - m) * r * g + b);
        }
    }
}

/// One encoder layer's weights.
#[derive(Clone, Debug, PartialEq)]
pub struct EncoderLayer {
    /// `self_attn.in_proj`: q, k and v stacked, `3E x E`.
    pub in_proj: Linear,
    /// `self_attn.out_proj`, `E x E`.
    pub out_proj: Linear,
    /// `linear1`, `F x E`.
    pub linear1: Linear,
    /// `linear2`, `E x F`.
    pub linear2: Linear,
    /// `norm1`.
    pub norm1: LayerNorm,
    /// `norm2`.
    pub norm2: LayerNorm,
    /// Attention heads.
    pub heads: usize,
}

/// Buffers of [`EncoderLayer::forward`], reused across layers.
#[derive(Default)]
pub struct Scratch {
    qkv: Vec<f32>,
    heads: Vec<HeadScratch>,
    context: Vec<f32>,
    projected: Vec<f32>,
    hidden: Vec<f32>,
    stats: Vec<f32>,
}

/// One attention head's buffers (the heads run in parallel).
#[derive(Default)]
struct HeadScratch {
    scores: Vec<f32>,
    q_scaled: Vec<f32>,
    stats: Vec<f32>,
    head_out: Vec<f32>,
}

impl EncoderLayer {
    /// The embedding width `E`.
    pub fn width(&self) -> usize {
        self.norm1.gamma.len()
    }

    /// Checks that the parts fit together (`E` divisible by the heads, every shape consistent).
    pub fn check(&self) -> Result<(), KernelError> {
        let e = self.width();
        let f = self.linear1.weight.rows();
        let fits = self.heads > 0
            && e.is_multiple_of(self.heads)
            && (self.in_proj.weight.rows(), self.in_proj.weight.depth()) == (3 * e, e)
            && (self.out_proj.weight.rows(), self.out_proj.weight.depth()) == (e, e)
            && self.linear1.weight.depth() == e
            && (self.linear2.weight.rows(), self.linear2.weight.depth()) == (e, f)
            && self.norm2.gamma.len() == e;
        if fits { Ok(()) } else { Err(KernelError::Shape("transformer layer parts do not fit together".into())) }
    }

    /// Row stride of the feature-major tokens of a sequence of `s`: `s` rounded up to [`COL_ALIGN`].
    pub fn stride(s: usize) -> usize {
        s.div_ceil(COL_ALIGN) * COL_ALIGN
    }

    /// # Shapes
    /// `x` `[E][ld]` (feature-major, tokens `0..s`, `ld` = [`EncoderLayer::stride`]) → the same, in place
    pub fn forward(&self, x: &mut [f32], s: usize, scratch: &mut Scratch) -> Result<(), KernelError> {
        let (e, ld) = (self.width(), Self::stride(s));
        if s == 0 || x.len() < e * ld {
            return Err(KernelError::Shape(format!("transformer input has {} values for {e}x{s}", x.len())));
        }
        let Scratch { qkv, heads, context, projected, hidden, stats } = scratch;
        let hd = e / self.heads;
        let scale = 1.0 / (hd as f32).sqrt();
        self.in_proj.apply(x, s, ld, qkv); // [3E][ld]
        crate::grow(context, e * ld);
        heads.resize_with(self.heads, HeadScratch::default);
        // Each head writes its own hd rows of the context.
        let qkv: &[f32] = qkv;
        context[..e * ld].par_chunks_mut(hd * ld).zip(heads.par_iter_mut()).enumerate().for_each(
            |(h, (context_rows, scratch))| {
                let HeadScratch { scores, q_scaled, stats, head_out } = scratch;
                let row = |part: usize, d: usize| &qkv[(part * e + h * hd + d) * ld..][..s];
                // scoresᵀ[j][i] = k_j · q_i / √d: K (`s x hd`) packed as the left operand, the scaled rows of Q
                // as the right (the products and their order are those of q_i · k_j).
                let k = PackedLhs::from_fn(s, hd, |j, d| row(1, d)[j]);
                q_scaled.clear();
                q_scaled.resize(hd * ld, 0.0);
                for (d, dst) in q_scaled.chunks_exact_mut(ld).enumerate() {
                    dst[..s].iter_mut().zip(row(0, d)).for_each(|(o, &v)| *o = v * scale);
                }
                crate::grow(scores, k.padded_rows() * ld);
                gemm(&k, q_scaled, ld, s, scores, ld);
                // Softmax over the keys j (rows) of each query i (column): Pᵀ.
                pulp::Arch::new().dispatch(ColumnSoftmax { scores, s, ld, stats });
                // context[d][i] = Σ_j v_j[d]·Pᵀ[j][i]: V (`hd x s`) packed as the left operand, Pᵀ as the
                // right, the output written as the context's rows.
                let v = PackedLhs::from_fn(hd, s, |d, j| row(2, d)[j]);
                crate::grow(head_out, v.padded_rows() * ld);
                gemm(&v, scores, ld, s, head_out, ld);
                context_rows.copy_from_slice(&head_out[..hd * ld]);
            },
        );
        self.out_proj.apply(context, s, ld, projected);
        add_rows(x, projected, e, s, ld);
        self.norm1.apply(x, s, ld, stats);
        self.linear1.apply(x, s, ld, hidden);
        hidden.iter_mut().for_each(|v| *v = v.max(0.0));
        self.linear2.apply(hidden, s, ld, projected);
        add_rows(x, projected, e, s, ld);
        self.norm2.apply(x, s, ld, stats);
        Ok(())
    }
}

/// The softmax over the first `s` rows (row stride `ld`) of each of the first `s` columns of `scores`, in place,
/// with the widest SIMD the CPU has (the loops run across columns, so they vectorise); `stats` is scratch.
struct ColumnSoftmax<'a> {
    scores: &'a mut [f32],
    s: usize,
    ld: usize,
    stats: &'a mut Vec<f32>,
}

impl pulp::WithSimd for ColumnSoftmax<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self { scores, s, ld, stats } = self;
        column_softmax(scores, s, ld, stats);
    }
}

/// [`ColumnSoftmax`]'s loops: no closures, which would not inherit the caller's SIMD target features.
#[inline(always)]
fn column_softmax(scores: &mut [f32], s: usize, ld: usize, stats: &mut Vec<f32>) {
    stats.clear();
    stats.resize(2 * s, 0.0);
    let (max, sum) = stats.split_at_mut(s);
    max.copy_from_slice(&scores[..s]);
    for row in scores.chunks_exact(ld).take(s).skip(1) {
        for (m, &v) in max.iter_mut().zip(&row[..s]) {
            *m = m.max(v);
        }
    }
    for row in scores.chunks_exact_mut(ld).take(s) {
        for ((v, &m), total) in row[..s].iter_mut().zip(&*max).zip(sum.iter_mut()) {
            *v = exp_f32(*v - m);
            *total += *v;
        }
    }
    for total in sum.iter_mut() {
        *total = 1.0 / *total;
    }
    for row in scores.chunks_exact_mut(ld).take(s) {
        for (v, &inv) in row[..s].iter_mut().zip(&*sum) {
            *v *= inv;
        }
    }
}

/// `x[r][..s] += y[r][..s]` for the first `rows` rows at stride `ld`.
fn add_rows(x: &mut [f32], y: &[f32], rows: usize, s: usize, ld: usize) {
    for (a, b) in x.chunks_exact_mut(ld).zip(y.chunks_exact(ld)).take(rows) {
        a[..s].iter_mut().zip(&b[..s]).for_each(|(a, &b)| *a += b);
    }
}
