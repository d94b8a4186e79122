//! PyTorch's default initialisation for the tensors a state dict lacks: training from scratch (nothing given) or
//! from an ImageNet MobileNetV2 (only the encoder given).
//!
//! The rules follow what `UDFNet(n_bins)` gets in PyTorch (spec §5), chosen by key and shape:
//!
//! * `encoder.original_model.*` (torchvision's `MobileNetV2.__init__`): convolution weights
//!   `kaiming_normal_(mode = "fan_out")`, i.e. N(0, 2 / fan_out); convolution biases 0; BatchNorm weight 1 and
//!   bias 0; the classifier N(0, 0.01²) and bias 0.
//! * elsewhere (`nn.Conv2d` / `nn.Linear` defaults): weights `kaiming_uniform_(a = √5)`, i.e.
//!   U(±1/√fan_in); biases U(±1/√fan_in) of their layer's weight; LayerNorm weight 1, bias 0; the attention's
//!   `in_proj_weight` `xavier_uniform_`, `in_proj_bias` and `out_proj.bias` 0; `positional_encodings`
//!   `torch.rand`, U[0, 1).
//! * BatchNorm running statistics: mean 0, variance 1.

use std::collections::BTreeMap;

use uwdepth_core::rng::SplitMix64;

use crate::state_dict::RawTensor;

/// The key prefix of the MobileNetV2 encoder in UDFNet's state dict.
pub const ENCODER_PREFIX: &str = "encoder.original_model.";
/// Standard deviation of torchvision's MobileNetV2 classifier init.
const CLASSIFIER_STD: f64 = 0.01;

/// Generates missing tensors, remembering each layer's fan-in for its bias. Each tensor draws from its own stream,
/// seeded by the run's seed and the key, so a tensor's values do not depend on which other keys were given.
#[derive(Debug)]
pub struct DefaultInit {
    seed: u64,
    rng: SplitMix64,
    fan_in: BTreeMap<String, usize>,
    /// Keys generated so far.
    pub generated: Vec<String>,
}

impl DefaultInit {
    /// A generator with its own seeded stream.
    pub fn new(seed: u64) -> Self {
        Self { seed, rng: SplitMix64::new(seed), fan_in: BTreeMap::new(), generated: Vec::new() }
    }

    fn uniform(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f32> {
        (0..n).map(|_| (lo + (hi - lo) * self.rng.next_f64()) as f32).collect()
    }

    fn normal(&mut self, n: usize, std: f64) -> Vec<f32> {
        // Box–Muller; 1 - u keeps the logarithm finite.
        (0..n)
            .map(|_| {
                let (u1, u2) = (1.0 - self.rng.next_f64(), self.rng.next_f64());
                (std * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
            })
            .collect()
    }

    /// The tensor `key` of `shape` under PyTorch's default initialisation.
    pub fn generate(&mut self, key: &str, shape: &[usize]) -> RawTensor {
        self.rng = SplitMix64::new(self.seed ^ fnv1a(key));
        let n: usize = shape.iter().product();
        let (prefix, name) = key.rsplit_once('.').unwrap_or(("", key));
        let encoder = key.starts_with(ENCODER_PREFIX);
        let receptive: usize = shape.iter().skip(2).product();
        let data = match (name, shape.len()) {
            ("running_mean", _) => vec![0.0; n],
            ("running_var", _) => vec![1.0; n],
            ("positional_encodings", _) => self.uniform(n, 0.0, 1.0),
            ("in_proj_weight", 2) => {
                let bound = (6.0 / (shape[0] + shape[1]) as f64).sqrt();
                self.uniform(n, -bound, bound)
            }
            ("in_proj_bias", _) => vec![0.0; n],
            ("bias", _) if prefix.ends_with("out_proj") => vec![0.0; n],
            ("weight", r) if r >= 2 => {
                let fan_in = shape[1] * receptive.max(1);
                self.fan_in.insert(prefix.to_string(), fan_in);
                if encoder && r == 4 {
                    self.normal(n, (2.0 / (shape[0] * receptive) as f64).sqrt())
                } else if encoder {
                    self.normal(n, CLASSIFIER_STD)
                } else {
                    let bound = 1.0 / (fan_in as f64).sqrt();
                    self.uniform(n, -bound, bound)
                }
            }
            // 1-D weights are BatchNorm / LayerNorm scales.
            ("weight", _) => vec![1.0; n],
            ("bias", _) => match self.fan_in.get(prefix) {
                Some(&fan_in) if !encoder => {
                    let bound = 1.0 / (fan_in as f64).sqrt();
                    self.uniform(n, -bound, bound)
                }
                _ => vec![0.0; n],
            },
            _ => vec![0.0; n],
        };
        self.generated.push(key.to_string());
        RawTensor { shape: shape.to_vec(), data }
    }
}

/// FNV-1a of a key: a stable per-key stream offset (`std`'s hashers are not stable across versions).
fn fnv1a(key: &str) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0100_0000_01b3;
    key.bytes().fold(OFFSET, |h, b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_follow_pytorch_defaults() {
        let mut init = DefaultInit::new(1);
        let w = init.generate("decoder.conv1x1.weight", &[768, 1280, 1, 1]);
        let bound = 1.0 / 1280f32.sqrt();
        assert!(w.data.iter().all(|v| v.abs() <= bound));
        let b = init.generate("decoder.conv1x1.bias", &[768]);
        assert!(b.data.iter().all(|v| v.abs() <= bound) && b.data.iter().any(|&v| v != 0.0));
        assert!(init.generate("encoder.original_model.features.0.1.weight", &[32]).data.iter().all(|&v| v == 1.0));
        assert!(init.generate("encoder.original_model.features.0.1.bias", &[32]).data.iter().all(|&v| v == 0.0));
        let c = init.generate("encoder.original_model.features.1.conv.1.weight", &[16, 32, 1, 1]);
        let var = c.data.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / c.data.len() as f64;
        assert!((var - 2.0 / 16.0).abs() < 0.02, "variance {var}");
        let pe = init.generate("mViT.patch_transformer_encoder.positional_encodings", &[48, 500]);
        assert!(pe.data.iter().all(|&v| (0.0..1.0).contains(&v)));
        assert_eq!(init.generated.len(), 6);
    }
}
