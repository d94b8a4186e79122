//! Building burn layers from state-dict tensors (PyTorch layout → burn layout).

use burn::module::{Module, Param};
use burn::nn::conv::Conv2d;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, PaddingConfig2d};
use burn::tensor::{Device, Tensor, TensorData};

use crate::error::Result;
use crate::state_dict::{RawTensor, StateDict};

/// PyTorch's BatchNorm2d epsilon.
pub const BN_EPS: f64 = 1e-5;
/// PyTorch's LayerNorm epsilon (nn.TransformerEncoderLayer default).
pub const LN_EPS: f64 = 1e-5;

/// A tensor on `device` from raw values.
pub fn to_tensor<const D: usize>(raw: RawTensor, device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(raw.data, raw.shape), device)
}

/// Geometry of a convolution.
#[derive(Clone, Copy, Debug)]
pub struct ConvSpec {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Square kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Symmetric zero padding.
    pub padding: usize,
    /// Groups (= channels for depthwise).
    pub groups: usize,
}

impl ConvSpec {
    /// A stride-1, group-1 convolution.
    pub fn new(c_in: usize, c_out: usize, kernel: usize, padding: usize) -> Self {
        Self { c_in, c_out, kernel, stride: 1, padding, groups: 1 }
    }

    /// The PyTorch weight shape `[out, in / groups, k, k]`.
    pub fn weight_shape(&self) -> [usize; 4] {
        [self.c_out, self.c_in / self.groups, self.kernel, self.kernel]
    }
}

/// Train-mode BatchNorm (batch statistics), then ReLU6 if `relu6_after`, with the batch mean and biased variance
/// (detached); on the CPU through uwdepth's kernels ([`crate::train_ops`]).
///
/// # Shapes
/// x `[N, C, H, W]`, gamma and beta `[C]` → (`[N, C, H, W]`, mean `[C]`, variance `[C]`)
pub fn batch_norm_train_act(
    x: Tensor<4>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    eps: f64,
    relu6_after: bool,
) -> (Tensor<4>, Tensor<1>, Tensor<1>) {
    #[cfg(feature = "train")]
    return crate::train_ops::batch_norm_train(x, gamma, beta, eps, relu6_after);
    #[cfg(not(feature = "train"))]
    burn_batch_norm_train_act(x, gamma, beta, eps, relu6_after)
}

/// [`batch_norm_train_act`] by burn's `batch_norm_train` and `relu6`.
pub(crate) fn burn_batch_norm_train_act(
    x: Tensor<4>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    eps: f64,
    relu6_after: bool,
) -> (Tensor<4>, Tensor<1>, Tensor<1>) {
    let out = burn::tensor::module::batch_norm_train(x, gamma, beta, eps);
    let y = if relu6_after { burn::tensor::activation::relu6(out.output) } else { out.output };
    (y, out.mean, out.variance)
}

/// `conv.forward(x)`; in training on the CPU, through uwdepth's kernels where they apply ([`crate::train_ops`]).
pub fn conv_forward(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    #[cfg(feature = "train")]
    return crate::train_ops::conv2d(conv, x);
    #[cfg(not(feature = "train"))]
    conv.forward(x)
}

/// UDFNet's head over the range attention maps `x`: per pixel `Σ_b softmax_b(conv_out(x)) · centers_b`, fused
/// forward and backward on the training kernels.
///
/// # Shapes
/// x `[N, C, H, W]`, centers `[N, n_bins]` → `[N, 1, H, W]`
pub fn bin_head(conv_out: &Conv2d, x: Tensor<4>, centers: Tensor<2>) -> Tensor<4> {
    #[cfg(feature = "train")]
    return crate::train_ops::bin_head(conv_out, x, centers);
    #[cfg(not(feature = "train"))]
    {
        let [n, n_bins] = centers.dims();
        let probs = burn::tensor::activation::softmax(conv_out.forward(x), 1); // [N, n_bins, H, W]
        (probs * centers.reshape([n, n_bins, 1, 1])).sum_dim(1)
    }
}

/// `Tensor::cat(tensors, 1)`: with the `train` feature, on the autodiff CPU device, copied by every thread
/// (`crate::train_ops::cat_channels`).
///
/// # Shapes
/// `[N, C_i, H, W]` → `[N, Σ C_i, H, W]`
pub fn cat_channels(tensors: Vec<Tensor<4>>) -> Tensor<4> {
    #[cfg(feature = "train")]
    return crate::train_ops::cat_channels(tensors);
    #[cfg(not(feature = "train"))]
    Tensor::cat(tensors, 1)
}

