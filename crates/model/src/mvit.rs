//! The mini-ViT adaptive-bins module (spec §1.4): patch embedding, learned positional encodings, 4 transformer
//! layers, the bins MLP (Softplus + 0.1) and the range attention maps.

use std::sync::Arc;

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::nn::conv::Conv2d;
use burn::tensor::activation::{leaky_relu, softplus};
use burn::tensor::{Device, Tensor, TensorData};
use uwdepth_kernels::patch::PatchEmbed;
use uwdepth_kernels::transformer as cpu_transformer;

use crate::cpu_stage::{conv_values, f32s, is_plain_cpu, kernel, release_weight};

use crate::error::{ModelError, Result};
use crate::export::Exporter;
use crate::layers::{ConvSpec, conv_forward, conv2d_from, linear_from, to_tensor};
use crate::state_dict::StateDict;
use crate::transformer::{EMBEDDING_DIM, TransformerEncoderLayer};

/// Side of the square patches.
pub const PATCH_SIZE: usize = 16;
/// Columns of the positional-encoding table: the most patches the model accepts.
pub const MAX_PATCHES: usize = 500;
/// Tokens used as range-attention kernels (tokens 1..=48); the model needs at least 49 patches.
pub const NUM_QUERY_KERNELS: usize = 48;
/// Transformer layers.
pub const NUM_LAYERS: usize = 4;
/// Hidden width of the bins MLP.
const MLP_HIDDEN: usize = 256;
/// Negative slope of the MLP's LeakyReLU.
const MLP_LEAKY_SLOPE: f64 = 0.01;
/// Added to every Softplus output of the MLP (the code's eps; the paper says 1e-3 on the logits, spec §10).
pub const BIN_EPS: f64 = 0.1;

/// mViT outputs.
#[derive(Clone, Debug)]
pub struct MvitOutput {
    /// Predicted depth range r, `[N, 1]` (≥ 0.1).
    pub max_depth: Tensor<2>,
    /// Normalised bin widths, `[N, n_bins]`, summing to 1.
    pub widths: Tensor<2>,
    /// The range-attention kernels (transformer tokens 1..=48), `[N, 48 kernels, 48]`.
    pub kernels: Tensor<3>,
    /// Range attention maps, `[N, 48, H, W]`, when asked for: `RAM[k] = Σ_c kernels[k][c]·x[c]`.
    pub range_attention_maps: Option<Tensor<4>>,
}

/// Intermediates of the mViT (for parity checks).
#[derive(Clone, Debug, Default)]
pub struct MvitTrace {
    /// Patch conv output before the positional encodings, `[N, 48, h, w]`.
    pub patch_conv: Option<Tensor<4>>,
    /// Transformer input, `[N, S, 48]` (batch-first).
    pub tokens_in: Option<Tensor<3>>,
    /// Each layer's output, `[N, S, 48]`.
    pub layer_out: Vec<Tensor<3>>,
}

/// `mViT(in_channels=48, embedding_dim=48, patch_size=16, num_heads=4, num_query_kernels=48, n_bins)`.
#[derive(Module, Debug)]
pub struct MiniVit {
    /// `patch_transformer_encoder.embedding_convPxP`.
    embedding_conv: Conv2d,
    /// `patch_transformer_encoder.positional_encodings`, `[48, 500]`.
    positional_encodings: Param<Tensor<2>>,
    layers: Vec<TransformerEncoderLayer>,
    /// `mlp.0`, `mlp.2`, `mlp.4`.
    mlp: Vec<Linear>,
    /// The patch embedding for the CPU kernels (inference form on the CPU only).
    #[module(skip)]
    cpu_patch: Option<Arc<PatchEmbed>>,
    /// The transformer layers for the CPU kernels (inference form on the CPU only, eval mode).
    #[module(skip)]
    cpu_layers: Option<Arc<Vec<cpu_transformer::EncoderLayer>>>,
}

impl MiniVit {
    /// Frees the burn copy of the patch embedding's weight (590 k values, 2.36 MB) if the CPU kernel holds it in
    /// its own form; the inference form on the CPU then always runs that kernel (its input's values are always
    /// given there). Returns whether it freed it.
    pub(crate) fn release_cpu_copies(&mut self) -> bool {
        if self.cpu_patch.is_none() {
            return false;
        }
        release_weight(&mut self.embedding_conv);
        true
    }

    /// Writes `mViT.*`.
    pub fn export(&self, ex: &mut Exporter) {
        let p = "mViT.patch_transformer_encoder";
        ex.conv(&format!("{p}.embedding_convPxP"), &self.embedding_conv);
        ex.tensor(&format!("{p}.positional_encodings"), self.positional_encodings.val());
        for (i, layer) in self.layers.iter().enumerate() {
            layer.export(ex, &format!("{p}.transformer_encoder.layers.{i}"));
        }
        for (linear, idx) in self.mlp.iter().zip([0, 2, 4]) {
            ex.linear(&format!("mViT.mlp.{idx}"), linear);
        }
    }

