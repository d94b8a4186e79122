//! Where the network runs (`--threads`, `--device`) and loading it, shared by the subcommands that run UDFNet.

use std::path::Path;

use anyhow::{Context, Result};
use clap::Args;
use uwdepth_model::{Device, LoadReport, UdfNet, device_from_name};

/// `--threads` and `--device`.
#[derive(Args, Debug, Clone)]
pub struct ComputeArgs {
    /// CPU threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Compute device: cpu, or a GPU backend built in with cargo features (wgpu, vulkan, cuda[:N], libtorch,
    /// libtorch-cuda[:N]).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

impl ComputeArgs {
    /// Sizes the CPU thread pool and returns the device.
    pub fn device(&self) -> Result<Device> {
        if let Some(n) = self.threads {
            rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build_global().context("setting --threads")?;
        }
        Ok(device_from_name(&self.device)?)
    }
}

/// Loads UDFNet weights: folded for inference, or unfolded (`training`) for train mode. Keys that UDFNet does
/// not know are reported as a warning.
pub fn load_model(path: &Path, device: &Device, training: bool) -> Result<UdfNet> {
    let loaded: uwdepth_model::Result<(UdfNet, LoadReport)> =
        if training { UdfNet::load_for_training(path, device) } else { UdfNet::load(path, device) };
    let (model, report) = loaded.with_context(|| format!("loading {}", path.display()))?;
    if !report.unexpected.is_empty() {
        eprintln!(
            "warning: {} unexpected key(s) in {} ignored: {}",
            report.unexpected.len(),
            path.display(),
            report.unexpected.join(", ")
        );
    }
    Ok(model)
}
