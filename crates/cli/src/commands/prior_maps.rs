//! `uwdepth prior-maps`: S1/S2 maps and heatmaps for every frame of a dataset.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use uwdepth_core::io::depth::{DepthFormat, write_depth};
use uwdepth_core::io::npy::write_npy_f32;
use uwdepth_core::io::prior_csv::write_sparse_priors;
use uwdepth_core::io::rgb::write_rgb_png;
use uwdepth_core::{Grid, SparsePoint};
use uwdepth_data::{LoadOptions, SampleFiles, load_priors};
use uwdepth_dense_priors::{DEFAULT_MAX_PRIORS, PriorMapConfig, PriorMaps, prior_maps};
use uwdepth_viz::{Colormap, Normalisation, heatmap};

use crate::input::DatasetArgs;
use crate::progress;

/// Arguments of `uwdepth prior-maps`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Output folder (created if needed).
    #[arg(long, default_value = "out/prior-maps")]
    out: PathBuf,
    /// At most this many priors per frame (seeded random subset; fewer are kept in file order).
    #[arg(long, default_value_t = DEFAULT_MAX_PRIORS, value_parser = crate::counts::parse_count)]
    max_priors: usize,
    /// Seed of the prior subsets.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Prior grid rows (the network's output height).
    #[arg(long, default_value_t = PriorMapConfig::default().height, value_parser = crate::counts::parse_grid_side)]
    height: usize,
    /// Prior grid columns.
    #[arg(long, default_value_t = PriorMapConfig::default().width, value_parser = crate::counts::parse_grid_side)]
    width: usize,
    /// σ of the S2 proximity Gaussian, in grid pixels.
    #[arg(long, allow_negative_numbers = true, default_value_t = PriorMapConfig::default().sigma_px)]
    sigma_px: f32,
    /// File format of S1 (S2 is written as float32 TIFF, or `.npy` with `--format npy`).
    #[arg(long, value_enum, default_value_t = FormatArg::Tif)]
    format: FormatArg,
    /// Colour range of the S1 heatmap in metres, `NEAR:FAR` (same colours in every frame). Default: per-image
    /// min-max, as the reference.
    #[arg(long, value_name = "NEAR:FAR", value_parser = parse_range)]
    range: Option<(f32, f32)>,
}

/// `--format` values.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormatArg {
    /// float32 TIFF, metres.
    Tif,
    /// 16-bit PNG, millimetres.
    Png16,
    /// NumPy float32, metres.
    Npy,
}

impl From<FormatArg> for DepthFormat {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::Tif => Self::Tiff,
            FormatArg::Png16 => Self::Png16,
            FormatArg::Npy => Self::Npy,
        }
    }
}

fn parse_range(s: &str) -> Result<(f32, f32), String> {
    let (a, b) = s.split_once(':').ok_or("expected NEAR:FAR, e.g. 0.5:10")?;
    let near: f32 = a.trim().parse().map_err(|_| format!("bad NEAR {a:?}"))?;
    let far: f32 = b.trim().parse().map_err(|_| format!("bad FAR {b:?}"))?;
    if !(near.is_finite() && far.is_finite() && far > near) {
        return Err(format!("need finite NEAR < FAR, got {near}:{far}"));
    }
    Ok((near, far))
}

/// What one frame produced.
struct FrameReport {
    used: usize,
    available: usize,
    dropped: usize,
    null: bool,
    s1_range_m: (f32, f32),
    millis: f64,
}

pub fn run(args: &Args) -> Result<()> {
    let index = args.dataset.load()?;
    index.check_unique_stems()?;
    let config = PriorMapConfig { height: args.height, width: args.width, sigma_px: args.sigma_px };
    if !config.sigma_px.is_finite() || config.sigma_px <= 0.0 {
        bail!("--sigma-px {} must be a positive number", config.sigma_px);
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let bar = progress::bar(index.samples.len(), "prior maps");
    let mut failed = Vec::new();
    let mut done = 0usize;
    for (i, files) in index.samples.iter().enumerate() {
        let stem = files.stem();
        match process_frame(files, i, args, &config) {
            Ok(r) => {
                done += 1;
                if r.null {
                    progress::warn(&bar, &format!("{stem}: no usable prior; wrote the all-zero null prior"));
                }
                let line = format!(
                    "{stem}: {} of {} priors ({} dropped), S1 {:.3}-{:.3} m, {:.2} ms",
                    r.used, r.available, r.dropped, r.s1_range_m.0, r.s1_range_m.1, r.millis
                );
                progress::info(&bar, &line);
            }
            Err(e) => {
                progress::warn_skipped(&bar, &stem, e.as_ref());
                failed.push(stem);
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!("{done} frame(s) written to {}, {} skipped", args.out.display(), failed.len());
    if done == 0 {
        bail!("no frame could be processed");
    }
    Ok(())
}

fn process_frame(files: &SampleFiles, index: usize, args: &Args, config: &PriorMapConfig) -> Result<FrameReport> {
    let options =
        LoadOptions { prior: *config, max_priors: args.max_priors, seed: args.seed, ..LoadOptions::default() };
    let priors = load_priors(files, index, &options)?;
    let start = Instant::now();
    let maps = prior_maps(&priors.points, config)?;
    let millis = start.elapsed().as_secs_f64() * 1e3;
    write_outputs(&args.out, &files.stem(), &maps, &priors.points, args)?;
    Ok(FrameReport {
        used: priors.points.len(),
        available: priors.available,
        dropped: priors.dropped,
        null: maps.is_null(),
        s1_range_m: maps.s1_depth_m.value_range(),
        millis,
    })
}

fn write_outputs(out: &Path, stem: &str, maps: &PriorMaps, selected: &[SparsePoint], args: &Args) -> Result<()> {
    let format = DepthFormat::from(args.format);
    write_depth(&out.join(format!("{stem}_s1.{}", format.extension())), &maps.s1_depth_m, format)?;
    write_s2(out, stem, &maps.s2_proximity, format)?;
    let s1_norm = match args.range {
        Some((near_m, far_m)) => Normalisation::Fixed { near_m, far_m },
        None => Normalisation::MinMax,
    };
    write_rgb_png(&out.join(format!("{stem}_s1.png")), &heatmap(&maps.s1_depth_m, Colormap::InfernoR, s1_norm)?)?;
    let s2_norm = Normalisation::Fixed { near_m: 0.0, far_m: 1.0 };
    write_rgb_png(&out.join(format!("{stem}_s2.png")), &heatmap(&maps.s2_proximity, Colormap::Inferno, s2_norm)?)?;
    write_sparse_priors(&out.join(format!("{stem}_priors_used.csv")), selected)?;
    Ok(())
}

/// S2 is a proximity in [0, 1], not a depth: float32 TIFF, or `.npy` when the depth format is `.npy`.
fn write_s2(out: &Path, stem: &str, s2: &Grid<f32>, format: DepthFormat) -> Result<()> {
    if format == DepthFormat::Npy {
        write_npy_f32(&out.join(format!("{stem}_s2.npy")), s2.height(), s2.width(), s2.as_slice())?;
    } else {
        // write_depth keeps values > 0 and writes 0 elsewhere, which is exactly S2 (0 only after underflow).
        write_depth(&out.join(format!("{stem}_s2.tif")), s2, DepthFormat::Tiff)?;
    }
    Ok(())
}
