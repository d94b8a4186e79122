//! # uwdepth-model
//!
//! UDFNet (Ebner et al., ICRA 2024) in burn 0.22, exactly as the authors' PyTorch code builds it
//! (`../shared/docs/reference-spec.md` §1):
//!
//! * [`encoder`]: MobileNetV2 features (torchvision layout), BatchNorm folded into the convolutions at load;
//! * [`decoder`]: the U-Net decoder, prior resized and concatenated at every stage, the padded 1x1 bottleneck;
//! * [`mvit`] + [`transformer`]: the mini-ViT that predicts the depth range and the bin widths and the range
//!   attention maps;
//! * [`udfnet`]: the whole network and the bin-mixture head;
//! * [`state_dict`]: reading the authors' `.pth` checkpoints directly (no Python) or safetensors.
//!
//! The CPU backend is burn's `flex` (SIMD kernels, rayon threads); GPU backends are features ([`device`]).

pub mod cpu_stage;
pub mod decoder;
pub mod device;
pub mod encoder;
pub mod error;
pub mod export;
pub mod init;
pub mod io;
pub mod layers;
pub mod mvit;
pub mod state_dict;
#[cfg(feature = "train")]
pub mod train_ops;
pub mod transformer;
pub mod udfnet;

pub use error::{ModelError, Result};
pub use state_dict::{LoadReport, StateDict};
pub use udfnet::{UdfNet, UdfNetConfig, UdfNetOutput, UdfNetTrace};

/// The compute device type, re-exported so that callers need no direct burn dependency.
pub use burn::tensor::Device;

pub use device::{DEVICE_NAMES, device_from_name};

/// The default compute device: the CPU (burn's flex backend), also when GPU backends are built in
/// ([`device_from_name`] picks another).
pub fn default_device() -> Device {
    device::cpu_device()
}
