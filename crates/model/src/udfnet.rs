//! `UDFNet(n_bins)`: encoder → decoder (+prior) → mini-ViT bins → per-pixel bin mixture (spec §1.1, §1.5).

use std::sync::Arc;

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cpu_stage::{CpuHead, f32s, is_plain_cpu};
use crate::decoder::{Decoder, DecoderTrace, PRIOR_CHANNELS};
use crate::encoder::{BatchStats, Encoder, EncoderFeatures};
use crate::error::{ModelError, Result};
use crate::export::{Exporter, Storage, config_path};
use crate::layers::{ConvSpec, bin_head, bin_head_folded, bin_spread, cat_channels, conv2d_from, folds_head};
use crate::mvit::{MiniVit, MvitInput, MvitOutput, MvitTrace};
use crate::state_dict::{LoadReport, StateDict};
use crate::transformer::EMBEDDING_DIM;

/// Bins of the published checkpoints (every script of the reference builds `UDFNet(n_bins=80)`, spec §1.1).
pub const CHECKPOINT_BINS: usize = 80;

/// The configuration saved beside checkpoints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct UdfNetConfig {
    /// Number of depth bins.
    pub n_bins: usize,
}

impl Default for UdfNetConfig {
    /// The published checkpoints' configuration (spec §1.1).
    fn default() -> Self {
        Self { n_bins: CHECKPOINT_BINS }
    }
}

/// The network's outputs.
#[derive(Clone, Debug)]
pub struct UdfNetOutput {
    /// Depth in metres, `[N, 1, H/2, W/2]`.
    pub depth_m: Tensor<4>,
    /// Bin edges in metres, `[N, n_bins + 1]`.
    pub bin_edges_m: Tensor<2>,
    /// The spread of each pixel's bin distribution in metres, `[N, 1, H/2, W/2]`
    /// ([`forward_with_uncertainty`](UdfNet::forward_with_uncertainty) only).
    pub sigma_m: Option<Tensor<4>>,
}

/// Every intermediate the reference fixture records (spec §12.1).
#[derive(Clone, Debug)]
pub struct UdfNetTrace {
    /// Encoder skips `feats[2, 4, 6, 9, 15, 18, 19]`.
    pub encoder: EncoderFeatures,
    /// Decoder intermediates.
    pub decoder: DecoderTrace,
    /// Decoder output, `[N, 46, H/2, W/2]`.
    pub decoder_out: Tensor<4>,
    /// mViT intermediates.
    pub mvit: MvitTrace,
    /// Range r, `[N, 1]`.
    pub max_depth: Tensor<2>,
    /// Normalised widths, `[N, n_bins]`.
    pub widths: Tensor<2>,
    /// Range attention maps, `[N, 48, H/2, W/2]`.
    pub range_attention_maps: Tensor<4>,
    /// Bin centres, `[N, n_bins]`.
    pub bin_centers_m: Tensor<2>,
    /// The outputs.
    pub output: UdfNetOutput,
    /// Wall time of each part of the pass in seconds, in order (encoder, decoder steps, mViT, head). The CPU
    /// backend computes eagerly, so these are the parts' compute times there.
    pub times_s: Vec<(String, f64)>,
}

/// UDFNet in inference form (BatchNorm folded into the convolutions at load).
#[derive(Module, Debug)]
pub struct UdfNet {
    encoder: Encoder,
    decoder: Decoder,
    mvit: MiniVit,
    /// `conv_out.0`: 1x1, 48 → n_bins, followed by a softmax over bins.
    conv_out: Conv2d,
    n_bins: usize,
    /// `conv_out` for the CPU head kernel (inference form on the CPU only, see [`crate::cpu_stage`]).
    #[module(skip)]
    cpu_head: Option<Arc<CpuHead>>,
    /// Whether the decoder's burn weights were freed, the CPU kernels holding their own copies
    /// ([`UdfNet::from_state_dict`]): such a model runs but cannot be exported.
    #[module(skip)]
    released: bool,
}