/// Whether [`bin_head_folded`] runs on `device`: training on the CPU (with the `train` feature).
pub fn folds_head(device: &Device) -> bool {
    #[cfg(feature = "train")]
    return crate::train_ops::folds_head(device);
    #[cfg(not(feature = "train"))]
    {
        let _ = device;
        false
    }
}

/// The head with the range attention maps folded into `conv_out` (`crate::train_ops::bin_head_folded`); `None`
/// where it does not run ([`folds_head`]) or `conv_out` has no bias.
///
/// # Shapes
/// kernels `[N, 48, C]`, x `[N, C, H, W]`, centers `[N, n_bins]` → `[N, 1, H, W]`
pub fn bin_head_folded(conv_out: &Conv2d, kernels: Tensor<3>, x: Tensor<4>, centers: Tensor<2>) -> Option<Tensor<4>> {
    #[cfg(feature = "train")]
    return crate::train_ops::bin_head_folded(conv_out, kernels, x, centers);
    #[cfg(not(feature = "train"))]
    {
        let _ = (conv_out, kernels, x, centers);
        None
    }
}

/// The spread of each pixel's bin distribution, `σ = sqrt(Σ_b p_b (c_b − d)²)` with `p = softmax(conv_out(x))`
/// and `d` the depth [`bin_head`] returned: a per-pixel uncertainty in metres (inference only, no gradient).
///
/// # Shapes
/// x `[N, 48, H, W]`, centres `[N, n_bins]`, depth `[N, 1, H, W]` → `[N, 1, H, W]`
pub fn bin_spread(conv_out: &Conv2d, x: Tensor<4>, centers: Tensor<2>, depth: Tensor<4>) -> Tensor<4> {
    let [n, n_bins] = centers.dims();
    let probs = burn::tensor::activation::softmax(conv_out.forward(x), 1); // [N, n_bins, H, W]
    let offset = centers.reshape([n, n_bins, 1, 1]) - depth; // [N, n_bins, H, W]
    (probs * offset.clone() * offset).sum_dim(1).sqrt()
}

/// [`conv_forward`] followed by LeakyReLU with `slope` (fused into the 3x3 convolution on the training kernels).
pub fn conv_leaky_forward(conv: &Conv2d, x: Tensor<4>, slope: f64) -> Tensor<4> {
    #[cfg(feature = "train")]
    return crate::train_ops::conv2d_leaky(conv, x, slope);
    #[cfg(not(feature = "train"))]
    burn::tensor::activation::leaky_relu(conv.forward(x), slope)
}

/// A burn `Conv2d` with the given weights.
pub fn conv2d(spec: ConvSpec, weight: RawTensor, bias: RawTensor, device: &Device) -> Conv2d {
    let p = spec.padding;
    Conv2d {
        weight: Param::from_tensor(to_tensor(weight, device)),
        bias: Some(Param::from_tensor(to_tensor(bias, device))),
        stride: [spec.stride; 2],
        kernel_size: [spec.kernel; 2],
        dilation: [1, 1],
        groups: spec.groups,
        padding: PaddingConfig2d::Explicit(p, p, p, p),
    }
}

/// `prefix.weight` and `prefix.bias` of a convolution with bias.
pub fn conv2d_from(sd: &mut StateDict, prefix: &str, spec: ConvSpec, device: &Device) -> Result<Conv2d> {
    let weight = sd.require(&format!("{prefix}.weight"), &spec.weight_shape())?;
    let bias = sd.require(&format!("{prefix}.bias"), &[spec.c_out])?;
    Ok(conv2d(spec, weight, bias, device))
}

