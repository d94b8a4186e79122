//! MobileNetV2 feature extractor (torchvision `mobilenet_v2().features`, spec §1.2), BatchNorm folded.

use std::sync::Arc;

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::tensor::activation::relu6;
use burn::tensor::module::batch_norm;
use burn::tensor::{Device, Tensor, TensorData};
use uwdepth_kernels::mobilenet;

use crate::cpu_stage::{conv_values, f32s, is_plain_cpu, kernel, release_weight};
use crate::error::{ModelError, Result};
use crate::export::Exporter;
use crate::layers::{
    BN_EPS, BatchNorm2d, ConvSpec, batch_norm_from, batch_norm_train_act, conv_bn_folded, conv_forward,
    conv2d_no_bias_from,
};
use crate::state_dict::StateDict;

/// torchvision's inverted-residual settings `(expansion t, channels c, repeats n, first stride s)`.
const IR_SETTINGS: [(usize, usize, usize, usize); 7] =
    [(1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 4, 2), (6, 96, 3, 1), (6, 160, 3, 2), (6, 320, 1, 1)];
/// Channels of the stem conv (`features.0`).
const STEM_CHANNELS: usize = 32;
/// Channels of the last 1x1 conv (`features.18`).
pub const LAST_CHANNELS: usize = 1280;
/// The `feats` indices the decoder uses (spec §1.2: outputs of torchvision blocks 1, 3, 5, 8, 14, 17, 18).
pub const SKIP_INDICES: [usize; 7] = [2, 4, 6, 9, 15, 18, 19];

/// Batch statistics of one BatchNorm in a train-mode forward pass.
#[derive(Clone, Debug)]
pub struct BatchStats {
    /// Batch mean per channel.
    pub mean: Tensor<1>,
    /// Biased batch variance per channel.
    pub variance: Tensor<1>,
    /// Values per channel (N·H·W), for the unbiased running variance.
    pub count: usize,
}

/// A convolution followed by BatchNorm and an optional ReLU6. In inference form the BatchNorm is folded into the
/// convolution (`bn` is `None`); in training form it is kept.
#[derive(Module, Debug)]
pub struct ConvAct {
    conv: Conv2d,
    bn: Option<BatchNorm2d>,
    relu6: bool,
}

impl ConvAct {
    /// Loads `conv_prefix` + `bn_prefix`, folded or not.
    fn load(
        sd: &mut StateDict,
        conv: &str,
        bn: &str,
        spec: ConvSpec,
        relu6: bool,
        fold: bool,
        device: &Device,
    ) -> Result<Self> {
        if fold {
            Ok(Self { conv: conv_bn_folded(sd, conv, bn, spec, device)?, bn: None, relu6 })
        } else {
            let c = spec.c_out;
            Ok(Self {
                conv: conv2d_no_bias_from(sd, conv, spec, device)?,
                bn: Some(batch_norm_from(sd, bn, c, device)?),
                relu6,
            })
        }
    }

    /// With `stats`, BatchNorm uses the batch statistics (train mode) and records them; without, the running ones.
    fn forward(&self, x: Tensor<4>, stats: Option<&mut Vec<BatchStats>>) -> Tensor<4> {
        let y = conv_forward(&self.conv, x);
        let y = match (&self.bn, stats) {
            (None, _) => y,
            (Some(bn), None) => {
                batch_norm(y, bn.weight.val(), bn.bias.val(), bn.running_mean.val(), bn.running_var.val(), BN_EPS)
            }
            (Some(bn), Some(stats)) => {
                // The ReLU6 is fused into the train-mode BatchNorm.
                let [n, _, h, w] = y.dims();
                let (out, mean, variance) = batch_norm_train_act(y, bn.weight.val(), bn.bias.val(), BN_EPS, self.relu6);
                stats.push(BatchStats { mean, variance, count: n * h * w });
                return out;
            }
        };
        if self.relu6 { relu6(y) } else { y }
    }

