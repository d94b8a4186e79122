//! Training on the CPU: differentiable operations whose forward and backward run on [`uwdepth_kernels`] instead
//! of burn-flex's generic convolution and BatchNorm.
//!
//! * The decoder's 3x3 convolutions (spec §11.1: 84 % of the network's arithmetic; the backward costs twice the
//!   forward). Forward: Winograd F(6x6, 3x3), F(4x4, 3x3) or F(2x2, 3x3) by layer ([`crate::cpu_stage`]'s);
//!   input gradient: the same kernels with the filters transposed and rotated by 180°; weight gradient: one GEMM
//!   per tap over a channels-last copy of the input ([`uwdepth_kernels::conv_grad`]); bias gradient: the sum of
//!   the output gradient.
//! * The 1x1 convolutions ([`TrainOps::conv1x1`]) on the GEMM: forward and input gradient by
//!   [`Pointwise`], weight gradient by [`uwdepth_kernels::conv_grad::conv1x1_weight_grad`].
//! * MobileNetV2's depthwise 3x3 convolutions ([`uwdepth_kernels::depthwise_train`]), whose weight gradient burn
//!   computes as one convolution per channel.
//! * MobileNetV2's train-mode BatchNorm with its ReLU6 ([`uwdepth_kernels::batch_norm`]): two passes each way
//!   instead of burn's chain of reductions and element-wise tensors.
//!
//! They are a burn backend extension routed to burn-flex and to autodiff over burn-flex, with the backward written
//! by hand. [`conv2d`] and [`batch_norm_train`] use them on the autodiff CPU device only and burn's operators
//! everywhere else, and they fall back to burn's operators if the kernels refuse their inputs (a dtype other than
//! f32, say).

use crate::cpu_stage::Conv3x3;
use crate::layers::burn_batch_norm_train_act;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::{ActivationOps, ConvOptions, FloatTensorOps, ModuleOps};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::nn::conv::Conv2d;
use burn::tensor::activation::leaky_relu;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions, PadMode};
use burn::tensor::{BoolDType, Device, FloatDType, Shape, Tensor, TensorData};
use uwdepth_kernels::batch_norm::{ChannelShape, batch_norm_backward, batch_norm_forward, channel_stats};
use uwdepth_kernels::concat::{concat_channels, split_channels};
use uwdepth_kernels::conv_grad::{bias_grad, conv1x1_weight_grad, conv3x3_weight_grad, input_grad_weights};
use uwdepth_kernels::depthwise_train::{
    DepthwiseShape, depthwise_forward, depthwise_input_grad, depthwise_weight_grad,
};
use uwdepth_kernels::head_train::BinHeadTrain;
use uwdepth_kernels::mobilenet::Pointwise;
use uwdepth_kernels::resize::resize_bilinear_aligned_backward;
use uwdepth_kernels::{Activation, Planes, resize_bilinear_aligned};

/// The LeakyReLU slope of [`TrainOps::conv3x3`] that means no activation (`max(x, 1·x) = x`).
pub const NO_ACTIVATION: f64 = 1.0;

/// The differentiable training operations on the CPU kernels.
#[backend_extension(Flex, Autodiff)]
pub trait TrainOps: Backend {
    /// A 3x3 convolution (stride 1, zero padding 1) with bias, followed by LeakyReLU with `leaky_slope`
    /// ([`NO_ACTIVATION`], 1, is none).
    ///
    /// # Shapes
    /// x `[N, c_in, H, W]`, weight `[c_out, c_in, 3, 3]`, bias `[c_out]` → `[N, c_out, H, W]`
    fn conv3x3(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        leaky_slope: f64,
    ) -> FloatTensor<Self>;

    /// UDFNet's head: per pixel, `Σ_b softmax_b(W·x + bias) · centers_b` (the 1x1 `conv_out` over the range
    /// attention maps, the softmax over bins and the bin mixture), without the probability tensor. `weight` is
    /// `conv_out`'s, shared by the images, or one per image (`[N, n_bins, C]`: `conv_out` with the range
    /// attention maps folded in, [`bin_head_folded`]).
    ///
    /// # Shapes
    /// x `[N, C, H, W]`, weight `[n_bins, C, 1, 1]` or `[N, n_bins, C]`, bias `[n_bins]`, centers `[N, n_bins]`
    /// → `[N, 1, H, W]`
    fn bin_head(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        centers: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// A 1x1 convolution (stride 1, no padding) without bias.
    ///
    /// # Shapes
    /// x `[N, c_in, H, W]`, weight `[c_out, c_in, 1, 1]` → `[N, c_out, H, W]`
    fn conv1x1(x: FloatTensor<Self>, weight: FloatTensor<Self>) -> FloatTensor<Self>;

    /// The concatenation of two tensors along the channels, copied by every thread.
    ///
    /// # Shapes
    /// `[N, C_i, H, W]` → `[N, C_0 + C_1, H, W]`
    fn cat2(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self>;

    /// The concatenation of three tensors along the channels, copied by every thread.
    ///
    /// # Shapes
    /// `[N, C_i, H, W]` → `[N, C_0 + C_1 + C_2, H, W]`
    fn cat3(a: FloatTensor<Self>, b: FloatTensor<Self>, c: FloatTensor<Self>) -> FloatTensor<Self>;

    /// Bilinear resize with `align_corners=True` (PyTorch's `F.interpolate`).
    ///
    /// # Shapes
    /// x `[N, C, h, w]` → `[N, C, height, width]`
    fn resize_bilinear(x: FloatTensor<Self>, height: usize, width: usize) -> FloatTensor<Self>;

    /// A depthwise 3x3 convolution (zero padding 1, stride 1 or 2), without bias.
    ///
    /// # Shapes
    /// x `[N, C, H, W]`, weight `[C, 1, 3, 3]` → `[N, C, (H - 1) / stride + 1, (W - 1) / stride + 1]`
    fn depthwise3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, stride: usize) -> FloatTensor<Self>;

    /// Train-mode BatchNorm with `x`'s batch statistics `stats` (from [`TrainOps::channel_stats`]: mean and
    /// biased variance; the gradient flows through them as through PyTorch's), followed by ReLU6 if `relu6`.
    ///
    /// # Shapes
    /// x `[N, C, H, W]`, gamma and beta `[C]`, stats `[2, C]` → `[N, C, H, W]`
    fn batch_norm_act(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        stats: FloatTensor<Self>,
        eps: f64,
        relu6: bool,
    ) -> FloatTensor<Self>;

    /// Per channel, the batch mean and the biased variance; not differentiated.
    ///
    /// # Shapes
    /// x `[N, C, H, W]` → `[2, C]`
    fn channel_stats(x: FloatTensor<Self>) -> FloatTensor<Self>;
}

/// [`crate::layers::batch_norm_train_act`] on the autodiff CPU device through the kernels, elsewhere by burn's
/// `batch_norm_train` and `relu6`.
pub fn batch_norm_train(
    x: Tensor<4>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    eps: f64,
    relu6_after: bool,
) -> (Tensor<4>, Tensor<1>, Tensor<1>) {
    if !on_cpu_autodiff(&x.device()) {
        return burn_batch_norm_train_act(x, gamma, beta, eps, relu6_after);
    }
    let c = x.dims()[1];
    let stats: Tensor<2> = Tensor::from_dispatch(<Dispatch as TrainOps>::channel_stats(x.clone().into_dispatch()));
    let y = <Dispatch as TrainOps>::batch_norm_act(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        stats.clone().into_dispatch(),
        eps,
        relu6_after,
    );
    let mean = stats.clone().narrow(0, 0, 1).reshape([c]);
    let variance = stats.narrow(0, 1, 1).reshape([c]);
    (Tensor::from_dispatch(y), mean, variance)
}

/// `conv` applied to `x`: on the autodiff CPU device through the kernels where they apply (a 3x3, stride-1
/// convolution with padding 1 and a bias; a depthwise 3x3 convolution with padding 1, stride 1 or 2, no bias),
/// 1x1 convolutions (padded or not) and `k x k` convolutions with stride `k` (patch embeddings) as matrix
/// products, elsewhere burn's `Conv2d::forward`.
///
/// # Shapes
/// `[N, c_in, H, W]` → `[N, c_out, H / stride, W / stride]`
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    conv2d_leaky(conv, x, NO_ACTIVATION)
}