/// A bias-free convolution `conv_prefix.weight` followed by BatchNorm `bn_prefix.*` in eval mode, folded into
/// one convolution with bias: `w' = w·γ/√(σ²+ε)`, `b' = β - μ·γ/√(σ²+ε)` (computed in f64).
pub fn conv_bn_folded(
    sd: &mut StateDict,
    conv_prefix: &str,
    bn_prefix: &str,
    spec: ConvSpec,
    device: &Device,
) -> Result<Conv2d> {
    let mut weight = sd.require(&format!("{conv_prefix}.weight"), &spec.weight_shape())?;
    let c = spec.c_out;
    let gamma = sd.require(&format!("{bn_prefix}.weight"), &[c])?;
    let beta = sd.require(&format!("{bn_prefix}.bias"), &[c])?;
    let mean = sd.require(&format!("{bn_prefix}.running_mean"), &[c])?;
    let var = sd.require(&format!("{bn_prefix}.running_var"), &[c])?;
    let per_out = weight.data.len() / c;
    let mut bias = Vec::with_capacity(c);
    for o in 0..c {
        let scale = f64::from(gamma.data[o]) / (f64::from(var.data[o]) + BN_EPS).sqrt();
        for w in &mut weight.data[o * per_out..(o + 1) * per_out] {
            *w = (f64::from(*w) * scale) as f32;
        }
        bias.push((f64::from(beta.data[o]) - f64::from(mean.data[o]) * scale) as f32);
    }
    Ok(conv2d(spec, weight, RawTensor { shape: vec![c], data: bias }, device))
}

/// A burn `Linear` from PyTorch `prefix.weight` (`[out, in]`, transposed here) and `prefix.bias`.
pub fn linear_from(sd: &mut StateDict, prefix: &str, d_in: usize, d_out: usize, device: &Device) -> Result<Linear> {
    let w = sd.require(&format!("{prefix}.weight"), &[d_out, d_in])?;
    let b = sd.require(&format!("{prefix}.bias"), &[d_out])?;
    Ok(linear(w, b, device))
}

/// A burn `Linear` from a PyTorch `[out, in]` weight and bias.
pub fn linear(weight: RawTensor, bias: RawTensor, device: &Device) -> Linear {
    let (d_out, d_in) = (weight.shape[0], weight.shape[1]);
    let mut t = vec![0f32; d_in * d_out];
    for o in 0..d_out {
        for i in 0..d_in {
            t[i * d_out + o] = weight.data[o * d_in + i];
        }
    }
    Linear {
        weight: Param::from_tensor(to_tensor(RawTensor { shape: vec![d_in, d_out], data: t }, device)),
        bias: Some(Param::from_tensor(to_tensor(bias, device))),
    }
}

/// A burn `LayerNorm` from `prefix.weight` / `prefix.bias`.
pub fn layer_norm_from(sd: &mut StateDict, prefix: &str, d: usize, device: &Device) -> Result<LayerNorm> {
    let gamma = sd.require(&format!("{prefix}.weight"), &[d])?;
    let beta = sd.require(&format!("{prefix}.bias"), &[d])?;
    let mut ln = LayerNormConfig::new(d).with_epsilon(LN_EPS).init(device);
    ln.gamma = Param::from_tensor(to_tensor(gamma, device));
    ln.beta = Some(Param::from_tensor(to_tensor(beta, device)));
    Ok(ln)
}

/// BatchNorm2d parameters and running statistics, kept unfolded for training.
#[derive(Module, Debug)]
pub struct BatchNorm2d {
    /// γ.
    pub weight: Param<Tensor<1>>,
    /// β.
    pub bias: Param<Tensor<1>>,
    /// Running mean.
    pub running_mean: Param<Tensor<1>>,
    /// Running (unbiased) variance.
    pub running_var: Param<Tensor<1>>,
}

/// `prefix.{weight,bias,running_mean,running_var}` of a BatchNorm2d with `c` channels.
pub fn batch_norm_from(sd: &mut StateDict, prefix: &str, c: usize, device: &Device) -> Result<BatchNorm2d> {
    let mut get = |name: &str| -> Result<Param<Tensor<1>>> {
        Ok(Param::from_tensor(to_tensor(sd.require(&format!("{prefix}.{name}"), &[c])?, device)))
    };
    Ok(BatchNorm2d {
        weight: get("weight")?,
        bias: get("bias")?,
        // Buffers, not parameters: no gradient, no optimizer state.
        running_mean: get("running_mean")?.set_require_grad(false),
        running_var: get("running_var")?.set_require_grad(false),
    })
}

/// A bias-free convolution `prefix.weight`.
pub fn conv2d_no_bias_from(sd: &mut StateDict, prefix: &str, spec: ConvSpec, device: &Device) -> Result<Conv2d> {
    let weight = sd.require(&format!("{prefix}.weight"), &spec.weight_shape())?;
    let p = spec.padding;
    Ok(Conv2d {
        weight: Param::from_tensor(to_tensor(weight, device)),
        bias: None,
        stride: [spec.stride; 2],
        kernel_size: [spec.kernel; 2],
        dilation: [1, 1],
        groups: spec.groups,
        padding: PaddingConfig2d::Explicit(p, p, p, p),
    })
}
