//! Choosing the compute device at run time (`--device`). The CPU backend (burn's flex) is always built; GPU
//! backends are cargo features of this crate (and of the `uwdepth` binary), off by default:
//!
//! * `wgpu` / `vulkan`: burn's wgpu backend (Vulkan, Metal or DX12 picked at run time / pinned to Vulkan); builds
//!   without network access.
//! * `cuda`: burn's CUDA backend. Its build script downloads LLVM, so it needs internet at build time.
//! * `tch`: burn's libtorch backend (NVIDIA GPUs through CUDA, at PyTorch's speed); needs a libtorch, e.g. the
//!   `torch` Python wheel with `LIBTORCH_USE_PYTORCH=1`.

use burn::tensor::Device;

use crate::error::{ModelError, Result};

/// The names `--device` accepts.
pub const DEVICE_NAMES: &str = "cpu, wgpu, vulkan, cuda[:N], libtorch, libtorch-cuda[:N]";

/// The CPU device (burn's flex backend), whatever GPU features are built in.
pub fn cpu_device() -> Device {
    Device::flex()
}

/// An error for a device whose backend this build lacks.
fn not_built(name: &str, feature: &str) -> ModelError {
    ModelError::Input(format!(
        "device `{name}` needs the `{feature}` backend: rebuild with `cargo build --release -p uwdepth --features {feature}`"
    ))
}

/// The device called `name` (see [`DEVICE_NAMES`]); `cuda:1` picks the second GPU.
pub fn device_from_name(name: &str) -> Result<Device> {
    let (kind, index) = match name.split_once(':') {
        Some((k, i)) => {
            let index =
                i.parse::<usize>().map_err(|_| ModelError::Input(format!("device `{name}`: bad index `{i}`")))?;
            (k, index)
        }
        None => (name, 0),
    };
    let _ = index;
    match kind {
        "cpu" | "flex" => Ok(cpu_device()),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        #[cfg(feature = "vulkan")]
        "vulkan" => Ok(Device::vulkan(burn::tensor::DeviceKind::DefaultDevice)),
        #[cfg(feature = "cuda")]
        "cuda" => Ok(Device::cuda(index)),
        #[cfg(feature = "tch")]
        "libtorch" => Ok(Device::libtorch()),
        #[cfg(feature = "tch")]
        "libtorch-cuda" => Ok(Device::libtorch_cuda(index)),
        "wgpu" => Err(not_built(name, "wgpu")),
        "vulkan" => Err(not_built(name, "vulkan")),
        "cuda" => Err(not_built(name, "cuda")),
        "libtorch" | "libtorch-cuda" => Err(not_built(name, "tch")),
        _ => Err(ModelError::Input(format!("unknown device `{name}`; one of {DEVICE_NAMES}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve_or_explain() {
        assert!(device_from_name("cpu").is_ok());
        assert!(device_from_name("tpu").unwrap_err().to_string().contains("unknown device"));
        assert!(device_from_name("cuda:x").is_err());
        #[cfg(not(feature = "cuda"))]
        assert!(device_from_name("cuda:1").unwrap_err().to_string().contains("--features cuda"));
    }
}