impl UdfNet {
    /// Builds the network for inference from a state dict in the authors' key layout (spec §1.7), with
    /// BatchNorm folded into the convolutions. `n_bins` is read from `conv_out.0.weight`. Missing keys and wrong
    /// shapes are errors; unused keys are reported.
    ///
    /// On the CPU backend the encoder's and decoder's convolutions and the mViT's patch embedding are kept only in
    /// the CPU kernels' form (transformed 3x3 filters, packed 1x1 and depthwise), which saves 55 MB; such a model
    /// cannot be saved, exported or trained. Load with
    /// [`from_state_dict_for_export`](Self::from_state_dict_for_export) to convert a checkpoint.
    pub fn from_state_dict(sd: StateDict, device: &Device) -> Result<(Self, LoadReport)> {
        let (mut model, report) = Self::build(sd, true, device)?;
        let decoder = model.decoder.release_cpu_copies();
        let encoder = model.encoder.release_cpu_copies();
        let mvit = model.mvit.release_cpu_copies();
        model.released = decoder || encoder || mvit;
        Ok((model, report))
    }

    /// Like [`from_state_dict`](Self::from_state_dict) (BatchNorm folded), keeping every weight in its plain
    /// form as well, so that the model can be saved ([`save_as`](Self::save_as)).
    pub fn from_state_dict_for_export(sd: StateDict, device: &Device) -> Result<(Self, LoadReport)> {
        Self::build(sd, true, device)
    }

    /// Like [`from_state_dict`](Self::from_state_dict) but keeps BatchNorm unfolded, for training
    /// ([`forward_train`](Self::forward_train)).
    pub fn from_state_dict_for_training(sd: StateDict, device: &Device) -> Result<(Self, LoadReport)> {
        Self::build(sd, false, device)
    }

    fn build(mut sd: StateDict, fold: bool, device: &Device) -> Result<(Self, LoadReport)> {
        let n_bins = match sd.shape("conv_out.0.weight") {
            Some(&[bins, c, 1, 1]) if c == EMBEDDING_DIM && bins > 0 => bins,
            Some(s) => {
                return Err(sd.architecture(format!("conv_out.0.weight has shape {s:?}, expected [n_bins, 48, 1, 1]")));
            }
            None => return Err(sd.architecture("no conv_out.0.weight (is this a UDFNet state_dict?)".into())),
        };
        let encoder = Encoder::from_state_dict(&mut sd, fold, device)?;
        let decoder = Decoder::from_state_dict(&mut sd, fold, device)?;
        let mvit = MiniVit::from_state_dict(&mut sd, n_bins, fold, device)?;
        let conv_out = conv2d_from(&mut sd, "conv_out.0", ConvSpec::new(EMBEDDING_DIM, n_bins, 1, 0), device)?;
        let report = sd.finish()?;
        let cpu_head = if fold && is_plain_cpu(device) { Some(Arc::new(CpuHead::new(&conv_out)?)) } else { None };
        Ok((Self { encoder, decoder, mvit, conv_out, n_bins, cpu_head, released: false }, report))
    }

    /// Loads a `.pth` (as `torch.save(model.state_dict())`) or `.safetensors` file for inference. On the CPU
    /// the model cannot be saved afterwards ([`from_state_dict`](Self::from_state_dict)).
    pub fn load(path: &std::path::Path, device: &Device) -> Result<(Self, LoadReport)> {
        Self::from_state_dict(StateDict::load(path)?, device)
    }

    /// Loads a checkpoint in inference form keeping every weight, to save it again
    /// ([`from_state_dict_for_export`](Self::from_state_dict_for_export)).
    pub fn load_for_export(path: &std::path::Path, device: &Device) -> Result<(Self, LoadReport)> {
        Self::from_state_dict_for_export(StateDict::load(path)?, device)
    }