/// [`conv2d`] followed by LeakyReLU with `leaky_slope` ([`NO_ACTIVATION`]: none), fused into the 3x3
/// convolution on the kernels.
///
/// # Shapes
/// `[N, c_in, H, W]` → `[N, c_out, H / stride, W / stride]`
pub fn conv2d_leaky(conv: &Conv2d, x: Tensor<4>, leaky_slope: f64) -> Tensor<4> {
    let activation = |y: Tensor<4>| if leaky_slope == NO_ACTIVATION { y } else { leaky_relu(y, leaky_slope) };
    let [c_out, c_per_group, kh, kw] = conv.weight.dims();
    if !on_cpu_autodiff(&x.device()) {
        return activation(conv.forward(x));
    }
    let unpadded = matches!(conv.padding, burn::nn::PaddingConfig2d::Explicit(0, 0, 0, 0));
    let plain = conv.groups == 1 && conv.dilation == [1, 1];
    if (kh, kw) == (1, 1) && conv.stride == [1, 1] && plain {
        if unpadded {
            return activation(pointwise(conv, x));
        }
        if let burn::nn::PaddingConfig2d::Explicit(p, q, r, s) = conv.padding
            && [q, r, s] == [p; 3]
        {
            // The decoder's padded bottleneck: the 1x1 convolution of the zero-padded input.
            return activation(pointwise(conv, x.pad((p, p, p, p), PadMode::Constant(0.0))));
        }
    }
    if kh == kw && conv.stride == [kh, kw] && unpadded && plain {
        return activation(patch_conv(conv, x));
    }
    let three_by_three = (kh, kw) == (3, 3) && conv.dilation == [1, 1];
    let padding_one = matches!(conv.padding, burn::nn::PaddingConfig2d::Explicit(1, 1, 1, 1));
    if !(three_by_three && padding_one) {
        return activation(conv.forward(x));
    }
    let depthwise = c_per_group == 1 && conv.groups == c_out && x.dims()[1] == c_out;
    let out = match (conv.bias.as_ref(), conv.stride) {
        (Some(bias), [1, 1]) if conv.groups == 1 => <Dispatch as TrainOps>::conv3x3(
            x.into_dispatch(),
            conv.weight.val().into_dispatch(),
            bias.val().into_dispatch(),
            leaky_slope,
        ),
        (None, [s, t]) if depthwise && s == t && (1..=2).contains(&s) => {
            let y = <Dispatch as TrainOps>::depthwise3x3(x.into_dispatch(), conv.weight.val().into_dispatch(), s);
            return activation(Tensor::from_dispatch(y));
        }
        _ => return activation(conv.forward(x)),
    };
    Tensor::from_dispatch(out)
}

/// Bilinear resize with `align_corners=True` to `height x width`: on the autodiff CPU device by the kernels
/// (forward and backward), elsewhere by burn's `interpolate`.
///
/// # Shapes
/// `[N, C, h, w]` → `[N, C, height, width]`
pub fn resize_bilinear(x: Tensor<4>, height: usize, width: usize) -> Tensor<4> {
    if !on_cpu_autodiff(&x.device()) {
        return burn::tensor::module::interpolate(x, resize_options(height, width));
    }
    Tensor::from_dispatch(<Dispatch as TrainOps>::resize_bilinear(x.into_dispatch(), height, width))
}

/// [`TrainOps::bin_head`] on the autodiff CPU device, elsewhere burn's `conv_out`, softmax over the bins and
/// the mixture.
///
/// # Shapes
/// x `[N, C, H, W]`, centers `[N, n_bins]` → `[N, 1, H, W]`
pub fn bin_head(conv_out: &Conv2d, x: Tensor<4>, centers: Tensor<2>) -> Tensor<4> {
    let [n, n_bins] = centers.dims();
    match conv_out.bias.as_ref().filter(|_| on_cpu_autodiff(&x.device())) {
        Some(bias) => Tensor::from_dispatch(<Dispatch as TrainOps>::bin_head(
            x.into_dispatch(),
            conv_out.weight.val().into_dispatch(),
            bias.val().into_dispatch(),
            centers.into_dispatch(),
        )),
        None => {
            let probs = burn::tensor::activation::softmax(conv2d(conv_out, x), 1); // [N, n_bins, H, W]
            (probs * centers.reshape([n, n_bins, 1, 1])).sum_dim(1)
        }
    }
}

/// burn's options for the reference's resize.
fn resize_options(height: usize, width: usize) -> InterpolateOptions {
    InterpolateOptions::new(InterpolateMode::Bilinear).with_align_corners(true).with_output_size([height, width])
}

/// A 1x1 convolution `W · x_n (+ b)` by [`TrainOps::conv1x1`] on the kernels' GEMM. burn-flex's convolution
/// backward computes its weight gradient as a convolution with an `H x W` kernel over transposed copies; as a
/// burn matrix product (before) each output was allocated, zeroed and copied on the calling thread, a sixth of a
/// two-thread step's serial time.
///
/// # Shapes
/// `[N, c_in, H, W]` → `[N, c_out, H, W]`
fn pointwise(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let c_out = conv.weight.dims()[0];
    let y: Tensor<4> =
        Tensor::from_dispatch(<Dispatch as TrainOps>::conv1x1(x.into_dispatch(), conv.weight.val().into_dispatch()));
    match conv.bias.as_ref() {
        Some(bias) => y + bias.val().reshape([1, c_out, 1, 1]),
        None => y,
    }
}

