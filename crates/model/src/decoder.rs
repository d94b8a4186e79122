//! The U-Net decoder with the prior injected at every stage (spec §1.3).

use std::sync::Arc;

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor, TensorData};
use uwdepth_kernels::mobilenet;

use crate::cpu_stage::{CpuStage, conv_values, f32s, is_plain_cpu, kernel, release_weight};
use crate::encoder::{EncoderFeatures, LAST_CHANNELS};
use crate::error::Result;
use crate::export::Exporter;
use crate::layers::{ConvSpec, cat_channels, conv_forward, conv_leaky_forward, conv2d_from};
use crate::state_dict::StateDict;

/// `decoder_width = 0.6`: the bottleneck has `int(1280 · 0.6)` channels.
pub const BOTTLENECK_CHANNELS: usize = 768;
/// Channels of the decoder output (48 minus the two prior channels concatenated after it).
pub const OUT_CHANNELS: usize = 46;
/// Prior channels (S1, S2).
pub const PRIOR_CHANNELS: usize = 2;
/// Negative slope of the decoder's LeakyReLU.
const LEAKY_SLOPE: f64 = 0.2;

/// Bilinear resize with `align_corners=True` (the reference's `F.interpolate`).
pub fn resize_bilinear_aligned(x: Tensor<4>, height: usize, width: usize) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    if (h, w) == (height, width) {
        return x;
    }
    #[cfg(feature = "train")]
    return crate::train_ops::resize_bilinear(x, height, width);
    #[cfg(not(feature = "train"))]
    burn::tensor::module::interpolate(
        x,
        burn::tensor::ops::InterpolateOptions::new(burn::tensor::ops::InterpolateMode::Bilinear)
            .with_align_corners(true)
            .with_output_size([height, width]),
    )
}

/// `CombinedUpsample`: resize `x` and the prior to the skip's size, concatenate `[x, skip, prior]`, then two
/// 3x3 convolutions with LeakyReLU(0.2).
#[derive(Module, Debug)]
pub struct CombinedUpsample {
    /// `convA`.
    conv_a: Conv2d,
    /// `convB`.
    conv_b: Conv2d,
    /// The same convolutions for the CPU kernels (inference form on the CPU only, see [`crate::cpu_stage`]).
    #[module(skip)]
    cpu: Option<Arc<CpuStage>>,
}

impl CombinedUpsample {
    fn from_state_dict(
        sd: &mut StateDict,
        prefix: &str,
        (c_in, c_out): (usize, usize),
        cpu_kernels: bool,
        device: &Device,
    ) -> Result<Self> {
        let conv_a = conv2d_from(sd, &format!("{prefix}.convA"), ConvSpec::new(c_in, c_out, 3, 1), device)?;
        let conv_b = conv2d_from(sd, &format!("{prefix}.convB"), ConvSpec::new(c_out, c_out, 3, 1), device)?;
        let cpu =
            if cpu_kernels && is_plain_cpu(device) { Some(Arc::new(CpuStage::new(&conv_a, &conv_b)?)) } else { None };
        Ok(Self { conv_a, conv_b, cpu })
    }

    /// Frees the burn copies of convA's and convB's weights if the CPU kernels hold them in their own form.
    fn release_cpu_copies(&mut self) -> bool {
        if self.cpu.is_none() {
            return false;
        }
        release_weight(&mut self.conv_a);
        release_weight(&mut self.conv_b);
        true
    }

    /// # Shapes
    /// x `[N, Cx, h, w]`, skip `[N, Cs, H, W]`, prior `[N, 2, Hp, Wp]` → `[N, c_out, H, W]`
    pub fn forward(&self, x: Tensor<4>, skip: Tensor<4>, prior: Tensor<4>) -> Result<Tensor<4>> {
        if let Some(cpu) = self.cpu.as_ref().filter(|_| is_plain_cpu(&skip.device())) {
            return cpu.forward(x, skip, prior, LEAKY_SLOPE as f32);
        }
        let [_, _, h, w] = skip.dims();
        let x = resize_bilinear_aligned(x, h, w); // [N, Cx, H, W]
        let prior = resize_bilinear_aligned(prior, h, w); // [N, 2, H, W]
        let cat = cat_channels(vec![x, skip, prior]); // [N, Cx + Cs + 2, H, W]
        let y = conv_leaky_forward(&self.conv_a, cat, LEAKY_SLOPE);
        Ok(conv_leaky_forward(&self.conv_b, y, LEAKY_SLOPE))
    }
}

