//! Where the network runs (`--threads`, `--device`) and loading it, shared by the subcommands that run UDFNet.

use std::path::Path;

use anyhow::{Context, Result};
use clap::Args;
use uwdepth_model::{Device, LoadReport, UdfNet, device_from_name};

/// `--threads` may ask for at most this many threads per core: more only slows the work down (one image took
/// 154 s at 1000 threads on two cores) or never finishes.
const MAX_THREADS_PER_CORE: usize = 4;

/// Parses `--threads`: a whole number from 1 to [`MAX_THREADS_PER_CORE`] times this machine's cores.
pub fn parse_threads(value: &str) -> std::result::Result<usize, String> {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    let max = MAX_THREADS_PER_CORE * cores;
    crate::counts::whole_number_in(value, 1..=max).ok_or_else(|| {
        format!("expected a whole number of threads from 1 to {max} ({MAX_THREADS_PER_CORE} per core, {cores} cores)")
    })
}

/// Sizes the global CPU thread pool to `threads` (all cores when `None`).
pub fn set_threads(threads: Option<usize>) -> Result<()> {
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("setting --threads")?;
    }
    Ok(())
}

/// `--threads` and `--device`.
#[derive(Args, Debug, Clone)]
pub struct ComputeArgs {
    /// CPU threads (default: all cores; at most 4 per core).
    #[arg(long, value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Compute device: cpu, or a GPU backend built in with cargo features (wgpu, vulkan, cuda[:N], libtorch,
    /// libtorch-cuda[:N]).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

impl ComputeArgs {
    /// Sizes the CPU thread pool and returns the device.
    pub fn device(&self) -> Result<Device> {
        set_threads(self.threads)?;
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