/// `cat(tensors, 1)` of `[N, C_i, H, W]` tensors on [`concat_channels`]; `None` if their shapes do not agree.
fn cat_kernel(tensors: &[&FlexTensor]) -> Option<FlexTensor> {
    let parts: Vec<(FlexTensor, Vec<usize>)> = tensors.iter().map(|t| contiguous(t)).collect::<Option<_>>()?;
    let [n, _, h, w] = <[usize; 4]>::try_from(parts.first()?.1.as_slice()).ok()?;
    let mut views = Vec::with_capacity(parts.len());
    for (t, dims) in &parts {
        let [ni, c, hi, wi] = <[usize; 4]>::try_from(dims.as_slice()).ok()?;
        if (ni, hi, wi) != (n, h, w) {
            return None;
        }
        views.push((slice(t), c));
    }
    let channels: usize = views.iter().map(|&(_, c)| c).sum();
    Some(tensor(concat_channels(&views, n, h * w).ok()?, &[n, channels, h, w]))
}

/// The backward of [`TrainOps::cat2`] and [`TrainOps::cat3`]: state (each input's channels).
#[derive(Debug)]
struct CatGrad;

impl<const N: usize> Backward<Flex, N> for CatGrad {
    type State = [usize; N];

    fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let channels = ops.state;
        let dims = grad.layout().shape().to_vec();
        let split = contiguous(&grad).and_then(|(g, _)| {
            let [n, _, h, w] = <[usize; 4]>::try_from(dims.as_slice()).ok()?;
            let parts = split_channels(slice(&g), &channels, n, h * w).ok()?;
            Some(parts.into_iter().zip(channels).map(|(v, c)| tensor(v, &[n, c, h, w])).collect::<Vec<_>>())
        });
        let parts = split.unwrap_or_else(|| {
            let mut start = 0;
            channels
                .iter()
                .map(|&c| {
                    let ranges: Vec<_> = dims
                        .iter()
                        .enumerate()
                        .map(|(d, &size)| if d == 1 { start..start + c } else { 0..size })
                        .collect();
                    start += c;
                    Flex::float_slice(grad.clone(), &ranges.into_iter().map(Into::into).collect::<Vec<_>>())
                })
                .collect()
        });
        for (node, part) in ops.parents.into_iter().zip(parts) {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, part);
            }
        }
    }
}

/// [`TrainOps::cat2`] / [`TrainOps::cat3`] with autodiff: the inputs' channel counts are the backward's state.
fn cat_tracked<const N: usize, C: CheckpointStrategy>(
    tensors: [FloatTensor<Autodiff<Flex, C>>; N],
) -> FloatTensor<Autodiff<Flex, C>> {
    let channels = tensors.each_ref().map(|t| t.primitive().layout().shape().get(1).copied().unwrap_or(0));
    let nodes = tensors.each_ref().map(|t| t.node());
    let inner: Vec<FlexTensor> = tensors.into_iter().map(|t| t.into_primitive()).collect();
    let refs: Vec<&FlexTensor> = inner.iter().collect();
    let y = cat_kernel(&refs).unwrap_or_else(|| Flex::float_cat(inner.clone(), 1));
    match CatGrad.prepare::<C>(nodes).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish(channels, y),
        OpsKind::UnTracked(prep) => prep.finish(y),
    }
}

/// burn's options of a plain 1x1 convolution (the fallback of [`TrainOps::conv1x1`]).
fn pointwise_options() -> ConvOptions<2> {
    ConvOptions::new([1, 1], [0, 0], [1, 1], 1)
}

/// `W · x_n` (the forward of [`TrainOps::conv1x1`]) or, with `transposed`, `Wᵀ · x_n` (its input gradient, `x`
/// the output gradient) for `weight` `[c_out, c_in, 1, 1]`, on [`Pointwise`].
fn conv1x1_kernel(x: &FlexTensor, weight: &FlexTensor, transposed: bool) -> Option<FlexTensor> {
    let (x, xd) = contiguous(x)?;
    let (w, wd) = contiguous(weight)?;
    let ([n, rows_in, h, wi], [c_out, c_in, ..]) = (<[usize; 4]>::try_from(xd).ok()?, wd.as_slice()) else {
        return None;
    };
    let w = slice(&w);
    let (from, to, values) = if transposed {
        (*c_out, *c_in, (0..c_in * c_out).map(|i| w[(i % c_out) * c_in + i / c_out]).collect())
    } else {
        (*c_in, *c_out, w.to_vec())
    };
    if rows_in != from {
        return None;
    }
    let y = Pointwise::new(from, to, &values, &vec![0.0; to], false).ok()?.forward(slice(&x), n, h * wi).ok()?;
    Some(tensor(y, &[n, to, h, wi]))
}

/// The weight gradient `[c_out, c_in, 1, 1]` of [`TrainOps::conv1x1`].
fn conv1x1_weight_gradient(x: &FlexTensor, grad: &FlexTensor) -> Option<FlexTensor> {
    let (x, xd) = contiguous(x)?;
    let (g, gd) = contiguous(grad)?;
    let ([n, c_in, h, w], [_, c_out, ..]) = (<[usize; 4]>::try_from(xd).ok()?, gd.as_slice()) else {
        return None;
    };
    let dw = conv1x1_weight_grad(slice(&x), slice(&g), (c_in, *c_out), n, h * w).ok()?;
    Some(tensor(dw, &[*c_out, c_in, 1, 1]))
}

/// A `k x k` convolution with stride `k` and no padding (the mViT's patch embedding) as one matrix product over
/// the non-overlapping patches, whose backward is two products and a permutation, where burn-flex's convolution
/// backward runs a convolution with a kernel of the output's size. Rows and columns past the last whole patch
/// are dropped, as the strided convolution drops them.
///
/// # Shapes
/// `[N, c_in, H, W]` → `[N, c_out, H / k, W / k]`
fn patch_conv(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let [n, c_in, h, w] = x.dims();
    let [c_out, _, k, _] = conv.weight.dims();
    let (ph, pw) = (h / k, w / k);
    // Only where needed: in training, each narrow's backward is a zero tensor of the input's size (29 MB for a
    // batch of two) with the gradient copied into it, both on the calling thread.
    let x = if (ph * k, pw * k) == (h, w) { x } else { x.narrow(2, 0, ph * k).narrow(3, 0, pw * k) };
    let patches = x.reshape([n, c_in, ph, k, pw, k]).permute([0, 2, 4, 1, 3, 5]).reshape([n, ph * pw, c_in * k * k]);
    let weight = conv.weight.val().reshape([1, c_out, c_in * k * k]).swap_dims(1, 2); // [1, c_in·k·k, c_out]
    let y = patches.matmul(weight); // [N, patches, c_out]
    let y = match conv.bias.as_ref() {
        Some(bias) => y + bias.val().reshape([1, 1, c_out]),
        None => y,
    };
    y.swap_dims(1, 2).reshape([n, c_out, ph, pw])
}

