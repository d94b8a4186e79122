//! The decoder stage's CPU kernels: `CombinedUpsample`'s two 3x3 convolutions by Winograd F(4x4, 3x3)
//! ([`uwdepth_kernels`]), reading `[x, skip, prior]` without concatenating them, LeakyReLU fused.
//!
//! Used for inference on the CPU backend (flex, no autodiff) by models loaded in inference form; training and
//! other devices run burn's own convolutions. The filters are transformed once, when the model is loaded: a model
//! whose decoder weights change afterwards must be loaded again (the inference form is not trainable anyway:
//! its BatchNorm is folded).

use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor, TensorData};
use uwdepth_kernels::{Activation, BinHead, KernelError, Planes, WinogradConv3x3, resize_bilinear_aligned};

use crate::error::{ModelError, Result};

/// `CombinedUpsample`'s convA and convB, filters transformed for F(4x4, 3x3).
#[derive(Clone, Debug)]
pub struct CpuStage {
    conv_a: WinogradConv3x3,
    conv_b: WinogradConv3x3,
}

/// Whether `device` is the plain CPU backend (flex without autodiff), where [`CpuStage`] runs.
pub fn is_plain_cpu(device: &Device) -> bool {
    !device.is_autodiff() && *device == Device::flex()
}

fn winograd(conv: &Conv2d) -> Result<WinogradConv3x3> {
    let [c_out, c_in, kh, kw] = conv.weight.dims();
    if (kh, kw) != (3, 3) || conv.stride != [1, 1] || conv.groups != 1 {
        return Err(ModelError::Input(format!("not a 3x3 stride-1 convolution: {:?}", conv.weight.dims())));
    }
    let weight = conv.weight.val().into_data();
    let bias = match &conv.bias {
        Some(b) => b.val().into_data().as_slice::<f32>().map_err(kernel_data)?.to_vec(),
        None => vec![0.0; c_out],
    };
    WinogradConv3x3::new(c_in, c_out, weight.as_slice::<f32>().map_err(kernel_data)?, &bias).map_err(kernel)
}

fn kernel_data(e: impl std::fmt::Debug) -> ModelError {
    ModelError::Input(format!("tensor data is not f32: {e:?}"))
}

fn kernel(e: KernelError) -> ModelError {
    ModelError::Input(e.to_string())
}

/// A tensor's values (moved out of the tensor where the backend allows).
fn values(t: Tensor<4>) -> Result<Vec<f32>> {
    t.into_data().try_into_vec::<f32>().map_err(kernel_data)
}

/// Bilinear `align_corners=True` resize of `[N, C, h, w]` values to `height x width`.
fn resized(t: Tensor<4>, height: usize, width: usize) -> Result<Vec<f32>> {
    let [n, c, h, w] = t.dims();
    let v = values(t)?;
    if (h, w) == (height, width) {
        return Ok(v);
    }
    resize_bilinear_aligned(&v, n * c, (h, w), (height, width)).map_err(kernel)
}

/// `conv_out` + softmax over bins + bin mixture ([`BinHead`]) for a batch.
///
/// # Shapes
/// range attention maps `[N, 48, H, W]`, centres `[N, n_bins]` → depth `[N, 1, H, W]`
pub fn head_forward(head: &BinHead, ram: Tensor<4>, centers: Tensor<2>) -> Result<Tensor<4>> {
    let [n, c, h, w] = ram.dims();
    let device = ram.device();
    let bins = centers.dims()[1];
    let (ram, centers) = (values(ram)?, centers.into_data().try_into_vec::<f32>().map_err(kernel_data)?);
    let mut depth = Vec::with_capacity(n * h * w);
    for (features, centers) in ram.chunks_exact(c * h * w).zip(centers.chunks_exact(bins)) {
        depth.extend(head.forward(features, h * w, centers).map_err(kernel)?);
    }
    Ok(Tensor::from_data(TensorData::new(depth, [n, 1, h, w]), &device))
}

/// [`BinHead`] from `conv_out.0`.
pub fn bin_head(conv: &Conv2d) -> Result<BinHead> {
    let [bins, c, _, _] = conv.weight.dims();
    let weight = conv.weight.val().into_data();
    let bias = match &conv.bias {
        Some(b) => b.val().into_data().as_slice::<f32>().map_err(kernel_data)?.to_vec(),
        None => vec![0.0; bins],
    };
    BinHead::new(bins, c, weight.as_slice::<f32>().map_err(kernel_data)?, &bias).map_err(kernel)
}

impl CpuStage {
    /// Transforms the filters of a stage's two convolutions.
    pub fn new(conv_a: &Conv2d, conv_b: &Conv2d) -> Result<Self> {
        Ok(Self { conv_a: winograd(conv_a)?, conv_b: winograd(conv_b)? })
    }

    /// `x` and `prior` are resized to the skip's size (bilinear, `align_corners=True`), then convA and convB
    /// with LeakyReLU(`slope`) run on `[x, skip, prior]`.
    ///
    /// # Shapes
    /// x `[N, Cx, h, w]`, skip `[N, Cs, H, W]`, prior `[N, 2, Hp, Wp]` → `[N, c_out, H, W]`
    pub fn forward(&self, x: Tensor<4>, skip: Tensor<4>, prior: Tensor<4>, slope: f32) -> Result<Tensor<4>> {
        let [n, _, h, w] = skip.dims();
        let device = skip.device();
        let channels = [x.dims()[1], skip.dims()[1], prior.dims()[1]];
        let data = [resized(x, h, w)?, values(skip)?, resized(prior, h, w)?];
        let planes: Vec<Planes> = data.iter().zip(channels).map(|(d, channels)| Planes { data: d, channels }).collect();
        let act = Activation::LeakyRelu(slope);
        let y = self.conv_a.forward(&planes, n, h, w, act).map_err(kernel)?;
        drop(planes);
        drop(data);
        let c_mid = self.conv_a.c_out();
        let z = self.conv_b.forward(&[Planes { data: &y, channels: c_mid }], n, h, w, act).map_err(kernel)?;
        Ok(Tensor::from_data(TensorData::new(z, [n, self.conv_b.c_out(), h, w]), &device))
    }
}

/// Weight and bias of a folded convolution as plain values.
pub fn conv_values(conv: &Conv2d) -> Result<(Vec<f32>, Vec<f32>)> {
    let c_out = conv.weight.dims()[0];
    let weight = conv.weight.val().into_data().try_into_vec::<f32>().map_err(kernel_data)?;
    let bias = match &conv.bias {
        Some(b) => b.val().into_data().try_into_vec::<f32>().map_err(kernel_data)?,
        None => vec![0.0; c_out],
    };
    Ok((weight, bias))
}