    /// `running = (1 - momentum)·running + momentum·batch` with the unbiased batch variance, as PyTorch does.
    fn update_running_stats(&mut self, stats: &mut std::slice::Iter<'_, BatchStats>, momentum: f64) {
        let (Some(bn), Some(s)) = (self.bn.as_mut(), stats.next()) else { return };
        let unbias = s.count as f64 / (s.count.max(2) - 1) as f64;
        // Running statistics are buffers, not parameters: detached from any autodiff graph, never trained.
        let mean = bn.running_mean.val().mul_scalar(1.0 - momentum) + s.mean.clone().detach().mul_scalar(momentum);
        let var =
            bn.running_var.val().mul_scalar(1.0 - momentum) + s.variance.clone().detach().mul_scalar(momentum * unbias);
        bn.running_mean = bn.running_mean.clone().map(|_| mean.detach()).set_require_grad(false);
        bn.running_var = bn.running_var.clone().map(|_| var.detach()).set_require_grad(false);
    }

    fn export(&self, ex: &mut Exporter, conv: &str, bn: &str) {
        match &self.bn {
            None => ex.conv_bn(conv, bn, &self.conv),
            Some(b) => {
                ex.tensor(&format!("{conv}.weight"), self.conv.weight.val());
                ex.batch_norm(bn, b);
            }
        }
    }
}

/// `InvertedResidual`: [1x1 expand + ReLU6] → 3x3 depthwise + ReLU6 → 1x1 project, plus the input when the
/// stride is 1 and the channels match.
#[derive(Module, Debug)]
pub struct InvertedResidual {
    expand: Option<ConvAct>,
    depthwise: ConvAct,
    project: ConvAct,
    residual: bool,
}

impl InvertedResidual {
    fn export(&self, ex: &mut Exporter, prefix: &str) {
        match &self.expand {
            None => {
                self.depthwise.export(ex, &format!("{prefix}.conv.0.0"), &format!("{prefix}.conv.0.1"));
                self.project.export(ex, &format!("{prefix}.conv.1"), &format!("{prefix}.conv.2"));
            }
            Some(e) => {
                e.export(ex, &format!("{prefix}.conv.0.0"), &format!("{prefix}.conv.0.1"));
                self.depthwise.export(ex, &format!("{prefix}.conv.1.0"), &format!("{prefix}.conv.1.1"));
                self.project.export(ex, &format!("{prefix}.conv.2"), &format!("{prefix}.conv.3"));
            }
        }
    }

    /// # Shapes
    /// `[N, c_in, H, W]` → `[N, c_out, H/stride, W/stride]`
    fn forward(&self, x: Tensor<4>, mut stats: Option<&mut Vec<BatchStats>>) -> Tensor<4> {
        let h = match &self.expand {
            Some(e) => e.forward(x.clone(), stats.as_deref_mut()),
            None => x.clone(),
        };
        let h = self.depthwise.forward(h, stats.as_deref_mut());
        let y = self.project.forward(h, stats);
        if self.residual { y + x } else { y }
    }

    fn convs_mut(&mut self) -> impl Iterator<Item = &mut ConvAct> {
        self.expand.iter_mut().chain([&mut self.depthwise, &mut self.project])
    }

    fn from_state_dict(
        sd: &mut StateDict,
        prefix: &str,
        (c_in, c_out, t, stride): (usize, usize, usize, usize),
        fold: bool,
        device: &Device,
    ) -> Result<Self> {
        let hidden = c_in * t;
        let conv_act = |sd: &mut StateDict, conv: &str, bn: &str, spec: ConvSpec, relu6: bool| -> Result<ConvAct> {
            ConvAct::load(sd, conv, bn, spec, relu6, fold, device)
        };
        let dw = ConvSpec { c_in: hidden, c_out: hidden, kernel: 3, stride, padding: 1, groups: hidden };
        let (expand, depthwise, project) = if t == 1 {
            // conv.0 = [dw conv, BN, ReLU6], conv.1 = project conv, conv.2 = BN
            let dwc = conv_act(sd, &format!("{prefix}.conv.0.0"), &format!("{prefix}.conv.0.1"), dw, true)?;
            let proj = ConvSpec::new(hidden, c_out, 1, 0);
            let p = conv_act(sd, &format!("{prefix}.conv.1"), &format!("{prefix}.conv.2"), proj, false)?;
            (None, dwc, p)
        } else {
            let exp = ConvSpec::new(c_in, hidden, 1, 0);
            let e = conv_act(sd, &format!("{prefix}.conv.0.0"), &format!("{prefix}.conv.0.1"), exp, true)?;
            let dwc = conv_act(sd, &format!("{prefix}.conv.1.0"), &format!("{prefix}.conv.1.1"), dw, true)?;
            let proj = ConvSpec::new(hidden, c_out, 1, 0);
            let p = conv_act(sd, &format!("{prefix}.conv.2"), &format!("{prefix}.conv.3"), proj, false)?;
            (Some(e), dwc, p)
        };
        Ok(Self { expand, depthwise, project, residual: stride == 1 && c_in == c_out })
    }
}