/// Whether `device` is the CPU backend with autodiff (without gradient checkpointing).
fn on_cpu_autodiff(device: &Device) -> bool {
    *device == Device::flex().autodiff()
}

fn options() -> ConvOptions<2> {
    ConvOptions::new([1, 1], [1, 1], [1, 1], 1)
}

fn depthwise_options(stride: usize, channels: usize) -> ConvOptions<2> {
    ConvOptions::new([stride, stride], [1, 1], [1, 1], channels)
}

/// A contiguous f32 tensor's values and dims.
fn contiguous(t: &FlexTensor) -> Option<(FlexTensor, Vec<usize>)> {
    let t = t.to_contiguous();
    let dims = t.layout().shape().to_vec();
    t.as_slice::<f32>()?;
    Some((t, dims))
}

fn slice(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().unwrap_or(&[])
}

fn tensor(values: Vec<f32>, dims: &[usize]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, dims.to_vec()))
}

/// UDFNet's head with the range attention maps folded into `conv_out`, as inference's `CpuHead` does:
/// `conv_out(K·x) = (W·K)·x + b`, so per image the `n_bins x 48` weights `W·K` are formed (a small, differentiated
/// product) and [`TrainOps::bin_head`] runs on the mViT input `x`, without the `48 x H x W` maps or their
/// gradient. `None` off the autodiff CPU device or without a bias (the caller then builds the maps).
///
/// # Shapes
/// kernels `[N, 48, C]`, x `[N, C, H, W]`, centers `[N, n_bins]` → `[N, 1, H, W]`
pub fn bin_head_folded(conv_out: &Conv2d, kernels: Tensor<3>, x: Tensor<4>, centers: Tensor<2>) -> Option<Tensor<4>> {
    let bias = conv_out.bias.as_ref().filter(|_| on_cpu_autodiff(&x.device()))?;
    let [n_bins, k, _, _] = conv_out.weight.dims();
    let folded = conv_out.weight.val().reshape([1, n_bins, k]).matmul(kernels); // [N, n_bins, C]
    Some(Tensor::from_dispatch(<Dispatch as TrainOps>::bin_head(
        x.into_dispatch(),
        folded.into_dispatch(),
        bias.val().into_dispatch(),
        centers.into_dispatch(),
    )))
}

/// `Tensor::cat(tensors, 1)` of two or three `[N, C_i, H, W]` tensors: on the autodiff CPU device copied by
/// every thread ([`TrainOps::cat2`], [`TrainOps::cat3`]), elsewhere by burn.
///
/// # Shapes
/// `[N, C_i, H, W]` → `[N, Σ C_i, H, W]`
pub fn cat_channels(tensors: Vec<Tensor<4>>) -> Tensor<4> {
    let on_cpu = tensors.first().is_some_and(|t| on_cpu_autodiff(&t.device()));
    match <[Tensor<4>; 3]>::try_from(tensors) {
        Ok([a, b, c]) if on_cpu => {
            Tensor::from_dispatch(<Dispatch as TrainOps>::cat3(a.into_dispatch(), b.into_dispatch(), c.into_dispatch()))
        }
        Ok(three) => Tensor::cat(three.to_vec(), 1),
        Err(tensors) => match <[Tensor<4>; 2]>::try_from(tensors) {
            Ok([a, b]) if on_cpu => {
                Tensor::from_dispatch(<Dispatch as TrainOps>::cat2(a.into_dispatch(), b.into_dispatch()))
            }
            Ok(two) => Tensor::cat(two.to_vec(), 1),
            Err(tensors) => Tensor::cat(tensors, 1),
        },
    }
}

/// Whether [`bin_head_folded`] runs on `device` (the autodiff CPU device).
pub fn folds_head(device: &Device) -> bool {
    on_cpu_autodiff(device)
}

/// `y = act(conv(x, weight) + bias)` on the kernels.
fn forward_kernels(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor, act: Activation) -> Option<FlexTensor> {
    let (x, xd) = contiguous(x)?;
    let (w, wd) = contiguous(weight)?;
    let (b, _) = contiguous(bias)?;
    let ([n, c_in, h, wi], [c_out, ..]) = (<[usize; 4]>::try_from(xd).ok()?, wd.as_slice()) else { return None };
    let inputs = [Planes { data: slice(&x), channels: c_in }];
    let y = conv_kernel(c_in, *c_out, slice(&w), slice(&b), &inputs, n, h, wi, act).ok()?;
    Some(tensor(y, &[n, *c_out, h, wi]))
}

