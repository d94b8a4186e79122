//! Writing UDFNet as a safetensors state dict with the authors' key names and shapes, so that their PyTorch code
//! loads it with a strict `load_state_dict` (spec §1.7), and our own checkpoints with their config JSON beside.
//!
//! BatchNorm is folded into the convolutions at load, so it is written back as an exact identity-plus-bias:
//! `weight = 1`, `bias = b'`, `running_mean = 0`, `running_var = 1 - eps` (so `√(var + eps) = 1`). The unused
//! MobileNetV2 classifier is written as zeros and every `num_batches_tracked` as 0, because a strict load needs
//! those keys too.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::nn::conv::Conv2d;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::Tensor;

use crate::error::{ModelError, Result};
use crate::layers::BN_EPS;
use crate::state_dict::RawTensor;

/// Classes of the unused torchvision classifier (`classifier.1`: Linear(1280, 1000)).
const CLASSIFIER_CLASSES: usize = 1000;

/// Collects named tensors in PyTorch layout.
#[derive(Default)]
pub struct Exporter {
    floats: BTreeMap<String, RawTensor>,
    counters: Vec<String>,
}

/// A tensor's values.
fn values<const D: usize>(t: Tensor<D>) -> RawTensor {
    let shape = t.dims().to_vec();
    let data = t.into_data().try_into_vec::<f32>().unwrap_or_default();
    RawTensor { shape, data }
}

impl Exporter {
    /// Adds a float tensor.
    pub fn put(&mut self, key: String, t: RawTensor) {
        self.floats.insert(key, t);
    }

    /// `prefix.weight` / `prefix.bias` of a convolution with bias.
    pub fn conv(&mut self, prefix: &str, conv: &Conv2d) {
        self.put(format!("{prefix}.weight"), values(conv.weight.val()));
        if let Some(b) = &conv.bias {
            self.put(format!("{prefix}.bias"), values(b.val()));
        }
    }

    /// A folded conv+BN as the bias-free conv `conv_prefix.weight` and an identity BatchNorm carrying the bias.
    pub fn conv_bn(&mut self, conv_prefix: &str, bn_prefix: &str, conv: &Conv2d) {
        let weight = values(conv.weight.val());
        let c = weight.shape[0];
        let bias =
            conv.bias.as_ref().map_or_else(|| RawTensor { shape: vec![c], data: vec![0.0; c] }, |b| values(b.val()));
        self.put(format!("{conv_prefix}.weight"), weight);
        let vec = |v: f32| RawTensor { shape: vec![c], data: vec![v; c] };
        self.put(format!("{bn_prefix}.weight"), vec(1.0));
        self.put(format!("{bn_prefix}.bias"), bias);
        self.put(format!("{bn_prefix}.running_mean"), vec(0.0));
        self.put(format!("{bn_prefix}.running_var"), vec((1.0 - BN_EPS) as f32));
        self.counters.push(format!("{bn_prefix}.num_batches_tracked"));
    }

    /// An unfolded BatchNorm2d's parameters and running statistics.
    pub fn batch_norm(&mut self, prefix: &str, bn: &crate::layers::BatchNorm2d) {
        self.put(format!("{prefix}.weight"), values(bn.weight.val()));
        self.put(format!("{prefix}.bias"), values(bn.bias.val()));
        self.put(format!("{prefix}.running_mean"), values(bn.running_mean.val()));
        self.put(format!("{prefix}.running_var"), values(bn.running_var.val()));
        self.counters.push(format!("{prefix}.num_batches_tracked"));
    }

    /// A Linear as PyTorch `prefix.weight` (`[out, in]`) and `prefix.bias`.
    pub fn linear(&mut self, prefix: &str, linear: &Linear) {
        self.linear_as(&format!("{prefix}.weight"), &format!("{prefix}.bias"), linear);
    }

    /// A Linear as PyTorch `[out, in]` weight and bias under the given keys.
    pub fn linear_as(&mut self, weight_key: &str, bias_key: &str, linear: &Linear) {
        let w = values(linear.weight.val()); // [in, out]
        let (d_in, d_out) = (w.shape[0], w.shape[1]);
        let mut t = vec![0f32; d_in * d_out];
        for i in 0..d_in {
            for o in 0..d_out {
                t[o * d_in + i] = w.data[i * d_out + o];
            }
        }
        self.put(weight_key.to_string(), RawTensor { shape: vec![d_out, d_in], data: t });
        if let Some(b) = &linear.bias {
            self.put(bias_key.to_string(), values(b.val()));
        }
    }

    /// A LayerNorm's weight and bias.
    pub fn layer_norm(&mut self, prefix: &str, ln: &LayerNorm) {
        self.put(format!("{prefix}.weight"), values(ln.gamma.val()));
        if let Some(b) = &ln.beta {
            self.put(format!("{prefix}.bias"), values(b.val()));
        }
    }