/// The 19 blocks of `mobilenet_v2().features`.
#[derive(Module, Debug)]
pub struct Encoder {
    stem: ConvAct,
    blocks: Vec<InvertedResidual>,
    head: ConvAct,
    /// The same blocks for the CPU kernels (inference form on the CPU only, see [`crate::cpu_stage`]).
    #[module(skip)]
    cpu: Option<Arc<CpuEncoder>>,
}

/// The folded encoder as [`uwdepth_kernels::mobilenet`] blocks.
#[derive(Clone, Debug)]
pub struct CpuEncoder {
    stem: mobilenet::Stem,
    blocks: Vec<mobilenet::InvertedResidual>,
    head: mobilenet::Pointwise,
}

impl CpuEncoder {
    fn new(encoder: &Encoder) -> Result<Self> {
        let pointwise = |c: &ConvAct| -> Result<mobilenet::Pointwise> {
            let [c_out, c_in, _, _] = c.conv.weight.dims();
            let (w, b) = conv_values(&c.conv)?;
            mobilenet::Pointwise::new(c_in, c_out, &w, &b, c.relu6).map_err(kernel)
        };
        let (w, b) = conv_values(&encoder.stem.conv)?;
        let [c_out, c_in, _, _] = encoder.stem.conv.weight.dims();
        let stem = mobilenet::Stem::new(c_in, c_out, &w, &b).map_err(kernel)?;
        let blocks = encoder
            .blocks
            .iter()
            .map(|block| {
                let dw = &block.depthwise.conv;
                let (w, b) = conv_values(dw)?;
                let depthwise = mobilenet::Depthwise::new(dw.weight.dims()[0], dw.stride[0], &w, &b).map_err(kernel)?;
                let expand = block.expand.as_ref().map(pointwise).transpose()?;
                mobilenet::InvertedResidual::new(expand, depthwise, pointwise(&block.project)?).map_err(kernel)
            })
            .collect::<Result<_>>()?;
        Ok(Self { stem, blocks, head: pointwise(&encoder.head)? })
    }

    /// [`Encoder::forward`] in eval mode on the CPU kernels; `lap(block)` after each block.
    fn forward(&self, rgb: Tensor<4>, mut lap: impl FnMut(usize)) -> Result<EncoderFeatures> {
        let [n, _, h, w] = rgb.dims();
        let device = rgb.device();
        let rgb = rgb.into_data();
        let mut x = self.stem.forward(f32s(&rgb)?, n, h, w).map_err(kernel)?;
        let (mut h, mut w) = (h.div_ceil(2), w.div_ceil(2));
        lap(0);
        let mut skips = Vec::with_capacity(SKIP_INDICES.len());
        // A block's input that is a skip is moved into its tensor once the block has read it, not copied.
        let mut x_shape = [n, x.len() / (n * h * w).max(1), h, w];
        for (i, block) in self.blocks.iter().enumerate() {
            let y = block.forward(&x, n, h, w).map_err(kernel)?;
            let input = std::mem::replace(&mut x, y);
            if SKIP_INDICES.contains(&(i + 1)) {
                skips.push(Tensor::<4>::from_data(TensorData::new(input, x_shape), &device));
            } else {
                uwdepth_kernels::buffers::recycle(input);
            }
            let s = block.stride();
            (h, w) = ((h - 1) / s + 1, (w - 1) / s + 1);
            x_shape = [n, block.c_out(), h, w];
            lap(i + 1);
        }
        let head = self.head.forward(&x, n, h * w).map_err(kernel)?;
        // The last block's output is the skip before the head.
        if SKIP_INDICES.contains(&(self.blocks.len() + 1)) {
            skips.push(Tensor::<4>::from_data(TensorData::new(x, x_shape), &device));
        }
        skips.push(Tensor::from_data(TensorData::new(head, [n, LAST_CHANNELS, h, w]), &device));
        lap(self.blocks.len() + 1);
        <[Tensor<4>; 7]>::try_from(skips)
            .map(|skips| EncoderFeatures { skips })
            .map_err(|_| ModelError::Input("the encoder collects exactly seven skips".into()))
    }
}