/// The 3x3 convolution (no activation) of `inputs` (`c_in` channels in all) with `weight` `[c_out, c_in, 3, 3]`
/// and `bias`, on the inference kernels ([`Conv3x3`]: Winograd F(6x6, 3x3), F(4x4, 3x3) or F(2x2, 3x3) by layer; the
/// filters are transformed again at every call, as the weights change at every step).
#[allow(clippy::too_many_arguments)]
fn conv_kernel(
    c_in: usize,
    c_out: usize,
    weight: &[f32],
    bias: &[f32],
    inputs: &[Planes<'_>],
    n: usize,
    h: usize,
    w: usize,
    act: Activation,
) -> crate::Result<Vec<f32>> {
    Conv3x3::new(c_in, c_out, weight, bias)?.forward(inputs, n, h, w, act)
}

/// The input gradient `[N, c_in, H, W]` from the output gradient and the weights.
fn input_grad(grad: &FlexTensor, weight: &FlexTensor) -> Option<FlexTensor> {
    let (g, gd) = contiguous(grad)?;
    let (w, wd) = contiguous(weight)?;
    let ([n, c_out, h, wi], [_, c_in, ..]) = (<[usize; 4]>::try_from(gd).ok()?, wd.as_slice()) else {
        return None;
    };
    let flipped = input_grad_weights(slice(&w), *c_in, c_out).ok()?;
    let zero = vec![0f32; *c_in];
    let inputs = [Planes { data: slice(&g), channels: c_out }];
    let dx = conv_kernel(c_out, *c_in, &flipped, &zero, &inputs, n, h, wi, Activation::Identity).ok()?;
    Some(tensor(dx, &[n, *c_in, h, wi]))
}

/// The weight gradient `[c_out, c_in, 3, 3]`.
fn weight_grad(x: &FlexTensor, grad: &FlexTensor) -> Option<FlexTensor> {
    let (x, xd) = contiguous(x)?;
    let (g, gd) = contiguous(grad)?;
    let ([n, c_in, h, w], [_, c_out, ..]) = (<[usize; 4]>::try_from(xd).ok()?, gd.as_slice()) else {
        return None;
    };
    let dw = conv3x3_weight_grad(&[Planes { data: slice(&x), channels: c_in }], slice(&g), *c_out, n, h, w).ok()?;
    Some(tensor(dw, &[*c_out, c_in, 3, 3]))
}

/// The bias gradient `[c_out]`.
fn bias_gradient(grad: &FlexTensor) -> Option<FlexTensor> {
    let (g, gd) = contiguous(grad)?;
    let [n, c_out, h, w] = <[usize; 4]>::try_from(gd).ok()?;
    Some(tensor(bias_grad(slice(&g), c_out, n, h * w).ok()?, &[c_out]))
}

impl TrainOps for Flex {
    fn conv3x3(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, leaky_slope: f64) -> FlexTensor {
        let act =
            if leaky_slope == NO_ACTIVATION { Activation::Identity } else { Activation::LeakyRelu(leaky_slope as f32) };
        match forward_kernels(&x, &weight, &bias, act) {
            Some(y) => y,
            None => {
                let y = Flex::conv2d(x, weight, Some(bias), options());
                if leaky_slope == NO_ACTIVATION { y } else { Flex::leaky_relu(y, leaky_slope.into()) }
            }
        }
    }

    fn bin_head(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, centers: FlexTensor) -> FlexTensor {
        let kernel = head_inputs(&x, &weight, &bias, &centers).and_then(|h| {
            let mut depth = Vec::with_capacity(h.batch * h.plane);
            for (n, feat) in slice(&h.x).chunks_exact(h.channels * h.plane).enumerate() {
                let centers = &slice(&h.centers)[n * h.n_bins..][..h.n_bins];
                depth.extend(h.head(n).head().forward(feat, h.plane, centers).ok()?);
            }
            let [_, _, height, width] = <[usize; 4]>::try_from(h.x.layout().shape().to_vec()).ok()?;
            Some(tensor(depth, &[h.batch, 1, height, width]))
        });
        kernel.unwrap_or_else(|| head_composed::<Flex>(x, weight, bias, centers))
    }

    fn cat2(a: FlexTensor, b: FlexTensor) -> FlexTensor {
        cat_kernel(&[&a, &b]).unwrap_or_else(|| Flex::float_cat(vec![a, b], 1))
    }

    fn cat3(a: FlexTensor, b: FlexTensor, c: FlexTensor) -> FlexTensor {
        cat_kernel(&[&a, &b, &c]).unwrap_or_else(|| Flex::float_cat(vec![a, b, c], 1))
    }

    fn conv1x1(x: FlexTensor, weight: FlexTensor) -> FlexTensor {
        conv1x1_kernel(&x, &weight, false).unwrap_or_else(|| Flex::conv2d(x, weight, None, pointwise_options()))
    }

    fn resize_bilinear(x: FlexTensor, height: usize, width: usize) -> FlexTensor {
        let resized = contiguous(&x).and_then(|(xc, dims)| {
            let [n, c, h, w] = <[usize; 4]>::try_from(dims).ok()?;
            let y = resize_bilinear_aligned(slice(&xc), n * c, (h, w), (height, width)).ok()?;
            Some(tensor(y, &[n, c, height, width]))
        });
        resized.unwrap_or_else(|| Flex::interpolate(x, [height, width], resize_options(height, width)))
    }

    fn depthwise3x3(x: FlexTensor, weight: FlexTensor, stride: usize) -> FlexTensor {
        let out = depthwise_shape(&x, stride).and_then(|(shape, xc)| {
            let (w, _) = contiguous(&weight)?;
            let y = depthwise_forward(slice(&xc), slice(&w), shape).ok()?;
            let (ho, wo) = shape.output();
            Some(tensor(y, &[shape.batch, shape.channels, ho, wo]))
        });
        match out {
            Some(y) => y,
            None => {
                let channels = x.layout().shape().to_vec().get(1).copied().unwrap_or(1);
                Flex::conv2d(x, weight, None, depthwise_options(stride, channels))
            }
        }
    }

    fn batch_norm_act(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        stats: FlexTensor,
        eps: f64,
        relu6: bool,
    ) -> FlexTensor {
        let (mean, var) = stats_values(&stats);
        batch_norm_kernel(&x, (&gamma, &beta), (&mean, &var), eps, relu6)
            .unwrap_or_else(|| batch_norm_fallback(x, gamma, beta, eps, relu6))
    }

    fn channel_stats(x: FlexTensor) -> FlexTensor {
        match batch_stats(&x) {
            Some((mean, var)) => {
                let c = mean.len();
                tensor([mean, var].concat(), &[2, c])
            }
            None => {
                let channels = Shape::new([x.layout().shape().get(1).copied().unwrap_or(1)]);
                let ones = Flex::float_ones(channels.clone(), &Default::default(), FloatDType::F32);
                let zeros = Flex::float_zeros(channels, &Default::default(), FloatDType::F32);
                let out = Flex::batch_norm_train(x, ones, zeros, 0.0);
                Flex::float_cat(vec![out.mean, out.variance], 0)
            }
        }
    }
}

/// The layout of a BatchNorm input `[N, C, H, W]`, and it contiguous.
fn channel_shape(x: &FlexTensor) -> Option<(ChannelShape, FlexTensor)> {
    let (xc, dims) = contiguous(x)?;
    let [batch, channels, h, w] = <[usize; 4]>::try_from(dims).ok()?;
    Some((ChannelShape { batch, channels, plane: h * w }, xc))
}

/// The batch statistics `(mean, variance)` of `x`.
fn batch_stats(x: &FlexTensor) -> Option<(Vec<f32>, Vec<f32>)> {
    let (shape, xc) = channel_shape(x)?;
    channel_stats(slice(&xc), shape).ok()
}

/// The rows of a `[2, C]` statistics tensor; empty (so that the kernels refuse them) if it is not one.
fn stats_values(stats: &FlexTensor) -> (Vec<f32>, Vec<f32>) {
    match contiguous(stats) {
        Some((t, dims)) if dims.len() == 2 && dims[0] == 2 => {
            let (mean, var) = slice(&t).split_at(dims[1]);
            (mean.to_vec(), var.to_vec())
        }
        _ => (Vec::new(), Vec::new()),
    }
}

/// BatchNorm (+ ReLU6) of `x` with its batch statistics `stats`.
fn batch_norm_kernel(
    x: &FlexTensor,
    (gamma, beta): (&FlexTensor, &FlexTensor),
    stats: (&[f32], &[f32]),
    eps: f64,
    relu6: bool,
) -> Option<FlexTensor> {
    let (shape, xc) = channel_shape(x)?;
    let ((g, _), (b, _)) = (contiguous(gamma)?, contiguous(beta)?);
    let y = batch_norm_forward(slice(&xc), shape, slice(&g), slice(&b), stats, eps, relu6).ok()?;
    Some(tensor(y, xc.layout().shape()))
}

/// burn's train-mode BatchNorm (+ ReLU6) on flex, for inputs the kernels refuse.
fn batch_norm_fallback(x: FlexTensor, gamma: FlexTensor, beta: FlexTensor, eps: f64, relu6: bool) -> FlexTensor {
    let y = Flex::batch_norm_train(x, gamma, beta, eps).output;
    if relu6 { Flex::float_clamp(y, 0.0.into(), RELU6_MAX.into()) } else { y }
}

/// ReLU6's upper clamp.
const RELU6_MAX: f64 = 6.0;

/// The geometry of a depthwise convolution of `x` `[N, C, H, W]`, and `x` contiguous.
fn depthwise_shape(x: &FlexTensor, stride: usize) -> Option<(DepthwiseShape, FlexTensor)> {
    let (xc, dims) = contiguous(x)?;
    let [batch, channels, height, width] = <[usize; 4]>::try_from(dims).ok()?;
    Some((DepthwiseShape { batch, channels, height, width, stride }, xc))
}

/// The backward of [`TrainOps::batch_norm_act`]: state (input, γ, β, batch mean and variance, eps, ReLU6).
#[derive(Debug)]
struct BatchNormGrad;

/// [`BatchNormGrad`]'s state.
type BatchNormState = (NodeId, NodeId, NodeId, (Vec<f32>, Vec<f32>), f64, bool);

impl Backward<Flex, 3> for BatchNormGrad {
    type State = BatchNormState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x_state, gamma_state, beta_state, (mean, var), eps, relu6) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let gamma: FlexTensor = checkpointer.retrieve_node_output(gamma_state);
        let beta: FlexTensor = checkpointer.retrieve_node_output(beta_state);
        let kernels = || {
            let (shape, xc) = channel_shape(&x)?;
            let ((g, _), (b, _), (dy, _)) = (contiguous(&gamma)?, contiguous(&beta)?, contiguous(&grad)?);
            let stats = (mean.as_slice(), var.as_slice());
            let (dx, dg, db) =
                batch_norm_backward(slice(&xc), slice(&dy), shape, slice(&g), slice(&b), stats, eps, relu6).ok()?;
            let c = [shape.channels];
            Some((tensor(dx, xc.layout().shape()), tensor(dg, &c), tensor(db, &c)))
        };
        let (dx, dg, db) = kernels().unwrap_or_else(|| batch_norm_grad_fallback(&x, &gamma, &beta, &grad, eps, relu6));
        for (node, g) in [(node_x, dx), (node_gamma, dg), (node_beta, db)] {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, g);
            }
        }
    }
}

