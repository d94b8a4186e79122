//! `nn.TransformerEncoderLayer(d_model=48, nhead=4, dim_feedforward=1024)`: post-norm, ReLU, eval mode
//! (dropout is the identity), spec §1.4 step 4.

use burn::module::Module;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::{Device, Distribution, Tensor, TensorData};

use uwdepth_kernels::transformer as cpu;

use crate::cpu_stage::{kernel, values};
use crate::error::{ModelError, Result};
use crate::export::Exporter;
use crate::layers::{LN_EPS, layer_norm_from, linear, linear_from};
use crate::state_dict::StateDict;

/// Embedding width of the mini-ViT.
pub const EMBEDDING_DIM: usize = 48;
/// Attention heads.
pub const NUM_HEADS: usize = 4;
/// Hidden width of the feed-forward block.
pub const FEEDFORWARD_DIM: usize = 1024;
/// `nn.TransformerEncoderLayer`'s dropout probability in train mode.
pub const TRAIN_DROPOUT: f64 = 0.1;

/// Inverted dropout: zero each value with probability `p` and scale the rest by `1 / (1 - p)`; identity at `p ≤ 0`
/// (and for a NaN `p`), all zeros at `p ≥ 1` (as PyTorch's `dropout` at `p = 1`).
///
/// On the CPU (burn-flex, with or without autodiff) the mask is drawn by every thread
/// ([`uwdepth_kernels::dropout`]) from a seed drawn from burn's generator, so `Device::seed` still makes it
/// reproducible; elsewhere by burn's `random_like`.
pub fn dropout<const D: usize>(x: Tensor<D>, p: f64) -> Tensor<D> {
    if p.is_nan() || p <= 0.0 {
        return x;
    }
    if p >= 1.0 {
        return x.zeros_like();
    }
    let keep = 1.0 - p;
    let device = x.device();
    #[cfg(feature = "train")]
    let on_cpu = device == Device::flex() || device == Device::flex().autodiff();
    #[cfg(not(feature = "train"))]
    let on_cpu = device == Device::flex();
    if on_cpu {
        let shape = x.shape();
        let mask = uwdepth_kernels::dropout::dropout_mask(shape.num_elements(), keep, mask_seed(&device));
        return x * Tensor::from_data(TensorData::new(mask, shape), &device);
    }
    let mask = x.random_like(Distribution::Bernoulli(keep));
    (x * mask).mul_scalar(1.0 / keep)
}

/// Bits of a uniform f32 in [0, 1) that [`mask_seed`] uses (its mantissa).
const UNIFORM_BITS: u32 = 24;

/// A 48-bit seed from two of burn's uniform draws on `device`.
fn mask_seed(device: &Device) -> u64 {
    let draws = Tensor::<1>::random([2], Distribution::Uniform(0.0, 1.0), device).into_data().convert::<f32>();
    let bits = |u: f32| (f64::from(u) * f64::from(1u32 << UNIFORM_BITS)) as u64;
    let draws: Vec<f32> = draws.iter::<f32>().collect();
    draws.iter().fold(0, |seed, &u| (seed << UNIFORM_BITS) | bits(u))
}

/// One post-norm encoder layer. Field names follow the PyTorch keys (`self_attn.in_proj_*` is one Linear
/// producing q, k and v stacked).
#[derive(Module, Debug)]
pub struct TransformerEncoderLayer {
    in_proj: Linear,
    out_proj: Linear,
    linear1: Linear,
    linear2: Linear,
    norm1: LayerNorm,
    norm2: LayerNorm,
}

impl TransformerEncoderLayer {
    /// Writes `prefix.*` in PyTorch layout (`in_proj` as `self_attn.in_proj_weight` / `in_proj_bias`).
    pub fn export(&self, ex: &mut Exporter, prefix: &str) {
        let attn = format!("{prefix}.self_attn");
        ex.linear_as(&format!("{attn}.in_proj_weight"), &format!("{attn}.in_proj_bias"), &self.in_proj);
        ex.linear(&format!("{prefix}.self_attn.out_proj"), &self.out_proj);
        ex.linear(&format!("{prefix}.linear1"), &self.linear1);
        ex.linear(&format!("{prefix}.linear2"), &self.linear2);
        ex.layer_norm(&format!("{prefix}.norm1"), &self.norm1);
        ex.layer_norm(&format!("{prefix}.norm2"), &self.norm2);
    }

    /// Loads `prefix.{self_attn,linear1,linear2,norm1,norm2}.*`.
    pub fn from_state_dict(sd: &mut StateDict, prefix: &str, device: &Device) -> Result<Self> {
        let e = EMBEDDING_DIM;
        let w = sd.require(&format!("{prefix}.self_attn.in_proj_weight"), &[3 * e, e])?;
        let b = sd.require(&format!("{prefix}.self_attn.in_proj_bias"), &[3 * e])?;
        Ok(Self {
            in_proj: linear(w, b, device),
            out_proj: linear_from(sd, &format!("{prefix}.self_attn.out_proj"), e, e, device)?,
            linear1: linear_from(sd, &format!("{prefix}.linear1"), e, FEEDFORWARD_DIM, device)?,
            linear2: linear_from(sd, &format!("{prefix}.linear2"), FEEDFORWARD_DIM, e, device)?,
            norm1: layer_norm_from(sd, &format!("{prefix}.norm1"), e, device)?,
            norm2: layer_norm_from(sd, &format!("{prefix}.norm2"), e, device)?,
        })
    }