/// The padded 1x1 bottleneck on the CPU: the GEMM over the `h x w` input, placed inside a ring of the bias (the
/// zero padding's output).
///
/// # Shapes
/// `[N, 1280, h, w]` → `[N, 768, h + 2, w + 2]`
fn padded_conv1x1_cpu(conv: &mobilenet::Pointwise, x: Tensor<4>) -> Result<Tensor<4>> {
    let [n, _, h, w] = x.dims();
    let device = x.device();
    let data = x.into_data();
    let inner = conv.forward(f32s(&data)?, n, h * w).map_err(kernel)?;
    let bias = conv.bias();
    let (hp, wp) = (h + 2, w + 2);
    let mut out = Vec::with_capacity(n * bias.len() * hp * wp);
    for (plane, &b) in inner.chunks_exact(h * w).zip(bias.iter().cycle()) {
        out.extend(std::iter::repeat_n(b, wp));
        for row in plane.chunks_exact(w) {
            out.push(b);
            out.extend_from_slice(row);
            out.push(b);
        }
        out.extend(std::iter::repeat_n(b, wp));
    }
    Ok(Tensor::from_data(TensorData::new(out, [n, bias.len(), hp, wp]), &device))
}

/// The decoder's intermediate outputs (for parity checks).
#[derive(Clone, Debug, Default)]
pub struct DecoderTrace {
    /// After the padded 1x1 conv, `[N, 768, h + 2, w + 2]`.
    pub conv1x1: Option<Tensor<4>>,
    /// Outputs of up0..up5.
    pub up: Vec<Tensor<4>>,
    /// Wall time of each step (`conv1x1`, `up0`..`up5`) in seconds.
    pub times_s: Vec<(String, f64)>,
    /// Whether the outputs are kept (`conv1x1`, `up`), or only the times.
    pub keep_tensors: bool,
}

/// `Decoder(in_channels=1280, out_channels=46, prior_channels=2)`.
#[derive(Module, Debug)]
pub struct Decoder {
    /// 1x1 conv **with padding 1** (spec §1.3 oddity, kept because the weights were trained with it).
    conv1x1: Conv2d,
    up: Vec<CombinedUpsample>,
    /// `conv1x1` for the CPU kernels (its bias also fills the padding ring).
    #[module(skip)]
    cpu_conv1x1: Option<Arc<mobilenet::Pointwise>>,
}

/// `(x channels, skip channels, output channels)` of up0..up5 (spec §1.3 table).
const STAGES: [(usize, usize, usize); 6] =
    [(768, 320, 384), (384, 160, 384), (384, 64, 192), (192, 32, 96), (96, 24, 96), (96, 16, OUT_CHANNELS)];

impl Decoder {
    /// Writes `decoder.*`.
    pub fn export(&self, ex: &mut Exporter) {
        ex.conv("decoder.conv1x1", &self.conv1x1);
        for (i, up) in self.up.iter().enumerate() {
            ex.conv(&format!("decoder.up{i}.convA"), &up.conv_a);
            ex.conv(&format!("decoder.up{i}.convB"), &up.conv_b);
        }
    }

    /// Loads `decoder.*`. With `cpu_kernels` (inference form) and a CPU `device`, the stages' filters are also
    /// prepared for the CPU kernels ([`crate::cpu_stage`]).
    pub fn from_state_dict(sd: &mut StateDict, cpu_kernels: bool, device: &Device) -> Result<Self> {
        let conv1x1 =
            conv2d_from(sd, "decoder.conv1x1", ConvSpec::new(LAST_CHANNELS, BOTTLENECK_CHANNELS, 1, 1), device)?;
        let up = STAGES
            .iter()
            .enumerate()
            .map(|(i, &(cx, cs, co))| {
                let channels = (cx + cs + PRIOR_CHANNELS, co);
                CombinedUpsample::from_state_dict(sd, &format!("decoder.up{i}"), channels, cpu_kernels, device)
            })
            .collect::<Result<_>>()?;
        let cpu_conv1x1 = if cpu_kernels && is_plain_cpu(device) {
            let (w, b) = conv_values(&conv1x1)?;
            let pw = mobilenet::Pointwise::new(LAST_CHANNELS, BOTTLENECK_CHANNELS, &w, &b, false).map_err(kernel)?;
            Some(Arc::new(pw))
        } else {
            None
        };
        Ok(Self { conv1x1, up, cpu_conv1x1 })
    }