    /// All weights in the authors' state-dict layout (BatchNorm as identity plus bias).
    ///
    /// # Errors
    /// [`ModelError::NotExportable`] for a model loaded for inference on the CPU ([`UdfNet::load`]), whose
    /// convolution weights exist only in the CPU kernels' form.
    pub fn exporter(&self) -> Result<Exporter> {
        if self.released {
            return Err(ModelError::NotExportable(
                "it was loaded for inference on the CPU (UdfNet::load), which keeps the convolution weights only \
                 in the CPU kernels' form; load it with UdfNet::load_for_export to save it"
                    .into(),
            ));
        }
        let mut ex = Exporter::default();
        self.encoder.export(&mut ex);
        self.decoder.export(&mut ex);
        self.mvit.export(&mut ex);
        ex.conv("conv_out.0", &self.conv_out);
        Ok(ex)
    }

    /// Saves a checkpoint: safetensors with the authors' keys (loadable by their PyTorch code with a strict
    /// `load_state_dict`) and the config as JSON beside it ([`config_path`]). Both are written atomically.
    ///
    /// # Errors
    /// As [`exporter`](Self::exporter) (a model from [`UdfNet::load`] on the CPU cannot be saved), and writing.
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        self.save_as(path, Storage::F32)
    }

    /// [`UdfNet::save`] with the float tensors stored as `storage` says (f16 halves the file).
    pub fn save_as(&self, path: &std::path::Path, storage: Storage) -> Result<()> {
        let config = serde_json::to_string_pretty(&self.config())
            .map_err(|e| ModelError::Write { path: path.to_path_buf(), reason: e.to_string() })?;
        let meta = [("format".to_string(), "pt".to_string()), ("uwdepth_config".to_string(), config.clone())];
        self.exporter()?.write(path, meta.into_iter().collect(), storage)?;
        let json = config_path(path);
        uwdepth_core::io::atomic::write_bytes_atomic(&json, config.as_bytes())
            .map_err(|e| ModelError::Write { path: json.clone(), reason: e.to_string() })
    }

    /// A freshly initialised model for training: `encoder` is `None` (everything random, PyTorch's defaults,
    /// [`crate::init`]) or a torchvision `mobilenet_v2` state dict (`.pth`, keys `features.*`, e.g. the ImageNet
    /// weights) for the encoder, with the rest random. Seeded.
    pub fn init_for_training(
        encoder: Option<&std::path::Path>,
        n_bins: usize,
        seed: u64,
        device: &Device,
    ) -> Result<(Self, LoadReport)> {
        let sd = match encoder {
            Some(path) => {
                let sd = StateDict::load(path)?;
                if sd.shape("features.0.0.weight").is_none() {
                    return Err(
                        sd.architecture("not a torchvision mobilenet_v2 state_dict (no features.0.0.weight)".into())
                    );
                }
                sd.with_prefix(crate::init::ENCODER_PREFIX)
            }
            None => StateDict::from_tensors("random initialisation", Default::default()),
        };
        let mut sd = sd.with_default_init(seed);
        sd.ensure("conv_out.0.weight", &[n_bins, EMBEDDING_DIM, 1, 1]);
        Self::from_state_dict_for_training(sd, device)
    }

    /// Loads a checkpoint for training (BatchNorm kept unfolded).
    pub fn load_for_training(path: &std::path::Path, device: &Device) -> Result<(Self, LoadReport)> {
        Self::from_state_dict_for_training(StateDict::load(path)?, device)
    }

    /// The configuration.
    pub fn config(&self) -> UdfNetConfig {
        UdfNetConfig { n_bins: self.n_bins }
    }

    /// Checks input sizes: RGB `[N, 3, H, W]` and prior `[N, 2, ceil(H/2), ceil(W/2)]` with a patch count the
    /// mini-ViT accepts.
    pub fn check_inputs(rgb: [usize; 4], prior: [usize; 4]) -> Result<()> {
        let [n, c, h, w] = rgb;
        let (h2, w2) = (h.div_ceil(2), w.div_ceil(2));
        if c != 3 {
            return Err(ModelError::Input(format!("RGB has {c} channels, expected 3")));
        }
        if prior != [n, PRIOR_CHANNELS, h2, w2] {
            return Err(ModelError::Input(format!("prior has shape {prior:?}, expected [{n}, 2, {h2}, {w2}]")));
        }
        MiniVit::check_input(h2, w2).map(|_| ())
    }

    /// # Shapes
    /// rgb `[N, 3, H, W]` in [0, 1], prior `[N, 2, H/2, W/2]` (S1 metres, S2) → depth `[N, 1, H/2, W/2]`
    pub fn forward(&self, rgb: Tensor<4>, prior: Tensor<4>) -> Result<UdfNetOutput> {
        Self::check_inputs(rgb.dims(), prior.dims())?;
        self.run(rgb, prior, None, None, 0.0, false)
    }

    /// [`forward`](Self::forward) with the per-pixel uncertainty `sigma_m`: the standard deviation of the depth
    /// under the pixel's probability over the bins (the range-attention softmax), `σ = sqrt(Σ_i p_i (c_i − d)²)`,
    /// as bin-based methods (AdaBins, IEBins) read it. The depth is the same as `forward`'s.
    ///
    /// # Shapes
    /// rgb `[N, 3, H, W]`, prior `[N, 2, H/2, W/2]` → depth and σ `[N, 1, H/2, W/2]`
    pub fn forward_with_uncertainty(&self, rgb: Tensor<4>, prior: Tensor<4>) -> Result<UdfNetOutput> {
        Self::check_inputs(rgb.dims(), prior.dims())?;
        self.run(rgb, prior, None, None, 0.0, true)
    }

    /// Train-mode forward pass: BatchNorm normalises with the batch statistics, which are returned for
    /// [`update_running_stats`](Self::update_running_stats). Needs a model built with
    /// [`from_state_dict_for_training`](Self::from_state_dict_for_training). `dropout_p` is the transformer's
    /// dropout ([`TRAIN_DROPOUT`](crate::transformer::TRAIN_DROPOUT) = 0.1 in the reference's training; the
    /// one-step fixture uses 0).
    pub fn forward_train(
        &self,
        rgb: Tensor<4>,
        prior: Tensor<4>,
        dropout_p: f64,
    ) -> Result<(UdfNetOutput, Vec<BatchStats>)> {
        Self::check_inputs(rgb.dims(), prior.dims())?;
        if !(0.0..1.0).contains(&dropout_p) {
            return Err(ModelError::Input(format!("dropout probability {dropout_p} is not in [0, 1)")));
        }
        let folded = || ModelError::Input("train mode needs a model loaded for training (BatchNorm is folded)".into());
        // A model loaded for inference on the CPU has no burn weights left for the train-mode pass to run on.
        if self.released {
            return Err(folded());
        }
        let mut stats = Vec::new();
        let output = self.run(rgb, prior, None, Some(&mut stats), dropout_p, false)?;
        if stats.is_empty() {
            return Err(folded());
        }
        Ok((output, stats))
    }

    /// Updates the BatchNorm running statistics from a train-mode pass (PyTorch momentum, default 0.1).
    pub fn update_running_stats(&mut self, stats: &[BatchStats], momentum: f64) {
        self.encoder.update_running_stats(stats, momentum);
    }

    /// [`forward`](Self::forward) with the wall time of each part (every encoder block, the decoder's steps, the
    /// mViT, the head) in seconds, in order, and nothing else kept: the same computation as `forward`.
    pub fn forward_timed(&self, rgb: Tensor<4>, prior: Tensor<4>) -> Result<(UdfNetOutput, Vec<(String, f64)>)> {
        Self::check_inputs(rgb.dims(), prior.dims())?;
        let mut parts = TraceParts::default();
        let output = self.run(rgb, prior, Some(&mut parts), None, 0.0, false)?;
        Ok((output, parts.times_s))
    }

    /// [`forward`](Self::forward) keeping every intermediate. Keeping them makes the parts slower than in
    /// `forward` (each next part's input is shared, so it is copied when read, and the range attention maps are
    /// built): [`forward_timed`](Self::forward_timed) times the plain pass.
    pub fn forward_traced(&self, rgb: Tensor<4>, prior: Tensor<4>) -> Result<UdfNetTrace> {
        Self::check_inputs(rgb.dims(), prior.dims())?;
        let mut parts = TraceParts { tensors: true, ..TraceParts::default() };
        let output = self.run(rgb, prior, Some(&mut parts), None, 0.0, false)?;
        let missing = || ModelError::Input("tracing recorded no intermediates".into());
        let (bins, bin_centers_m) = parts.bins.ok_or_else(missing)?;
        Ok(UdfNetTrace {
            encoder: parts.encoder.ok_or_else(missing)?,
            decoder: parts.decoder,
            decoder_out: parts.decoder_out.ok_or_else(missing)?,
            mvit: parts.mvit,
            max_depth: bins.max_depth,
            widths: bins.widths,
            range_attention_maps: bins.range_attention_maps.ok_or_else(missing)?,
            bin_centers_m,
            output,
            times_s: parts.times_s,
        })
    }

    /// The forward pass. With `trace`, every intermediate is cloned into it; without, no tensor outlives its use.
    fn run(
        &self,
        rgb: Tensor<4>,
        prior: Tensor<4>,
        mut trace: Option<&mut TraceParts>,
        stats: Option<&mut Vec<BatchStats>>,
        dropout_p: f64,
        spread: bool,
    ) -> Result<UdfNetOutput> {
        let encoder = self.encoder.forward(rgb, stats, trace.as_deref_mut().map(|t| &mut t.times_s))?;
        let tensors = trace.as_ref().is_some_and(|t| t.tensors);
        let dec_trace = trace.as_deref_mut().map(|t| {
            if tensors {
                t.encoder = Some(encoder.clone());
            }
            t.decoder.keep_tensors = tensors;
            &mut t.decoder
        });
        let decoder_out = self.decoder.forward(encoder, prior.clone(), dec_trace)?; // [N, 46, h, w]
        if let Some(t) = trace.as_deref_mut() {
            if tensors {
                t.decoder_out = Some(decoder_out.clone());
            }
            t.times_s.append(&mut t.decoder.times_s);
        }
        let mut clock = std::time::Instant::now();
        let device = prior.device();
        let cpu_head = self.cpu_head.as_ref().filter(|_| is_plain_cpu(&device));
        // Training on the CPU folds the range attention maps into conv_out, as CpuHead does.
        let fold = cpu_head.is_none() && !tensors && !spread && self.conv_out.bias.is_some() && folds_head(&device);
        // The range attention maps are only materialised for burn's head and for the trace.
        let ram = (cpu_head.is_none() && !fold) || tensors;
        let [n, c_dec, h, w] = decoder_out.dims();
        let x_dims = [n, c_dec + prior.dims()[1], h, w]; // [N, 48, h, w]
        // The CPU kernels read x's values once, for the patch embedding and the head, concatenated straight
        // from the parts; only the range attention maps, the folded training head and burn's patch embedding
        // need x as a tensor.
        let x = (ram || fold).then(|| cat_channels(vec![decoder_out.clone(), prior.clone()]));
        let x_folded = x.clone().filter(|_| fold);
        let x_data = cpu_head.map(|_| concatenated_values(decoder_out, prior)).transpose()?;
        let x_values = x_data.as_deref();
        let mvit_trace = trace.as_deref_mut().filter(|_| tensors).map(|t| &mut t.mvit);
        let bins = self.mvit.forward(
            MvitInput { tensor: x, values: x_values, dims: x_dims, device },
            mvit_trace,
            dropout_p,
            ram,
        )?;
        if let Some(t) = trace.as_deref_mut() {
            let part = if ram { "mViT (with the range attention maps)" } else { "mViT" };
            t.times_s.push((part.into(), clock.elapsed().as_secs_f64()));
        }
        clock = std::time::Instant::now();
        let [n, _] = bins.widths.dims();
        let device = bins.widths.device();
        let zeros = Tensor::<2>::zeros([n, 1], &device);
        let edges_normed = Tensor::cat(vec![zeros, bins.widths.clone().cumsum(1)], 1); // [N, n_bins + 1]
        let edges = edges_normed * bins.max_depth.clone(); // [N, n_bins + 1]
        let nb = self.n_bins;
        let centers = (edges.clone().narrow(1, 0, nb) + edges.clone().narrow(1, 1, nb)).mul_scalar(0.5); // [N, n_bins]
        if let Some(t) = trace.as_deref_mut().filter(|_| tensors) {
            t.bins = Some((bins.clone(), centers.clone()));
        }
        let (depth, sigma_m) = match (cpu_head.zip(x_values), bins.range_attention_maps, x_folded) {
            (Some((head, x)), _, _) => head.forward(x, x_dims, bins.kernels, centers, spread)?,
            (None, Some(ram), _) => {
                let depth = bin_head(&self.conv_out, ram.clone(), centers.clone()); // [N, 1, h, w]
                let sigma = spread.then(|| bin_spread(&self.conv_out, ram, centers, depth.clone()));
                (depth, sigma)
            }
            (None, None, Some(x)) => match bin_head_folded(&self.conv_out, bins.kernels, x, centers) {
                Some(depth) => (depth, None),
                None => return Err(ModelError::Input("the folded head does not run on this device".into())),
            },
            (None, None, None) => return Err(ModelError::Input("the range attention maps were not computed".into())),
        };
        if let Some(values) = x_data {
            uwdepth_kernels::buffers::recycle(values);
        }
        if let Some(t) = trace {
            t.times_s.push(("bins and head (conv_out, softmax, mixture)".into(), clock.elapsed().as_secs_f64()));
        }
        Ok(UdfNetOutput { depth_m: depth, bin_edges_m: edges, sigma_m })
    }
}

