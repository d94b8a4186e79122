//! `uwdepth convert`: a UDFNet checkpoint to safetensors with the authors' key names, plus its config JSON (f32, or
//! f16 weights with `--f16`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use uwdepth_model::export::Storage;
use uwdepth_model::{UdfNet, default_device};

/// Arguments of `uwdepth convert`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input weights (.pth as `torch.save(state_dict)`, or .safetensors).
    #[arg(long, value_name = "FILE")]
    weights: PathBuf,
    /// Output .safetensors file (the config is written beside it as .json).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Store the weight tensors as f16 (half the file; biases and normalisation parameters stay f32). Loads as
    /// f32 in uwdepth and in PyTorch.
    #[arg(long)]
    f16: bool,
}

pub fn run(args: &Args) -> Result<()> {
    let (model, report) = UdfNet::load_for_export(&args.weights, &default_device())?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    model.save_as(&args.out, if args.f16 { Storage::F16 } else { Storage::F32 })?;
    println!(
        "{} tensors read ({} expected-unused ignored, {} unexpected), n_bins {}; wrote {} and {}",
        report.used,
        report.ignored.len(),
        report.unexpected.len(),
        model.config().n_bins,
        args.out.display(),
        uwdepth_model::export::config_path(&args.out).display()
    );
    Ok(())
}