    /// Loads `mViT.*` for `n_bins` bins. With `cpu_kernels` and a CPU `device`, the patch embedding is also
    /// prepared for the CPU kernels.
    pub fn from_state_dict(sd: &mut StateDict, n_bins: usize, cpu_kernels: bool, device: &Device) -> Result<Self> {
        let e = EMBEDDING_DIM;
        let p = "mViT.patch_transformer_encoder";
        let spec = ConvSpec { c_in: e, c_out: e, kernel: PATCH_SIZE, stride: PATCH_SIZE, padding: 0, groups: 1 };
        let embedding_conv = conv2d_from(sd, &format!("{p}.embedding_convPxP"), spec, device)?;
        let pos = sd.require(&format!("{p}.positional_encodings"), &[e, MAX_PATCHES])?;
        let layers: Vec<TransformerEncoderLayer> = (0..NUM_LAYERS)
            .map(|i| {
                TransformerEncoderLayer::from_state_dict(sd, &format!("{p}.transformer_encoder.layers.{i}"), device)
            })
            .collect::<Result<_>>()?;
        let mlp = vec![
            linear_from(sd, "mViT.mlp.0", e, MLP_HIDDEN, device)?,
            linear_from(sd, "mViT.mlp.2", MLP_HIDDEN, MLP_HIDDEN, device)?,
            linear_from(sd, "mViT.mlp.4", MLP_HIDDEN, n_bins + 1, device)?,
        ];
        let cpu_patch = if cpu_kernels && is_plain_cpu(device) {
            let (w, b) = conv_values(&embedding_conv)?;
            Some(Arc::new(PatchEmbed::new(e, e, PATCH_SIZE, &w, &b).map_err(kernel)?))
        } else {
            None
        };
        let cpu_layers = if cpu_kernels && is_plain_cpu(device) {
            Some(Arc::new(layers.iter().map(TransformerEncoderLayer::cpu_kernel).collect::<Result<Vec<_>>>()?))
        } else {
            None
        };
        let positional_encodings = Param::from_tensor(to_tensor(pos, device));
        Ok(Self { embedding_conv, positional_encodings, layers, mlp, cpu_patch, cpu_layers })
    }

    /// The patch grid of an input of `height x width`, or an error when it does not fit the model.
    pub fn check_input(height: usize, width: usize) -> Result<usize> {
        let patches = (height / PATCH_SIZE) * (width / PATCH_SIZE);
        if patches > MAX_PATCHES || patches <= NUM_QUERY_KERNELS {
            return Err(ModelError::Input(format!(
                "a {height}x{width} decoder output gives {patches} patches of {PATCH_SIZE}x{PATCH_SIZE}; UDFNet needs \
                 {} to {MAX_PATCHES} (e.g. RGB 480x640 gives 300)",
                NUM_QUERY_KERNELS + 1
            )));
        }
        Ok(patches)
    }