/// `cat([a, b], 1)`'s values, read in place from the two tensors' data.
///
/// # Shapes
/// `[N, Ca, H, W]`, `[N, Cb, H, W]` → `[N, Ca + Cb, H, W]` values
fn concatenated_values(a: Tensor<4>, b: Tensor<4>) -> Result<Vec<f32>> {
    let ([n, ca, h, w], cb) = (a.dims(), b.dims()[1]);
    let (a, b) = (a.into_data(), b.into_data());
    let (a_values, b_values) = (f32s(&a)?, f32s(&b)?);
    let (a_image, b_image) = (ca * h * w, cb * h * w);
    let mut out = Vec::with_capacity(n * (a_image + b_image));
    // Each image's values appended by every thread (an indexed parallel iterator writes in place).
    for (a, b) in a_values.chunks_exact(a_image.max(1)).zip(b_values.chunks_exact(b_image.max(1))).take(n) {
        out.par_extend(a.par_iter().copied().chain(b.par_iter().copied()));
    }
    recycle_data(a);
    Ok(out)
}

/// Gives the values of a tensor nobody reads any more to the kernels' next outputs
/// ([`uwdepth_kernels::buffers::recycle`]). They are moved, not copied, when the tensor was made from a vector
/// and not shared (as the CPU kernels' outputs are).
pub(crate) fn recycle_data(data: TensorData) {
    if let Ok(values) = data.try_into_vec::<f32>() {
        uwdepth_kernels::buffers::recycle(values);
    }
}

/// What `UdfNet::run` records while tracing: the times, and the intermediates with `tensors`.
#[derive(Default)]
struct TraceParts {
    tensors: bool,
    encoder: Option<EncoderFeatures>,
    decoder: DecoderTrace,
    decoder_out: Option<Tensor<4>>,
    mvit: MvitTrace,
    bins: Option<(MvitOutput, Tensor<2>)>,
    times_s: Vec<(String, f64)>,
}