    /// Frees the burn copies of the weights that the CPU kernels hold in their own form (the stages' 3x3
    /// filters, which they keep transformed, and the bottleneck's, packed): 10.9 M values (43.7 MB) for UDFNet.
    /// The decoder then runs only on the CPU and cannot be exported. Returns whether it freed them (only a
    /// decoder loaded for inference on the CPU has the kernels).
    pub(crate) fn release_cpu_copies(&mut self) -> bool {
        if self.cpu_conv1x1.is_none() {
            return false;
        }
        release_weight(&mut self.conv1x1);
        let mut all = true;
        for stage in &mut self.up {
            all &= stage.release_cpu_copies();
        }
        all
    }

    /// # Shapes
    /// features of `[N, 3, H, W]`, prior `[N, 2, H/2, W/2]` → `[N, 46, H/2, W/2]`
    ///
    /// The skips are consumed, so each is freed as soon as its stage has used it.
    pub fn forward(
        &self,
        feats: EncoderFeatures,
        prior: Tensor<4>,
        mut trace: Option<&mut DecoderTrace>,
    ) -> Result<Tensor<4>> {
        let [f2, f4, f6, f9, f15, f18, f19] = feats.skips;
        let mut clock = std::time::Instant::now();
        let mut x = match self.cpu_conv1x1.as_ref().filter(|_| is_plain_cpu(&f19.device())) {
            Some(conv) => padded_conv1x1_cpu(conv, f19)?,
            None => conv_forward(&self.conv1x1, f19), // [N, 768, h + 2, w + 2]
        };
        if let Some(t) = trace.as_deref_mut() {
            if t.keep_tensors {
                t.conv1x1 = Some(x.clone());
            }
            t.times_s.push(("decoder conv1x1".into(), clock.elapsed().as_secs_f64()));
        }
        for (i, (stage, skip)) in self.up.iter().zip([f18, f15, f9, f6, f4, f2]).enumerate() {
            clock = std::time::Instant::now();
            x = stage.forward(x, skip, prior.clone())?;
            if let Some(t) = trace.as_deref_mut() {
                if t.keep_tensors {
                    t.up.push(x.clone());
                }
                t.times_s.push((format!("decoder up{i}"), clock.elapsed().as_secs_f64()));
            }
        }
        Ok(x)
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    /// Freeing the plain copies empties every convolution weight the CPU kernels hold (their shapes' first two
    /// sizes kept) and leaves the biases; a decoder without the CPU kernels keeps its weights.
    #[test]
    fn releasing_the_cpu_copies_empties_every_weight_the_kernels_hold() {
        let device = Device::flex();
        let sd = || StateDict::from_tensors("random", BTreeMap::new()).with_default_init(3);
        let elements = |d: &Decoder| -> Vec<usize> {
            let convs = [&d.conv1x1].into_iter().chain(d.up.iter().flat_map(|s| [&s.conv_a, &s.conv_b]));
            convs.map(|c| c.weight.dims().iter().product()).collect()
        };
        let mut lean = Decoder::from_state_dict(&mut sd(), true, &device).unwrap();
        let before: usize = elements(&lean).iter().sum();
        assert_eq!(before, 10_933_440);
        assert!(lean.release_cpu_copies());
        assert!(elements(&lean).iter().all(|&n| n == 0));
        assert_eq!(lean.up[0].conv_a.weight.dims()[..2], [384, 1090]);
        assert!(lean.up.iter().all(|s| s.conv_a.bias.is_some() && s.conv_b.bias.is_some()));
        let mut plain = Decoder::from_state_dict(&mut sd(), false, &device).unwrap();
        assert!(!plain.release_cpu_copies());
        assert_eq!(elements(&plain).iter().sum::<usize>(), before);
    }
}