/// The encoder outputs the decoder uses: `feats[i]` for i in [`SKIP_INDICES`].
#[derive(Clone, Debug)]
pub struct EncoderFeatures {
    /// `feats[2]`, `feats[4]`, `feats[6]`, `feats[9]`, `feats[15]`, `feats[18]`, `feats[19]`.
    pub skips: [Tensor<4>; 7],
}

impl Encoder {
    /// Writes `encoder.original_model.features.*` (folded BN as identity plus bias, see [`crate::export`]).
    pub fn export(&self, ex: &mut Exporter) {
        let p = "encoder.original_model.features";
        self.stem.export(ex, &format!("{p}.0.0"), &format!("{p}.0.1"));
        for (i, b) in self.blocks.iter().enumerate() {
            b.export(ex, &format!("{p}.{}", i + 1));
        }
        self.head.export(ex, &format!("{p}.18.0"), &format!("{p}.18.1"));
    }

    /// Applies the batch statistics of a train-mode pass ([`forward`](Self::forward) with `stats`) to the running
    /// statistics, in forward order.
    pub fn update_running_stats(&mut self, stats: &[BatchStats], momentum: f64) {
        let mut it = stats.iter();
        self.convs_mut().for_each(|conv| conv.update_running_stats(&mut it, momentum));
    }

    /// Every convolution, in forward order: the stem, each block's, the head.
    fn convs_mut(&mut self) -> impl Iterator<Item = &mut ConvAct> {
        std::iter::once(&mut self.stem)
            .chain(self.blocks.iter_mut().flat_map(InvertedResidual::convs_mut))
            .chain([&mut self.head])
    }

    /// Frees the burn copies of the weights that the CPU kernels hold in their own form (every convolution's;
    /// the kernels keep them packed): 2.19 M values (8.8 MB) for MobileNetV2's features. The encoder then runs only
    /// on the CPU kernels, in eval mode, and cannot be exported. Returns whether it freed them (only an encoder
    /// loaded for inference on the CPU has the kernels).
    pub(crate) fn release_cpu_copies(&mut self) -> bool {
        if self.cpu.is_none() {
            return false;
        }
        self.convs_mut().for_each(|c| release_weight(&mut c.conv));
        true
    }

    /// Loads `encoder.original_model.features.*`, with BatchNorm folded (`fold`, inference) or kept (training).
    pub fn from_state_dict(sd: &mut StateDict, fold: bool, device: &Device) -> Result<Self> {
        let p = "encoder.original_model.features";
        let stem_spec = ConvSpec { c_in: 3, c_out: STEM_CHANNELS, kernel: 3, stride: 2, padding: 1, groups: 1 };
        let stem = ConvAct::load(sd, &format!("{p}.0.0"), &format!("{p}.0.1"), stem_spec, true, fold, device)?;
        let mut blocks = Vec::new();
        let mut c_in = STEM_CHANNELS;
        for (t, c, n, s) in IR_SETTINGS {
            for i in 0..n {
                let prefix = format!("{p}.{}", blocks.len() + 1);
                let stride = if i == 0 { s } else { 1 };
                blocks.push(InvertedResidual::from_state_dict(sd, &prefix, (c_in, c, t, stride), fold, device)?);
                c_in = c;
            }
        }
        let head_spec = ConvSpec::new(c_in, LAST_CHANNELS, 1, 0);
        let head = ConvAct::load(sd, &format!("{p}.18.0"), &format!("{p}.18.1"), head_spec, true, fold, device)?;
        let mut encoder = Self { stem, blocks, head, cpu: None };
        if fold && is_plain_cpu(device) {
            encoder.cpu = Some(Arc::new(CpuEncoder::new(&encoder)?));
        }
        Ok(encoder)
    }