    /// `dropout_p` is the transformer's dropout (0 in eval mode).
    ///
    /// # Shapes
    /// `[N, 48, H, W]` → max_depth `[N, 1]`, widths `[N, n_bins]`, RAM `[N, 48, H, W]`
    /// With `ram`, the range attention maps are computed too (they need `x.tensor`). `x.values` feed the CPU
    /// patch embedding (the caller reads them once for this and the head); without them, or off the CPU, burn's
    /// patch embedding runs on `x.tensor`.
    pub fn forward(
        &self,
        x: MvitInput<'_>,
        mut trace: Option<&mut MvitTrace>,
        dropout_p: f64,
        ram: bool,
    ) -> Result<MvitOutput> {
        let MvitInput { tensor, values, dims, device } = x;
        let [n, c, h, w] = dims;
        let missing = || ModelError::Input("the mViT needs its input as a tensor here".into());
        let emb = match (self.cpu_patch.as_ref().filter(|_| is_plain_cpu(&device)), values) {
            (Some(pw), Some(values)) => patch_embed_cpu(pw, values, dims, &device)?,
            _ => conv_forward(&self.embedding_conv, tensor.clone().ok_or_else(missing)?), // [N, 48, h/16, w/16]
        };
        let [_, e, ph, pw] = emb.dims();
        let s = ph * pw;
        if let Some(t) = trace.as_deref_mut() {
            t.patch_conv = Some(emb.clone());
        }
        let pos = self.positional_encodings.val().narrow(1, 0, s).unsqueeze_dim::<3>(0); // [1, 48, S]
        let features = emb.reshape([n, e, s]) + pos; // [N, 48, S]
        let mut tokens = features.clone().swap_dims(1, 2); // [N, S, 48]
        if let Some(t) = trace.as_deref_mut() {
            t.tokens_in = Some(tokens.clone());
        }
        match self.cpu_layers.as_ref().filter(|_| is_plain_cpu(&device) && dropout_p == 0.0) {
            Some(layers) => {
                drop(tokens);
                tokens = transformer_cpu(layers, features, trace.as_deref_mut().map(|t| &mut t.layer_out))?;
            }
            None => {
                drop(features);
                for layer in &self.layers {
                    tokens = layer.forward(tokens, dropout_p);
                    if let Some(t) = trace.as_deref_mut() {
                        t.layer_out.push(tokens.clone());
                    }
                }
            }
        }
        let head = tokens.clone().narrow(1, 0, 1).reshape([n, e]); // [N, 48]
        let kernels = tokens.narrow(1, 1, NUM_QUERY_KERNELS); // [N, 48 kernels, 48]
        let mut y = leaky_relu(self.mlp[0].forward(head), MLP_LEAKY_SLOPE);
        y = leaky_relu(self.mlp[1].forward(y), MLP_LEAKY_SLOPE);
        let y = softplus(self.mlp[2].forward(y), 1.0).add_scalar(BIN_EPS); // [N, n_bins + 1]
        let bins = y.dims()[1] - 1;
        let max_depth = y.clone().narrow(1, 0, 1); // [N, 1]
        let raw = y.narrow(1, 1, bins); // [N, n_bins]
        let widths = raw.clone() / raw.sum_dim(1); // [N, n_bins]
        let range_attention_maps = match (ram, tensor) {
            (false, _) => None,
            (true, Some(x)) => {
                Some(kernels.clone().matmul(x.reshape([n, c, h * w])).reshape([n, NUM_QUERY_KERNELS, h, w])) // [N, 48, H, W]
            }
            (true, None) => return Err(missing()),
        };
        Ok(MvitOutput { max_depth, widths, kernels, range_attention_maps })
    }
}

/// The mViT's input `[N, 48, H, W]`: the tensor (burn's patch embedding and the range attention maps need it),
/// its values (the CPU patch embedding reads them), or both.
pub struct MvitInput<'a> {
    /// The input as a tensor.
    pub tensor: Option<Tensor<4>>,
    /// Its values, NCHW.
    pub values: Option<&'a [f32]>,
    /// Its shape.
    pub dims: [usize; 4],
    /// Its device.
    pub device: Device,
}

/// The transformer layers on the CPU kernels: `features` `[N, E, S]` (feature-major per image, as the kernels
/// keep it) → tokens `[N, S, E]`; with `layer_out`, each layer's output too.
fn transformer_cpu(
    layers: &[cpu_transformer::EncoderLayer],
    features: Tensor<3>,
    mut layer_out: Option<&mut Vec<Tensor<3>>>,
) -> Result<Tensor<3>> {
    let [n, e, s] = features.dims();
    let device = features.device();
    let data = features.into_data();
    let ld = cpu_transformer::EncoderLayer::stride(s);
    // Per image, [E][ld]: the rows padded to the GEMM's strip width.
    let mut images: Vec<Vec<f32>> = f32s(&data)?
        .chunks_exact(e * s)
        .map(|image| {
            let mut x = vec![0f32; e * ld];
            for (dst, src) in x.chunks_exact_mut(ld).zip(image.chunks_exact(s)) {
                dst[..s].copy_from_slice(src);
            }
            x
        })
        .collect();
    let as_tokens = |images: &[Vec<f32>]| {
        let mut values = Vec::with_capacity(n * e * s);
        for x in images {
            x.chunks_exact(ld).for_each(|row| values.extend_from_slice(&row[..s]));
        }
        Tensor::<3>::from_data(TensorData::new(values, [n, e, s]), &device).swap_dims(1, 2) // [N, S, E]
    };
    let mut scratch = cpu_transformer::Scratch::default();
    for layer in layers {
        for x in &mut images {
            layer.forward(x, s, &mut scratch).map_err(kernel)?;
        }
        if let Some(out) = layer_out.as_deref_mut() {
            out.push(as_tokens(&images));
        }
    }
    Ok(as_tokens(&images))
}

/// The patch embedding (16x16 conv, stride 16) on the CPU kernel.
///
/// # Shapes
/// `values` `[N, 48, H, W]` (`dims`) → `[N, 48, H/16, W/16]`
fn patch_embed_cpu(conv: &PatchEmbed, values: &[f32], dims: [usize; 4], device: &Device) -> Result<Tensor<4>> {
    let [n, _, h, w] = dims;
    let out = conv.forward(values, n, h, w).map_err(kernel)?;
    Ok(Tensor::from_data(TensorData::new(out, [n, EMBEDDING_DIM, h / PATCH_SIZE, w / PATCH_SIZE]), device))
}
