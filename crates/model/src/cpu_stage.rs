//! The model's glue to the CPU inference kernels ([`uwdepth_kernels`]): the decoder stage (`CombinedUpsample`'s
//! two 3x3 convolutions reading `[x, skip, prior]` without concatenating them, LeakyReLU fused), the head with
//! the range attention maps folded in, and the helpers the encoder and the mViT use for theirs.
//!
//! Used for inference on the CPU backend (flex, no autodiff) by models loaded in inference form; training and
//! other devices run burn's own operators. The weights are packed once, when the model is loaded: a model whose
//! weights change afterwards must be loaded again (the inference form is not trainable anyway: its BatchNorm is
//! folded).

use burn::module::Param;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor, TensorData};
use uwdepth_kernels::{
    Activation, BinHead, Input, KernelError, Planes, Winograd2x2Conv3x3, WinogradConv3x3, WinogradTile,
    resize_bilinear_aligned,
};

use crate::error::{ModelError, Result};
use crate::udfnet::recycle_data;
use uwdepth_kernels::buffers::recycle;

/// Layers with at least this many `c_in x c_out` filter pairs run by Winograd F(2x2, 3x3) instead of F(4x4, 3x3):
/// F(4x4)'s transformed filters (4x the weights: 60 MB for up0's convA) would cost more memory than the deep
/// 15x20 maps gain from them (20 tiles), and streaming them made the layer memory-bound; F(2x2)'s are 16/9.
const WINOGRAD_MAX_FILTERS: usize = 100_000;

/// Layers with fewer filter pairs than this run by F(6x6, 3x3) instead of F(4x4, 3x3) on CPUs where F(6x6) pays
/// off ([`WinogradTile::six_by_six_pays_off`]: AVX-512): in this U-Net they are the shallow decoder layers on the
/// large maps (up3-up5, 60x80 to 240x320, at most 21 696 pairs), where F(6x6)'s 21 % fewer products and less
/// transformed data pay for its dearer transforms. On up2's 30x40 map (convA 86 400 pairs, convB 36 864) its 6x6
/// tiles pad the 35 tiles to 64 GEMM columns and it is slower (BENCHMARKS.md).
const WINOGRAD_6X6_MAX_FILTERS: usize = 30_000;

/// One 3x3 convolution on the CPU (also used by training, [`crate::train_ops`]).
#[derive(Clone, Debug)]
pub(crate) enum Conv3x3 {
    Winograd(WinogradConv3x3),
    Winograd2x2(Winograd2x2Conv3x3),
}

impl Conv3x3 {
    /// From PyTorch's layout (`weight` `[c_out, c_in, 3, 3]`, `bias` `[c_out]`): Winograd F(4x4, 3x3), or
    /// F(2x2, 3x3) for layers with at least [`WINOGRAD_MAX_FILTERS`] filter pairs, or F(6x6, 3x3) for those
    /// with fewer than [`WINOGRAD_6X6_MAX_FILTERS`] where the CPU has AVX-512.
    pub(crate) fn new(c_in: usize, c_out: usize, weight: &[f32], bias: &[f32]) -> Result<Self> {
        let pairs = c_in * c_out;
        if pairs >= WINOGRAD_MAX_FILTERS {
            return Winograd2x2Conv3x3::new(c_in, c_out, weight, bias).map(Self::Winograd2x2).map_err(kernel);
        }
        let tile = if pairs < WINOGRAD_6X6_MAX_FILTERS && WinogradTile::six_by_six_pays_off() {
            WinogradTile::F6x6
        } else {
            WinogradTile::F4x4
        };
        WinogradConv3x3::with_tile(tile, c_in, c_out, weight, bias).map(Self::Winograd).map_err(kernel)
    }

    fn c_out(&self) -> usize {
        match self {
            Self::Winograd(c) => c.c_out(),
            Self::Winograd2x2(c) => c.c_out(),
        }
    }

