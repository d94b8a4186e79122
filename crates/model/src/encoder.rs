//! MobileNetV2 feature extractor (torchvision `mobilenet_v2().features`, spec §1.2), BatchNorm folded.

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::tensor::activation::relu6;
use burn::tensor::{Device, Tensor};

use crate::error::Result;
use crate::export::Exporter;
use crate::layers::{ConvSpec, conv_bn_folded};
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

/// A convolution (BN folded) with an optional ReLU6.
#[derive(Module, Debug)]
pub struct ConvAct {
    conv: Conv2d,
    relu6: bool,
}

impl ConvAct {
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.conv.forward(x);
        if self.relu6 { relu6(y) } else { y }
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
                ex.conv_bn(&format!("{prefix}.conv.0.0"), &format!("{prefix}.conv.0.1"), &self.depthwise.conv);
                ex.conv_bn(&format!("{prefix}.conv.1"), &format!("{prefix}.conv.2"), &self.project.conv);
            }
            Some(e) => {
                ex.conv_bn(&format!("{prefix}.conv.0.0"), &format!("{prefix}.conv.0.1"), &e.conv);
                ex.conv_bn(&format!("{prefix}.conv.1.0"), &format!("{prefix}.conv.1.1"), &self.depthwise.conv);
                ex.conv_bn(&format!("{prefix}.conv.2"), &format!("{prefix}.conv.3"), &self.project.conv);
            }
        }
    }

    /// # Shapes
    /// `[N, c_in, H, W]` → `[N, c_out, H/stride, W/stride]`
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let h = match &self.expand {
            Some(e) => e.forward(x.clone()),
            None => x.clone(),
        };
        let y = self.project.forward(self.depthwise.forward(h));
        if self.residual { y + x } else { y }
    }

    fn from_state_dict(
        sd: &mut StateDict,
        prefix: &str,
        (c_in, c_out, t, stride): (usize, usize, usize, usize),
        device: &Device,
    ) -> Result<Self> {
        let hidden = c_in * t;
        let conv_act = |sd: &mut StateDict, conv: &str, bn: &str, spec: ConvSpec, relu6: bool| -> Result<ConvAct> {
            Ok(ConvAct { conv: conv_bn_folded(sd, conv, bn, spec, device)?, relu6 })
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
}

/// The encoder outputs the decoder uses: `feats[i]` for i in [`SKIP_INDICES`].
#[derive(Clone, Debug)]
pub struct EncoderFeatures {
    /// `feats[2]`, `feats[4]`, `feats[6]`, `feats[9]`, `feats[15]`, `feats[18]`, `feats[19]`.
    pub skips: [Tensor<4>; 7],
}

impl Encoder {
    /// Writes `encoder.original_model.features.*` (BN as identity plus bias, see [`crate::export`]).
    pub fn export(&self, ex: &mut Exporter) {
        let p = "encoder.original_model.features";
        ex.conv_bn(&format!("{p}.0.0"), &format!("{p}.0.1"), &self.stem.conv);
        for (i, b) in self.blocks.iter().enumerate() {
            b.export(ex, &format!("{p}.{}", i + 1));
        }
        ex.conv_bn(&format!("{p}.18.0"), &format!("{p}.18.1"), &self.head.conv);
    }

    /// Loads `encoder.original_model.features.*`.
    pub fn from_state_dict(sd: &mut StateDict, device: &Device) -> Result<Self> {
        let p = "encoder.original_model.features";
        let stem_spec = ConvSpec { c_in: 3, c_out: STEM_CHANNELS, kernel: 3, stride: 2, padding: 1, groups: 1 };
        let stem = ConvAct {
            conv: conv_bn_folded(sd, &format!("{p}.0.0"), &format!("{p}.0.1"), stem_spec, device)?,
            relu6: true,
        };
        let mut blocks = Vec::new();
        let mut c_in = STEM_CHANNELS;
        for (t, c, n, s) in IR_SETTINGS {
            for i in 0..n {
                let idx = blocks.len() + 1;
                let stride = if i == 0 { s } else { 1 };
                blocks.push(InvertedResidual::from_state_dict(
                    sd,
                    &format!("{p}.{idx}"),
                    (c_in, c, t, stride),
                    device,
                )?);
                c_in = c;
            }
        }
        let head_spec = ConvSpec::new(c_in, LAST_CHANNELS, 1, 0);
        let head = ConvAct {
            conv: conv_bn_folded(sd, &format!("{p}.18.0"), &format!("{p}.18.1"), head_spec, device)?,
            relu6: true,
        };
        Ok(Self { stem, blocks, head })
    }

    /// # Shapes
    /// `[N, 3, H, W]` → skips at 1/2 (16 ch), 1/4 (24), 1/8 (32), 1/16 (64), 1/32 (160), 1/32 (320), 1/32 (1280)
    pub fn forward(&self, rgb: Tensor<4>) -> EncoderFeatures {
        let mut feats: Vec<Tensor<4>> = Vec::with_capacity(SKIP_INDICES.len());
        let mut x = self.stem.forward(rgb); // feats[1]
        for (i, block) in self.blocks.iter().enumerate() {
            x = block.forward(x); // feats[i + 2]
            if SKIP_INDICES.contains(&(i + 2)) {
                feats.push(x.clone());
            }
        }
        feats.push(self.head.forward(x)); // feats[19]
        match <[Tensor<4>; 7]>::try_from(feats) {
            Ok(skips) => EncoderFeatures { skips },
            // Six block outputs are in SKIP_INDICES (2..=18) and the head adds feats[19]: always seven.
            Err(_) => unreachable!("the encoder collects exactly seven skips"),
        }
    }
}