/// The BatchNorm (+ ReLU6) gradients by burn's autodiff on flex, for inputs the kernels refuse.
fn batch_norm_grad_fallback(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    grad: &FlexTensor,
    eps: f64,
    relu6_after: bool,
) -> (FlexTensor, FlexTensor, FlexTensor) {
    type Ad = Autodiff<Flex>;
    let [x, gamma, beta] = [x, gamma, beta].map(|t| <Ad as AutodiffBackend>::from_inner(t.clone()).require_grad());
    let y = <Ad as ModuleOps<Ad>>::batch_norm_train(x.clone(), gamma.clone(), beta.clone(), eps).output;
    let y = if relu6_after { Ad::float_clamp(y, 0.0.into(), RELU6_MAX.into()) } else { y };
    let loss = Ad::float_sum(Ad::float_mul(y, <Ad as AutodiffBackend>::from_inner(grad.clone())));
    let grads = Ad::backward(loss);
    let get = |t: &FloatTensor<Ad>| {
        Ad::grad(t, &grads).unwrap_or_else(|| {
            Flex::float_zeros(t.primitive().layout().shape().clone(), &Default::default(), FloatDType::F32)
        })
    };
    (get(&x), get(&gamma), get(&beta))
}

/// The backward of [`TrainOps::depthwise3x3`]: state (input, weights, stride).
#[derive(Debug)]
struct DepthwiseGrad;

impl Backward<Flex, 2> for DepthwiseGrad {
    type State = (NodeId, NodeId, usize);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_weight] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x_state, weight_state, stride) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let weight: FlexTensor = checkpointer.retrieve_node_output(weight_state);
        let geometry = depthwise_shape(&x, stride);
        let channels = geometry.as_ref().map_or(1, |(s, _)| s.channels);
        let fallback = depthwise_options(stride, channels);
        let (g, _) = contiguous(&grad).unzip();
        if let Some(node) = node_x {
            let dx = geometry
                .as_ref()
                .zip(g.as_ref())
                .zip(contiguous(&weight))
                .and_then(|(((shape, _), g), (w, _))| {
                    let dx = depthwise_input_grad(slice(g), slice(&w), *shape).ok()?;
                    Some(tensor(dx, &[shape.batch, shape.channels, shape.height, shape.width]))
                })
                .unwrap_or_else(|| Flex::conv2d_x_backward(x.clone(), weight.clone(), grad.clone(), fallback.clone()));
            grads.register::<Flex>(node.id, dx);
        }
        if let Some(node) = node_weight {
            let dw = geometry
                .as_ref()
                .zip(g.as_ref())
                .and_then(|((shape, xc), g)| {
                    let dw = depthwise_weight_grad(slice(xc), slice(g), *shape).ok()?;
                    Some(tensor(dw, &[shape.channels, 1, 3, 3]))
                })
                .unwrap_or_else(|| Flex::conv2d_weight_backward(x, weight, grad, fallback));
            grads.register::<Flex>(node.id, dw);
        }
    }
}

/// The gradient before a LeakyReLU with `slope` from the one after it and its output `y`: `grad` where `y > 0`,
/// `slope·grad` elsewhere (PyTorch's, which tests the input: the same sign for a positive slope).
fn leaky_relu_grad(grad: FlexTensor, y: FlexTensor, slope: f64) -> FlexTensor {
    let kernel = contiguous(&grad).zip(contiguous(&y)).and_then(|((g, dims), (y, _))| {
        let (g, y) = (slice(&g), slice(&y));
        if g.len() != y.len() || g.is_empty() {
            return None;
        }
        let slope = slope as f32;
        Some(tensor(g.iter().zip(y).map(|(&g, &y)| if y > 0.0 { g } else { slope * g }).collect(), &dims))
    });
    kernel.unwrap_or_else(|| {
        let negative = Flex::float_lower_equal_elem(y, 0.0.into(), BoolDType::Native);
        let scaled = Flex::float_mul_scalar(grad.clone(), slope.into());
        Flex::float_mask_where(grad, negative, scaled)
    })
}

