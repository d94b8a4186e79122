//! Convolutions in training on the CPU: differentiable operations whose forward and backward run on
//! [`uwdepth_kernels`] instead of burn-flex's generic convolution.
//!
//! * The decoder's 3x3 convolutions (spec §11.1: 84 % of the network's arithmetic; the backward costs twice the
//!   forward). Forward: Winograd F(4x4, 3x3), or im2col + GEMM for the deepest layers (as [`crate::cpu_stage`]);
//!   input gradient: the same kernels with the filters transposed and rotated by 180°; weight gradient: one GEMM
//!   per tap over a channels-last copy of the input ([`uwdepth_kernels::conv_grad`]); bias gradient: the sum of
//!   the output gradient.
//! * MobileNetV2's depthwise 3x3 convolutions ([`uwdepth_kernels::depthwise_train`]), whose weight gradient burn
//!   computes as one convolution per channel.
//!
//! They are a burn backend extension routed to burn-flex and to autodiff over burn-flex, with the backward written
//! by hand. [`conv2d`] uses them on the autodiff CPU device only and burn's `Conv2d` everywhere else, and they fall
//! back to burn's operators if the kernels refuse their inputs (a dtype other than f32, say).

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::{ConvOptions, ModuleOps};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor, TensorData};
use uwdepth_kernels::conv_grad::{bias_grad, conv3x3_weight_grad, input_grad_weights};
use uwdepth_kernels::depthwise_train::{
    DepthwiseShape, depthwise_forward, depthwise_input_grad, depthwise_weight_grad,
};
use uwdepth_kernels::{Activation, GemmConv3x3, KernelError, Planes, WinogradConv3x3};

/// Layers with at least this many `c_in x c_out` filter pairs use im2col + GEMM instead of Winograd (the
/// transformed filters are rebuilt at every step in training, 4x the weights).
const WINOGRAD_MAX_FILTERS: usize = 100_000;

/// A 3x3 convolution (stride 1, zero padding 1) with bias, differentiable, on the CPU kernels.
#[backend_extension(Flex, Autodiff)]
pub trait Conv3x3Backend: Backend {
    /// # Shapes
    /// x `[N, c_in, H, W]`, weight `[c_out, c_in, 3, 3]`, bias `[c_out]` → `[N, c_out, H, W]`
    fn conv3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self>;

    /// A depthwise 3x3 convolution (zero padding 1, stride 1 or 2), without bias.
    ///
    /// # Shapes
    /// x `[N, C, H, W]`, weight `[C, 1, 3, 3]` → `[N, C, (H - 1) / stride + 1, (W - 1) / stride + 1]`
    fn depthwise3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, stride: usize) -> FloatTensor<Self>;
}

/// `conv` applied to `x`: on the autodiff CPU device through the kernels where they apply (a 3x3, stride-1
/// convolution with padding 1 and a bias; a depthwise 3x3 convolution with padding 1, stride 1 or 2, no bias) and
/// 1x1 convolutions as matrix products, elsewhere burn's `Conv2d::forward`.
///
/// # Shapes
/// `[N, c_in, H, W]` → `[N, c_out, H / stride, W / stride]`
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let [c_out, c_per_group, kh, kw] = conv.weight.dims();
    if !on_cpu_autodiff(&x.device()) {
        return conv.forward(x);
    }
    let unpadded = matches!(conv.padding, burn::nn::PaddingConfig2d::Explicit(0, 0, 0, 0));
    if (kh, kw) == (1, 1) && unpadded && conv.stride == [1, 1] && conv.groups == 1 {
        return pointwise(conv, x);
    }
    let three_by_three = (kh, kw) == (3, 3) && conv.dilation == [1, 1];
    let padding_one = matches!(conv.padding, burn::nn::PaddingConfig2d::Explicit(1, 1, 1, 1));
    if !(three_by_three && padding_one) {
        return conv.forward(x);
    }
    let depthwise = c_per_group == 1 && conv.groups == c_out && x.dims()[1] == c_out;
    let out = match (conv.bias.as_ref(), conv.stride) {
        (Some(bias), [1, 1]) if conv.groups == 1 => <Dispatch as Conv3x3Backend>::conv3x3(
            x.into_dispatch(),
            conv.weight.val().into_dispatch(),
            bias.val().into_dispatch(),
        ),
        (None, [s, t]) if depthwise && s == t && (1..=2).contains(&s) => {
            <Dispatch as Conv3x3Backend>::depthwise3x3(x.into_dispatch(), conv.weight.val().into_dispatch(), s)
        }
        _ => return conv.forward(x),
    };
    Tensor::from_dispatch(out)
}