    /// The same layer for the CPU kernels ([`uwdepth_kernels::transformer`], eval mode only).
    pub fn cpu_kernel(&self) -> Result<cpu::EncoderLayer> {
        let layer = cpu::EncoderLayer {
            in_proj: cpu_linear(&self.in_proj)?,
            out_proj: cpu_linear(&self.out_proj)?,
            linear1: cpu_linear(&self.linear1)?,
            linear2: cpu_linear(&self.linear2)?,
            norm1: cpu_layer_norm(&self.norm1)?,
            norm2: cpu_layer_norm(&self.norm2)?,
            heads: NUM_HEADS,
        };
        layer.check().map_err(kernel)?;
        Ok(layer)
    }

    /// `dropout_p` is applied where PyTorch applies it in train mode (attention weights, after attention, inside
    /// the FFN, after the FFN); 0 in eval mode.
    ///
    /// # Shapes
    /// `[N, S, E]` → `[N, S, E]` (batch-first here; the reference's sequence-first layout only transposes the same
    /// computation)
    pub fn forward(&self, x: Tensor<3>, dropout_p: f64) -> Tensor<3> {
        let attn = dropout(self.self_attention(x.clone(), dropout_p), dropout_p);
        let x = self.norm1.forward(x + attn);
        let hidden = dropout(relu(self.linear1.forward(x.clone())), dropout_p);
        let ff = dropout(self.linear2.forward(hidden), dropout_p);
        self.norm2.forward(x + ff)
    }

    fn self_attention(&self, x: Tensor<3>, dropout_p: f64) -> Tensor<3> {
        let [n, s, e] = x.dims();
        let head_dim = e / NUM_HEADS;
        let qkv = self.in_proj.forward(x); // [N, S, 3E]
        let heads = |part: usize| {
            qkv.clone()
                .narrow(2, part * e, e) // [N, S, E]
                .reshape([n, s, NUM_HEADS, head_dim])
                .swap_dims(1, 2) // [N, heads, S, head_dim]
        };
        let (q, k, v) = (heads(0), heads(1), heads(2));
        let scale = 1.0 / (head_dim as f64).sqrt();
        let scores = q.matmul(k.swap_dims(2, 3)).mul_scalar(scale); // [N, heads, S, S]
        let context = dropout(softmax(scores, 3), dropout_p).matmul(v); // [N, heads, S, head_dim]
        self.out_proj.forward(context.swap_dims(1, 2).reshape([n, s, e]))
    }
}

/// burn's `Linear` (weight `[in, out]`) as the kernels' (PyTorch's `[out, in]`).
fn cpu_linear(l: &Linear) -> Result<cpu::Linear> {
    let [d_in, d_out] = l.weight.dims();
    let w = values(l.weight.val())?;
    let transposed: Vec<f32> = (0..d_out * d_in).map(|k| w[(k % d_in) * d_out + k / d_in]).collect();
    let bias = match &l.bias {
        Some(b) => values(b.val())?,
        None => vec![0.0; d_out],
    };
    cpu::Linear::new(d_in, d_out, &transposed, &bias).map_err(kernel)
}

fn cpu_layer_norm(n: &LayerNorm) -> Result<cpu::LayerNorm> {
    let gamma = values(n.gamma.val())?;
    let beta = match &n.beta {
        Some(b) => values(b.val())?,
        None => return Err(ModelError::Input("a LayerNorm without its bias".into())),
    };
    cpu::LayerNorm::new(&gamma, &beta, LN_EPS as f32).map_err(kernel)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dropout_is_the_identity_at_zero_zeros_at_one_and_keeps_the_scale_between() {
        let device = Device::flex();
        let x = Tensor::<2>::ones([100, 100], &device);
        let values = |t: Tensor<2>| t.into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(values(dropout(x.clone(), 0.0)), values(x.clone()));
        assert_eq!(values(dropout(x.clone(), f64::NAN)), values(x.clone()));
        assert!(values(dropout(x.clone(), 1.0)).iter().all(|&v| v == 0.0));
        assert!(values(dropout(x.clone(), 1.5)).iter().all(|&v| v == 0.0));
        let kept = values(dropout(x, 0.25));
        assert!(kept.iter().all(|&v| v == 0.0 || (v - 4.0 / 3.0).abs() < 1e-6));
        let mean = kept.iter().map(|&v| f64::from(v)).sum::<f64>() / kept.len() as f64;
        // 10 000 values: the mean's standard deviation is about 0.006.
        assert!((mean - 1.0).abs() < 0.03, "mean {mean}");
    }
}