/// The head's inputs on the kernels: `x` and the centres contiguous, the weights packed.
struct HeadInputs {
    x: FlexTensor,
    centers: FlexTensor,
    /// One head for all images (`conv_out`'s weight), or one per image (folded weights `[N, n_bins, C]`).
    heads: Vec<BinHeadTrain>,
    batch: usize,
    channels: usize,
    n_bins: usize,
    plane: usize,
}

impl HeadInputs {
    /// Image `n`'s head.
    fn head(&self, n: usize) -> &BinHeadTrain {
        &self.heads[if self.heads.len() == 1 { 0 } else { n }]
    }
}

fn head_inputs(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor, centers: &FlexTensor) -> Option<HeadInputs> {
    let (x, xd) = contiguous(x)?;
    let ((w, wd), (b, _), (centers, cd)) = (contiguous(weight)?, contiguous(bias)?, contiguous(centers)?);
    let [batch, channels, h, wi] = <[usize; 4]>::try_from(xd).ok()?;
    let (n_bins, per_image) = match *wd.as_slice() {
        [nb, c, 1, 1] if c == channels => (nb, false),
        [n, nb, c] if n == batch && c == channels => (nb, true),
        _ => return None,
    };
    if cd != [batch, n_bins] {
        return None;
    }
    let weights: Vec<&[f32]> =
        if per_image { slice(&w).chunks_exact(n_bins * channels).collect() } else { vec![slice(&w)] };
    let heads =
        weights.into_iter().map(|w| BinHeadTrain::new(n_bins, channels, w, slice(&b)).ok()).collect::<Option<_>>()?;
    Some(HeadInputs { x, centers, heads, batch, channels, n_bins, plane: h * wi })
}

/// [`TrainOps::bin_head`] by `B`'s tensor operations: for inputs the kernels refuse, and for their gradients
/// through `B = Autodiff<Flex>`.
fn head_composed<B: Backend>(
    x: FloatTensor<B>,
    weight: FloatTensor<B>,
    bias: FloatTensor<B>,
    centers: FloatTensor<B>,
) -> FloatTensor<B> {
    use burn::backend::TensorMetadata;
    let xd = x.shape().to_vec();
    let (n, c, h, w) = (xd[0], xd[1], xd[2], xd[3]);
    let wd = weight.shape().to_vec();
    // conv_out's weight `[nb, C, 1, 1]` for every image, or folded weights `[N, nb, C]`.
    let (images, nb) = if wd.len() == 3 { (n, wd[1]) } else { (1, wd[0]) };
    let w_mat = B::float_reshape(weight, Shape::new([images, nb, c]));
    let logits = B::float_matmul(w_mat, B::float_reshape(x, Shape::new([n, c, h * w]))); // [N, nb, HW]
    let logits = B::float_add(logits, B::float_reshape(bias, Shape::new([1, nb, 1])));
    let max = B::float_detach(B::float_max_dim(logits.clone(), 1)); // [N, 1, HW]
    let e = B::float_exp(B::float_sub(logits, max));
    let sum = B::float_sum_dim(e.clone(), 1);
    let weighted = B::float_sum_dim(B::float_mul(e, B::float_reshape(centers, Shape::new([n, nb, 1]))), 1);
    B::float_reshape(B::float_div(weighted, sum), Shape::new([n, 1, h, w]))
}

/// The backward of [`TrainOps::bin_head`]: state (the checkpointed features, weights, bias and centres).
#[derive(Debug)]
struct HeadGrad;

impl Backward<Flex, 4> for HeadGrad {
    type State = [NodeId; 4];

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [x, weight, bias, centers]: [FlexTensor; 4] = ops.state.map(|id| checkpointer.retrieve_node_output(id));
        let kernel = || {
            let h = head_inputs(&x, &weight, &bias, &centers)?;
            let (g, _) = contiguous(&grad)?;
            let (g, cs) = (slice(&g), slice(&h.centers));
            if g.len() != h.batch * h.plane {
                return None;
            }
            let mut dx = Vec::with_capacity(h.batch * h.channels * h.plane);
            let per_image = h.heads.len() > 1;
            let mut dw = if per_image { Vec::new() } else { vec![0f32; h.n_bins * h.channels] };
            let mut db = vec![0f32; h.n_bins];
            let mut dc = Vec::with_capacity(h.batch * h.n_bins);
            for (n, feat) in slice(&h.x).chunks_exact(h.channels * h.plane).enumerate() {
                let centres = &cs[n * h.n_bins..][..h.n_bins];
                let image = h.head(n).backward(feat, h.plane, centres, &g[n * h.plane..][..h.plane]).ok()?;
                dx.extend(image.features);
                if per_image {
                    dw.extend(image.weight);
                } else {
                    dw.iter_mut().zip(&image.weight).for_each(|(a, b)| *a += b);
                }
                db.iter_mut().zip(&image.bias).for_each(|(a, b)| *a += b);
                dc.extend(image.centers);
            }
            Some([
                tensor(dx, x.layout().shape()),
                tensor(dw, weight.layout().shape()),
                tensor(db, bias.layout().shape()),
                tensor(dc, centers.layout().shape()),
            ])
        };
        let computed = kernel().unwrap_or_else(|| head_grad_fallback([&x, &weight, &bias, &centers], &grad));
        for (node, g) in ops.parents.into_iter().zip(computed) {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, g);
            }
        }
    }
}

/// The head's gradients by burn's autodiff on flex, for inputs the kernels refuse.
fn head_grad_fallback(inputs: [&FlexTensor; 4], grad: &FlexTensor) -> [FlexTensor; 4] {
    type Ad = Autodiff<Flex>;
    let [x, w, b, c] = inputs.map(|t| <Ad as AutodiffBackend>::from_inner(t.clone()).require_grad());
    let y = head_composed::<Ad>(x.clone(), w.clone(), b.clone(), c.clone());
    let loss = Ad::float_sum(Ad::float_mul(y, <Ad as AutodiffBackend>::from_inner(grad.clone())));
    let grads = Ad::backward(loss);
    [x, w, b, c].map(|t| {
        Ad::grad(&t, &grads).unwrap_or_else(|| {
            Flex::float_zeros(t.primitive().layout().shape().clone(), &Default::default(), FloatDType::F32)
        })
    })
}

/// The backward of [`TrainOps::conv1x1`]: state (the checkpointed input and weights).
#[derive(Debug)]
struct Conv1x1Grad;

impl Backward<Flex, 2> for Conv1x1Grad {
    type State = (NodeId, NodeId);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_weight] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let x: FlexTensor = checkpointer.retrieve_node_output(ops.state.0);
        let weight: FlexTensor = checkpointer.retrieve_node_output(ops.state.1);
        if let Some(node) = node_x {
            let dx = conv1x1_kernel(&grad, &weight, true).unwrap_or_else(|| {
                Flex::conv2d_x_backward(x.clone(), weight.clone(), grad.clone(), pointwise_options())
            });
            grads.register::<Flex>(node.id, dx);
        }
        if let Some(node) = node_weight {
            let dw = conv1x1_weight_gradient(&x, &grad)
                .unwrap_or_else(|| Flex::conv2d_weight_backward(x, weight, grad, pointwise_options()));
            grads.register::<Flex>(node.id, dw);
        }
    }
}