    /// # Shapes
    /// `[N, 3, H, W]` → skips at 1/2 (16 ch), 1/4 (24), 1/8 (32), 1/16 (64), 1/32 (160), 1/32 (320), 1/32 (1280)
    ///
    /// With `stats`, BatchNorm runs in train mode (batch statistics, recorded in forward order).
    ///
    /// With `times`, the wall time of each block (`features.0` .. `features.18`) is appended.
    pub fn forward(
        &self,
        rgb: Tensor<4>,
        mut stats: Option<&mut Vec<BatchStats>>,
        mut times: Option<&mut Vec<(String, f64)>>,
    ) -> Result<EncoderFeatures> {
        let mut feats: Vec<Tensor<4>> = Vec::with_capacity(SKIP_INDICES.len());
        let mut clock = std::time::Instant::now();
        let mut lap = |times: &mut Option<&mut Vec<(String, f64)>>, block: usize| {
            if let Some(t) = times.as_deref_mut() {
                t.push((format!("encoder features.{block}"), clock.elapsed().as_secs_f64()));
                clock = std::time::Instant::now();
            }
        };
        if let Some(cpu) = self.cpu.as_ref().filter(|_| stats.is_none() && is_plain_cpu(&rgb.device())) {
            return cpu.forward(rgb, |block| lap(&mut times, block));
        }
        let mut x = self.stem.forward(rgb, stats.as_deref_mut()); // feats[1]
        lap(&mut times, 0);
        for (i, block) in self.blocks.iter().enumerate() {
            x = block.forward(x, stats.as_deref_mut()); // feats[i + 2]
            if SKIP_INDICES.contains(&(i + 2)) {
                feats.push(x.clone());
            }
            lap(&mut times, i + 1);
        }
        feats.push(self.head.forward(x, stats)); // feats[19]
        lap(&mut times, self.blocks.len() + 1);
        // Six block outputs are in SKIP_INDICES (2..=18) and the head adds feats[19]: always seven.
        <[Tensor<4>; 7]>::try_from(feats)
            .map(|skips| EncoderFeatures { skips })
            .map_err(|_| ModelError::Input("the encoder collects exactly seven skips".into()))
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    /// Freeing the plain copies empties every convolution weight of the encoder (the CPU kernels hold them
    /// packed) and leaves the biases; an encoder without the CPU kernels keeps its weights.
    #[test]
    fn releasing_the_cpu_copies_empties_every_convolution_weight() {
        let device = Device::flex();
        let sd = || StateDict::from_tensors("random", BTreeMap::new()).with_default_init(3);
        let elements =
            |e: &mut Encoder| -> Vec<usize> { e.convs_mut().map(|c| c.conv.weight.dims().iter().product()).collect() };
        let mut lean = Encoder::from_state_dict(&mut sd(), true, &device).unwrap();
        let before: usize = elements(&mut lean).iter().sum();
        assert_eq!(before, 2_189_760);
        assert!(lean.release_cpu_copies());
        assert!(elements(&mut lean).iter().all(|&n| n == 0));
        assert_eq!(lean.head.conv.weight.dims()[..2], [LAST_CHANNELS, 320]);
        assert!(lean.head.conv.bias.is_some() && lean.stem.conv.bias.is_some());
        let mut plain = Encoder::from_state_dict(&mut sd(), false, &device).unwrap();
        assert!(!plain.release_cpu_copies());
        assert_eq!(elements(&mut plain).iter().sum::<usize>(), before);
    }
}