    pub(crate) fn forward(
        &self,
        inputs: &[Planes<'_>],
        n: usize,
        h: usize,
        w: usize,
        act: Activation,
    ) -> Result<Vec<f32>> {
        match self {
            Self::Winograd(c) => c.forward(inputs, n, h, w, act),
            Self::Winograd2x2(c) => c.forward(inputs, n, h, w, act),
        }
        .map_err(kernel)
    }
}

/// `CombinedUpsample`'s convA and convB for the CPU kernels (Winograd F(6x6, 3x3) for up3-up5 with AVX-512,
/// F(4x4, 3x3) for those without it and for up2, F(2x2, 3x3) for the deepest layers).
#[derive(Clone, Debug)]
pub struct CpuStage {
    conv_a: Conv3x3,
    conv_b: Conv3x3,
}

/// Whether `device` is the plain CPU backend (flex without autodiff), where [`CpuStage`] runs.
pub fn is_plain_cpu(device: &Device) -> bool {
    !device.is_autodiff() && *device == Device::flex()
}

fn conv3x3(conv: &Conv2d) -> Result<Conv3x3> {
    let [c_out, c_in, kh, kw] = conv.weight.dims();
    if (kh, kw) != (3, 3) || conv.stride != [1, 1] || conv.groups != 1 {
        return Err(ModelError::Input(format!("not a 3x3 stride-1 convolution: {:?}", conv.weight.dims())));
    }
    let (weight, bias) = conv_values(conv)?;
    Conv3x3::new(c_in, c_out, &weight, &bias)
}

fn kernel_data(e: impl std::fmt::Debug) -> ModelError {
    ModelError::Input(format!("tensor data is not f32: {e:?}"))
}

pub(crate) fn kernel(e: KernelError) -> ModelError {
    ModelError::Input(e.to_string())
}

/// A tensor's values as a vector (a copy: flex's buffers are not a `Vec<f32>`'s allocation).
pub(crate) fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().try_into_vec::<f32>().map_err(kernel_data)
}

/// A tensor's values, read in place from its data (`Tensor::into_data` moves a tensor that is not shared).
pub(crate) fn f32s(data: &TensorData) -> Result<&[f32]> {
    data.as_slice::<f32>().map_err(kernel_data)
}

/// Bilinear `align_corners=True` resize of `[N, C, h, w]` values to `height x width`.
fn resized(t: Tensor<4>, height: usize, width: usize) -> Result<Vec<f32>> {
    let [n, c, h, w] = t.dims();
    let data = t.into_data();
    resize_bilinear_aligned(f32s(&data)?, n * c, (h, w), (height, width)).map_err(kernel)
}

/// UDFNet's head with the range attention maps folded in: `conv_out(RAM)` with `RAM = K·x` is `(W·K)·x + b`,
/// so per image the `n_bins x 48` product `W·K` (in f64) is formed and [`BinHead`] runs straight on the mViT
/// input, without the `48 x H x W` maps.
#[derive(Clone, Debug)]
pub struct CpuHead {
    /// `conv_out.0.weight`, `[n_bins][48]`.
    weight: Vec<f64>,
    bias: Vec<f32>,
    n_bins: usize,
}

impl CpuHead {
    /// From `conv_out.0`.
    pub fn new(conv: &Conv2d) -> Result<Self> {
        let n_bins = conv.weight.dims()[0];
        let (w, bias) = conv_values(conv)?;
        Ok(Self { weight: w.iter().map(|&v| f64::from(v)).collect(), bias, n_bins })
    }

    /// `x` holds the mViT input's values, `[N, C, H, W]` with `dims`. With `spread`, also the spread σ of each
    /// pixel's bin distribution ([`BinHead::forward_with_spread`]).
    ///
    /// # Shapes
    /// x `[N, C, H, W]`, kernels `[N, C, C]`, centres `[N, n_bins]` → depth `[N, 1, H, W]`, σ `[N, 1, H, W]`
    pub fn forward(
        &self,
        x: &[f32],
        dims: [usize; 4],
        kernels: Tensor<3>,
        centers: Tensor<2>,
        spread: bool,
    ) -> Result<(Tensor<4>, Option<Tensor<4>>)> {
        let [n, c, h, w] = dims;
        let device = centers.device();
        let kernels = values(kernels)?;
        let centers = values(centers)?;
        let nb = self.n_bins;
        let mut depth = Vec::with_capacity(n * h * w);
        let mut sigma = Vec::with_capacity(if spread { n * h * w } else { 0 });
        let images = x.chunks_exact(c * h * w).zip(kernels.chunks_exact(c * c)).zip(centers.chunks_exact(nb));
        for ((features, k), centers) in images {
            // W'[b][j] = Σ_i W[b][i]·K[i][j]
            let mut fused = vec![0f32; nb * c];
            for (b, row) in fused.chunks_exact_mut(c).enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = (0..c).map(|i| self.weight[b * c + i] * f64::from(k[i * c + j])).sum::<f64>() as f32;
                }
            }
            let head = BinHead::new(nb, c, &fused, &self.bias).map_err(kernel)?;
            if spread {
                let (d, s) = head.forward_with_spread(features, h * w, centers).map_err(kernel)?;
                depth.extend(d);
                sigma.extend(s);
            } else {
                depth.extend(head.forward(features, h * w, centers).map_err(kernel)?);
            }
        }
        let tensor = |v: Vec<f32>| Tensor::from_data(TensorData::new(v, [n, 1, h, w]), &device);
        Ok((tensor(depth), spread.then(|| tensor(sigma))))
    }
}