/// The backward of [`TrainOps::resize_bilinear`]: state (the checkpointed input, the output size).
#[derive(Debug)]
struct ResizeGrad;

impl Backward<Flex, 1> for ResizeGrad {
    type State = (NodeId, [usize; 2]);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x_state, [height, width]) = ops.state;
        let Some(node) = node_x else { return };
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let dims = x.layout().shape().to_vec();
        let kernel = contiguous(&grad).and_then(|(g, _)| {
            let [n, c, h, w] = <[usize; 4]>::try_from(dims.as_slice()).ok()?;
            let dx = resize_bilinear_aligned_backward(slice(&g), n * c, (h, w), (height, width)).ok()?;
            Some(tensor(dx, &dims))
        });
        let dx = kernel
            .unwrap_or_else(|| Flex::interpolate_backward(x, grad, [height, width], resize_options(height, width)));
        grads.register::<Flex>(node.id, dx);
    }
}

/// The backward of [`TrainOps::conv3x3`]; its state holds the checkpointed input and weights.
#[derive(Debug)]
struct Conv3x3Grad;

/// [`Conv3x3Grad`]'s state: the checkpointed input, weights and bias, and with a LeakyReLU its slope and the
/// output (whose sign is the pre-activation's).
type Conv3x3State = (NodeId, NodeId, NodeId, Option<(f64, FlexTensor)>);

impl Backward<Flex, 3> for Conv3x3Grad {
    type State = Conv3x3State;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_weight, node_bias] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x_state, weight_state, bias_state, leaky) = ops.state;
        let grad = match leaky {
            Some((slope, y)) => leaky_relu_grad(grad, y, slope),
            None => grad,
        };
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let weight: FlexTensor = checkpointer.retrieve_node_output(weight_state);
        if let Some(node) = node_x {
            let dx = input_grad(&grad, &weight)
                .unwrap_or_else(|| Flex::conv2d_x_backward(x.clone(), weight.clone(), grad.clone(), options()));
            grads.register::<Flex>(node.id, dx);
        }
        if let Some(node) = node_weight {
            let dw = weight_grad(&x, &grad)
                .unwrap_or_else(|| Flex::conv2d_weight_backward(x.clone(), weight.clone(), grad.clone(), options()));
            grads.register::<Flex>(node.id, dw);
        }
        if let Some(node) = node_bias {
            let db = bias_gradient(&grad).unwrap_or_else(|| {
                let bias: FlexTensor = checkpointer.retrieve_node_output(bias_state);
                Flex::conv2d_bias_backward(x, bias, grad)
            });
            grads.register::<Flex>(node.id, db);
        }
    }
}

impl<C: CheckpointStrategy> TrainOps for Autodiff<Flex, C> {
    fn conv3x3(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        leaky_slope: f64,
    ) -> FloatTensor<Self> {
        match Conv3x3Grad.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let (xs, ws, bs) = (prep.checkpoint(&x), prep.checkpoint(&weight), prep.checkpoint(&bias));
                let y = Flex::conv3x3(x.into_primitive(), weight.into_primitive(), bias.into_primitive(), leaky_slope);
                let leaky = (leaky_slope != NO_ACTIVATION).then(|| (leaky_slope, y.clone()));
                prep.finish((xs, ws, bs, leaky), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::conv3x3(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                leaky_slope,
            )),
        }
    }

    fn bin_head(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        centers: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        match HeadGrad.prepare::<C>([x.node(), weight.node(), bias.node(), centers.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state =
                    [prep.checkpoint(&x), prep.checkpoint(&weight), prep.checkpoint(&bias), prep.checkpoint(&centers)];
                let y = Flex::bin_head(
                    x.into_primitive(),
                    weight.into_primitive(),
                    bias.into_primitive(),
                    centers.into_primitive(),
                );
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::bin_head(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                centers.into_primitive(),
            )),
        }
    }

    fn cat2(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        cat_tracked::<2, C>([a, b])
    }

    fn cat3(a: FloatTensor<Self>, b: FloatTensor<Self>, c: FloatTensor<Self>) -> FloatTensor<Self> {
        cat_tracked::<3, C>([a, b, c])
    }

    fn conv1x1(x: FloatTensor<Self>, weight: FloatTensor<Self>) -> FloatTensor<Self> {
        match Conv1x1Grad.prepare::<C>([x.node(), weight.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = (prep.checkpoint(&x), prep.checkpoint(&weight));
                prep.finish(state, Flex::conv1x1(x.into_primitive(), weight.into_primitive()))
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::conv1x1(x.into_primitive(), weight.into_primitive())),
        }
    }

    fn resize_bilinear(x: FloatTensor<Self>, height: usize, width: usize) -> FloatTensor<Self> {
        match ResizeGrad.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = (prep.checkpoint(&x), [height, width]);
                prep.finish(state, Flex::resize_bilinear(x.into_primitive(), height, width))
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::resize_bilinear(x.into_primitive(), height, width)),
        }
    }

    fn depthwise3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, stride: usize) -> FloatTensor<Self> {
        match DepthwiseGrad.prepare::<C>([x.node(), weight.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = (prep.checkpoint(&x), prep.checkpoint(&weight), stride);
                prep.finish(state, Flex::depthwise3x3(x.into_primitive(), weight.into_primitive(), stride))
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(Flex::depthwise3x3(x.into_primitive(), weight.into_primitive(), stride))
            }
        }
    }

    fn batch_norm_act(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        stats: FloatTensor<Self>,
        eps: f64,
        relu6: bool,
    ) -> FloatTensor<Self> {
        let stats = stats.into_primitive();
        match BatchNormGrad.prepare::<C>([x.node(), gamma.node(), beta.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = (
                    prep.checkpoint(&x),
                    prep.checkpoint(&gamma),
                    prep.checkpoint(&beta),
                    stats_values(&stats),
                    eps,
                    relu6,
                );
                let (x, gamma, beta) = (x.into_primitive(), gamma.into_primitive(), beta.into_primitive());
                prep.finish(state, Flex::batch_norm_act(x, gamma, beta, stats, eps, relu6))
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::batch_norm_act(
                x.into_primitive(),
                gamma.into_primitive(),
                beta.into_primitive(),
                stats,
                eps,
                relu6,
            )),
        }
    }

    fn channel_stats(x: FloatTensor<Self>) -> FloatTensor<Self> {
        <Self as AutodiffBackend>::from_inner(Flex::channel_stats(x.into_primitive()))
    }
}