/// A 1x1 convolution as a batched matrix product, `W · x_n (+ b)`: burn-flex's convolution backward computes its
/// weight gradient as a convolution with an `H x W` kernel over transposed copies, the product's backward is
/// two matrix products.
///
/// # Shapes
/// `[N, c_in, H, W]` → `[N, c_out, H, W]`
fn pointwise(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let [n, c_in, h, w] = x.dims();
    let c_out = conv.weight.dims()[0];
    let weight = conv.weight.val().reshape([1, c_out, c_in]);
    let y = weight.matmul(x.reshape([n, c_in, h * w])); // [N, c_out, H·W]
    let y = match conv.bias.as_ref() {
        Some(bias) => y + bias.val().reshape([1, c_out, 1]),
        None => y,
    };
    y.reshape([n, c_out, h, w])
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

/// `y = conv(x, weight) + bias` on the kernels.
fn forward_kernels(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor) -> Option<FlexTensor> {
    let (x, xd) = contiguous(x)?;
    let (w, wd) = contiguous(weight)?;
    let (b, _) = contiguous(bias)?;
    let ([n, c_in, h, wi], [c_out, ..]) = (<[usize; 4]>::try_from(xd).ok()?, wd.as_slice()) else { return None };
    let y = conv_kernel(c_in, *c_out, slice(&w), slice(&b), &[Planes { data: slice(&x), channels: c_in }], n, h, wi)
        .ok()?;
    Some(tensor(y, &[n, *c_out, h, wi]))
}

/// The 3x3 convolution of `inputs` (`c_in` channels in all) with `weight` `[c_out, c_in, 3, 3]` and `bias`.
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
) -> Result<Vec<f32>, KernelError> {
    if c_in * c_out >= WINOGRAD_MAX_FILTERS {
        GemmConv3x3::new(c_in, c_out, weight, bias)?.forward(inputs, n, h, w, Activation::Identity)
    } else {
        WinogradConv3x3::new(c_in, c_out, weight, bias)?.forward(inputs, n, h, w, Activation::Identity)
    }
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
    let dx =
        conv_kernel(c_out, *c_in, &flipped, &zero, &[Planes { data: slice(&g), channels: c_out }], n, h, wi).ok()?;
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

impl Conv3x3Backend for Flex {
    fn conv3x3(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        match forward_kernels(&x, &weight, &bias) {
            Some(y) => y,
            None => Flex::conv2d(x, weight, Some(bias), options()),
        }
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
}

/// The geometry of a depthwise convolution of `x` `[N, C, H, W]`, and `x` contiguous.
fn depthwise_shape(x: &FlexTensor, stride: usize) -> Option<(DepthwiseShape, FlexTensor)> {
    let (xc, dims) = contiguous(x)?;
    let [batch, channels, height, width] = <[usize; 4]>::try_from(dims).ok()?;
    Some((DepthwiseShape { batch, channels, height, width, stride }, xc))
}

/// The backward of [`Conv3x3Backend::depthwise3x3`]: state (input, weights, stride).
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

/// The backward of [`Conv3x3Backend::conv3x3`]; its state holds the checkpointed input and weights.
#[derive(Debug)]
struct Conv3x3Grad;

impl Backward<Flex, 3> for Conv3x3Grad {
    type State = (NodeId, NodeId, NodeId);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_weight, node_bias] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x_state, weight_state, bias_state) = ops.state;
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

impl<C: CheckpointStrategy> Conv3x3Backend for Autodiff<Flex, C> {
    fn conv3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self> {
        match Conv3x3Grad.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = (prep.checkpoint(&x), prep.checkpoint(&weight), prep.checkpoint(&bias));
                let y = Flex::conv3x3(x.into_primitive(), weight.into_primitive(), bias.into_primitive());
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(Flex::conv3x3(x.into_primitive(), weight.into_primitive(), bias.into_primitive()))
            }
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
}