impl CpuStage {
    /// Transforms the filters of a stage's two convolutions.
    pub fn new(conv_a: &Conv2d, conv_b: &Conv2d) -> Result<Self> {
        Ok(Self { conv_a: conv3x3(conv_a)?, conv_b: conv3x3(conv_b)? })
    }

    /// `x` and `prior` are resized to the skip's size (bilinear, `align_corners=True`), then convA and convB
    /// with LeakyReLU(`slope`) run on `[x, skip, prior]`. A Winograd convA resizes them as it reads them.
    ///
    /// # Shapes
    /// x `[N, Cx, h, w]`, skip `[N, Cs, H, W]`, prior `[N, 2, Hp, Wp]` → `[N, c_out, H, W]`
    pub fn forward(&self, x: Tensor<4>, skip: Tensor<4>, prior: Tensor<4>, slope: f32) -> Result<Tensor<4>> {
        let [n, _, h, w] = skip.dims();
        let device = skip.device();
        let act = Activation::LeakyRelu(slope);
        let y = match &self.conv_a {
            Conv3x3::Winograd(conv) => {
                let sizes = [x.dims(), skip.dims(), prior.dims()];
                let data = [x.into_data(), skip.into_data(), prior.into_data()];
                let mut inputs = Vec::with_capacity(data.len());
                for (data, [_, channels, height, width]) in data.iter().zip(sizes) {
                    inputs.push(Input::Resized { planes: Planes { data: f32s(data)?, channels }, height, width });
                }
                let y = conv.forward_inputs(&inputs, n, h, w, act).map_err(kernel)?;
                drop(inputs);
                // x and the skip are read by nobody else; the prior is shared by every stage.
                let [x, skip, _] = data;
                recycle_data(x);
                recycle_data(skip);
                y
            }
            Conv3x3::Winograd2x2(_) => {
                let channels = [x.dims()[1], skip.dims()[1], prior.dims()[1]];
                let (x, prior) = (resized(x, h, w)?, resized(prior, h, w)?);
                let skip = skip.into_data();
                let data = [x.as_slice(), f32s(&skip)?, prior.as_slice()];
                let planes: Vec<Planes> =
                    data.iter().zip(channels).map(|(&d, channels)| Planes { data: d, channels }).collect();
                let y = self.conv_a.forward(&planes, n, h, w, act)?;
                drop(planes);
                recycle(x);
                recycle(prior);
                recycle_data(skip);
                y
            }
        };
        let c_mid = self.conv_a.c_out();
        let z = self.conv_b.forward(&[Planes { data: &y, channels: c_mid }], n, h, w, act)?;
        recycle(y);
        Ok(Tensor::from_data(TensorData::new(z, [n, self.conv_b.c_out(), h, w]), &device))
    }
}

/// Replaces a convolution's weight by an empty tensor (`[c_out, c_in, 0, 0]`, on the same device): for a layer
/// that only the CPU kernels run, which keep its values in their own form. The bias stays (it is small).
pub(crate) fn release_weight(conv: &mut Conv2d) {
    let [c_out, c_in, ..] = conv.weight.dims();
    let device = conv.weight.device();
    conv.weight = Param::from_tensor(Tensor::empty([c_out, c_in, 0, 0], &device));
}

/// Weight and bias of a folded convolution as plain values.
pub fn conv_values(conv: &Conv2d) -> Result<(Vec<f32>, Vec<f32>)> {
    let c_out = conv.weight.dims()[0];
    let weight = values(conv.weight.val())?;
    let bias = match &conv.bias {
        Some(b) => values(b.val())?,
        None => vec![0.0; c_out],
    };
    Ok((weight, bias))
}