    /// A raw parameter tensor.
    pub fn tensor<const D: usize>(&mut self, key: &str, t: Tensor<D>) {
        self.put(key.to_string(), values(t));
    }

    /// The float tensors collected so far (PyTorch layout), for tests and conversions.
    pub fn floats(&self) -> &BTreeMap<String, RawTensor> {
        &self.floats
    }

    /// Writes everything, plus the classifier zeros, as safetensors (atomically), the float tensors stored as
    /// `storage` says.
    pub fn write(mut self, path: &Path, metadata: BTreeMap<String, String>, storage: Storage) -> Result<()> {
        let err = |reason: String| ModelError::Write { path: path.to_path_buf(), reason };
        let classifier = "encoder.original_model.classifier.1";
        let last = crate::encoder::LAST_CHANNELS;
        self.put(
            format!("{classifier}.weight"),
            RawTensor { shape: vec![CLASSIFIER_CLASSES, last], data: vec![0.0; CLASSIFIER_CLASSES * last] },
        );
        self.put(
            format!("{classifier}.bias"),
            RawTensor { shape: vec![CLASSIFIER_CLASSES], data: vec![0.0; CLASSIFIER_CLASSES] },
        );
        let float_bytes: Vec<(String, Vec<usize>, safetensors::Dtype, Vec<u8>)> = self
            .floats
            .into_iter()
            .map(|(k, t)| {
                let (dtype, bytes) = storage.encode(&t);
                (k, t.shape, dtype, bytes)
            })
            .collect();
        let zero_i64 = 0i64.to_le_bytes();
        let mut views = Vec::new();
        for (k, shape, dtype, bytes) in &float_bytes {
            let view = safetensors::tensor::TensorView::new(*dtype, shape.clone(), bytes)
                .map_err(|e| err(format!("{k}: {e}")))?;
            views.push((k.clone(), view));
        }
        for k in &self.counters {
            let view = safetensors::tensor::TensorView::new(safetensors::Dtype::I64, vec![], &zero_i64)
                .map_err(|e| err(format!("{k}: {e}")))?;
            views.push((k.clone(), view));
        }
        let bytes =
            safetensors::tensor::serialize(views, Some(sorted_hash_map(&metadata))).map_err(|e| err(e.to_string()))?;
        uwdepth_core::io::atomic::write_bytes_atomic(path, &bytes).map_err(|e| err(e.to_string()))
    }
}

/// How a checkpoint stores its float tensors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Storage {
    /// Every float tensor as f32 (what PyTorch writes).
    #[default]
    F32,
    /// Weight tensors (2-D and more) as IEEE half precision, half the file; vectors (biases, BatchNorm and
    /// LayerNorm parameters) and any tensor with a value outside f16's finite range stay f32. uwdepth and
    /// PyTorch's `load_state_dict` read it back as f32.
    F16,
}

impl Storage {
    /// The dtype and little-endian bytes of `t`.
    fn encode(self, t: &RawTensor) -> (safetensors::Dtype, Vec<u8>) {
        let fits_f16 = || t.data.iter().all(|&v| half::f16::from_f32(v).is_finite());
        if self == Self::F16 && t.shape.len() >= 2 && fits_f16() {
            (safetensors::Dtype::F16, t.data.iter().flat_map(|&v| half::f16::from_f32(v).to_le_bytes()).collect())
        } else {
            (safetensors::Dtype::F32, t.data.iter().flat_map(|v| v.to_le_bytes()).collect())
        }
    }
}

/// Attempts at a metadata map that iterates in key order (see [`sorted_hash_map`]).
const SORTED_MAP_ATTEMPTS: usize = 10_000;

/// `safetensors::serialize` takes the metadata as a `HashMap`, whose iteration order (and so the file's header)
/// changes from process to process. Every new map gets new random hash keys, so for the few metadata entries
/// of a checkpoint a map that happens to iterate in sorted order is found within a few attempts: the same
/// weights then give the same file, byte for byte. (A valid file is written even if no attempt succeeds.)
fn sorted_hash_map(entries: &BTreeMap<String, String>) -> std::collections::HashMap<String, String> {
    let build = || entries.iter().map(|(k, v)| (k.clone(), v.clone())).collect::<std::collections::HashMap<_, _>>();
    let mut map = build();
    for _ in 0..SORTED_MAP_ATTEMPTS {
        if map.keys().zip(entries.keys()).all(|(a, b)| a == b) {
            break;
        }
        map = build();
    }
    map
}

/// The config JSON path of a checkpoint: `<checkpoint>.json` with the extension replaced (`model.safetensors` →
/// `model.json`).
pub fn config_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("json")
}
