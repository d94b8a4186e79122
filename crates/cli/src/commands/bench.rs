//! `uwdepth bench`: in-process timing of components (median of repeated runs after a warm-up).

mod conv3x3;

use std::time::Instant;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;
use uwdepth_core::SparsePoint;
use uwdepth_core::rng::SplitMix64;
use uwdepth_data::index::read_index_csv;
use uwdepth_data::{LoadOptions, load_sample};
use uwdepth_dense_priors::nearest::nearest_sites_brute_force;
use uwdepth_dense_priors::{PriorMapConfig, prior_maps};
use uwdepth_model::Device;
use uwdepth_model::io::batch_inputs;
use uwdepth_model::transformer::TRAIN_DROPOUT;
use uwdepth_train::batch::training_batch;
use uwdepth_train::optim::{LEARNING_RATE, reference_adamw};
use uwdepth_train::step::{StepOptions, StepTimes, train_step};

use crate::compute::{ComputeArgs, load_model};

/// Arguments of `uwdepth bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand, Debug)]
enum What {
    /// S1/S2 prior maps for 200 and 2000 random priors at 240x320 and 480x640 (single thread), beside the
    /// reference's K x H x W nearest-neighbour scan.
    PriorMaps {
        /// Timed runs per case (after min(iters, 5) warm-up runs).
        #[arg(long, default_value_t = 100, value_parser = crate::counts::parse_count)]
        iters: usize,
        /// Seed of the random prior locations.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Skip the (slow) K x H x W baseline.
        #[arg(long)]
        no_baseline: bool,
    },
    /// UDFNet forward latency (eval, no grad) at 480x640 on an example frame.
    Model {
        /// UDFNet weights (.pth or .safetensors);
        /// default: the default model (`$UWDEPTH_MODEL`, then the places `docs/cli.md` lists).
        #[arg(long, value_name = "FILE")]
        weights: Option<PathBuf>,
        #[command(flatten)]
        compute: ComputeArgs,
        /// Timed forward passes (after 2 warm-up passes).
        #[arg(long, default_value_t = 10, value_parser = crate::counts::parse_count)]
        iters: usize,
        /// Images per forward pass.
        #[arg(long, default_value_t = 1, value_parser = crate::counts::parse_count)]
        batch_size: usize,
        /// Keep BatchNorm as separate layers (the training form) instead of folding it into the convolutions.
        #[arg(long)]
        unfolded: bool,
        /// Also time each part of the pass (encoder, decoder stages, mViT, head): medians over the passes.
        #[arg(long)]
        profile: bool,
    },
    /// Synthetic rendering at 968x608: scene build once, then per frame the ray casting and shading, the camera
    /// model, and encoding and writing the two TIFFs (deflate), each the median over frames of a forward transect.
    Synth {
        /// Scene preset.
        #[arg(long, default_value = "structures")]
        scene: String,
        /// Frames of the sequence the scene is built for (its size grows with the route).
        #[arg(long, default_value_t = 100)]
        frames: usize,
        /// Timed frames (after 1 warm-up frame), spread over the sequence.
        #[arg(long, default_value_t = 10, value_parser = crate::counts::parse_count)]
        iters: usize,
        /// CPU threads (default: all cores; at most 4 per core).
        #[arg(long, value_parser = crate::compute::parse_threads)]
        threads: Option<usize>,
    },
    /// Sparse-prior extraction per frame on the example frames: detection (640x480 resize, grey, SIFT on the
    /// 4x4 grid, 1000 keypoints) and mutual matching with the previous frame, medians over frames.
    Priors {
        /// Passes over the 12 example frames (after one warm-up pass).
        #[arg(long, default_value_t = 3, value_parser = crate::counts::parse_count)]
        iters: usize,
        /// CPU threads (default: all cores; at most 4 per core).
        #[arg(long, value_parser = crate::compute::parse_threads)]
        threads: Option<usize>,
    },
    /// The decoder's Winograd 3x3 convolutions at their 480x640 shapes on random values (each convA also with
    /// its x input resized first or as it is read), medians of in-process runs.
    Conv3x3 {
        /// Timed runs per layer (after 2 warm-up runs).
        #[arg(long, default_value_t = 10, value_parser = crate::counts::parse_count)]
        iters: usize,
        /// Only this layer (up5.convA, up5.convB, up4.convA, up4.convB, up3.convA, up2.convA, up1.convA, up1.convB,
        /// up0.convA, up0.convB).
        #[arg(long)]
        layer: Option<String>,
        /// CPU threads (default: all cores; at most 4 per core).
        #[arg(long, value_parser = crate::compute::parse_threads)]
        threads: Option<usize>,
    },
    /// One training step (train-mode forward, objective with infguidance, backward, AdamW) at 480x640 on the
    /// first example frames, as spec §11.2 measures PyTorch.
    TrainStep {
        /// UDFNet weights (.pth or .safetensors);
        /// default: the default model (`$UWDEPTH_MODEL`, then the places `docs/cli.md` lists).
        #[arg(long, value_name = "FILE")]
        weights: Option<PathBuf>,
        #[command(flatten)]
        compute: ComputeArgs,
        /// Timed steps (after 1 warm-up step).
        #[arg(long, default_value_t = 5, value_parser = crate::counts::parse_count)]
        iters: usize,
        /// Frames per batch.
        #[arg(long, default_value_t = 2, value_parser = crate::counts::parse_count)]
        batch_size: usize,
    },
}

pub fn run(args: &Args) -> Result<()> {
    println!(
        "build: {}, {} profile",
        crate::cpu::build_target(),
        if cfg!(debug_assertions) { "debug" } else { "release" }
    );
    match &args.what {
        What::PriorMaps { iters, seed, no_baseline } => bench_prior_maps(*iters, *seed, !*no_baseline),
        What::Model { weights, compute, iters, batch_size, unfolded, profile } => {
            let device = compute.device()?;
            bench_model(
                &crate::weights::resolve(weights.as_deref())?,
                &device,
                *iters,
                *batch_size,
                *unfolded,
                *profile,
            )
        }
        What::Synth { scene, frames, iters, threads } => {
            crate::compute::set_threads(*threads)?;
            bench_synth(scene, (*frames).max(2), *iters)
        }
        What::Priors { iters, threads } => {
            crate::compute::set_threads(*threads)?;
            bench_priors(*iters)
        }
        What::Conv3x3 { iters, layer, threads } => {
            crate::compute::set_threads(*threads)?;
            conv3x3::run(*iters, layer.as_deref())
        }
        What::TrainStep { weights, compute, iters, batch_size } => bench_train_step(
            &crate::weights::resolve(weights.as_deref())?,
            &compute.device()?.autodiff(),
            *iters,
            *batch_size,
        ),
    }
}

/// Median and minimum wall time of `f` in milliseconds over `iters` runs after `warmup` runs.
fn time_ms(warmup: usize, iters: usize, mut f: impl FnMut()) -> (f64, f64) {
    time_ms_with(warmup, iters, || (), |()| f())
}

/// [`time_ms`] of `f` on a fresh input from `setup` each run, `setup` not timed.
fn time_ms_with<T>(warmup: usize, iters: usize, mut setup: impl FnMut() -> T, mut f: impl FnMut(T)) -> (f64, f64) {
    for _ in 0..warmup {
        f(setup());
    }
    let mut times: Vec<f64> = (0..iters)
        .map(|_| {
            let input = setup();
            let t = Instant::now();
            f(input);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0])
}

fn random_points(k: usize, height: usize, width: usize, seed: u64) -> Vec<SparsePoint> {
    let mut rng = SplitMix64::new(seed);
    (0..k)
        .map(|_| SparsePoint {
            row: rng.next_f64() * height as f64,
            col: rng.next_f64() * width as f64,
            depth_m: 0.5 + 10.0 * rng.next_f64(),
        })
        .collect()
}

fn bench_prior_maps(iters: usize, seed: u64, baseline: bool) -> Result<()> {
    println!(
        "| grid (HxW) | priors | uwdepth prior_maps: median (min) | K x H x W scan, nearest only: median | ratio of medians |"
    );
    println!("|---|---|---|---|---|");
    for (height, width) in [(240, 320), (480, 640)] {
        for k in [200, 2000] {
            let config = PriorMapConfig { height, width, ..PriorMapConfig::default() };
            let points = random_points(k, height, width, seed);
            let mut result = Ok(());
            let (ours, ours_min) = time_ms(iters.min(5), iters, || {
                result = prior_maps(std::hint::black_box(&points), &config).map(|m| {
                    std::hint::black_box(m);
                });
            });
            result?;
            let (scan, ratio) = if baseline {
                let sites: Vec<(i64, i64)> =
                    points.iter().map(|p| (p.row.round_ties_even() as i64, p.col.round_ties_even() as i64)).collect();
                // The scan is slow: a few runs suffice for a stable median.
                let (scan, _) = time_ms(1, iters.min(5), || {
                    std::hint::black_box(nearest_sites_brute_force(std::hint::black_box(&sites), height, width));
                });
                (format!("{scan:.2} ms"), format!("{:.0}x", scan / ours))
            } else {
                ("-".into(), "-".into())
            };
            println!("| {height}x{width} | {k} | {ours:.3} ms ({ours_min:.3} ms) | {scan} | {ratio} |");
        }
    }
    Ok(())
}

/// Untimed forward passes before the model is timed.
const MODEL_WARMUP: usize = 2;

/// The bundled example index, relative to the workspace root (the bench runs from there).
const EXAMPLE_INDEX: &str = "examples/flsea/dataset.csv";

fn bench_model(
    weights: &Path,
    device: &Device,
    iters: usize,
    batch_size: usize,
    unfolded: bool,
    profile: bool,
) -> Result<()> {
    let model = load_model(weights, device, unfolded)?;
    let index = read_index_csv(Path::new(EXAMPLE_INDEX)).context("the model bench runs from the workspace root")?;
    let sample = load_sample(&index.samples[0], 0, &LoadOptions::default())?;
    let batch: Vec<_> = (0..batch_size).map(|_| (&sample.rgb, &sample.prior_maps)).collect();
    // Each pass gets input tensors of its own, made as `infer` makes them (a tensor the bench kept would be
    // copied when the model reads it); making them is not timed, as PyTorch's baseline times the model alone.
    let fresh = || batch_inputs(&batch, device);
    let mut result = Ok(());
    let (median, min) = time_ms_with(MODEL_WARMUP, iters, fresh, |inputs| {
        result = inputs.and_then(|(rgb, prior)| model.forward(rgb, prior)).map(|out| {
            // Reading the output back waits for the computation to finish.
            std::hint::black_box(out.depth_m.into_data());
        });
    });
    result?;
    let threads = rayon::current_num_threads();
    println!("| batch | threads | forward median | min | per image | FPS |");
    println!("|---|---|---|---|---|---|");
    let per_image = median / batch_size as f64;
    println!(
        "| {batch_size} | {threads} | {:.3} s | {:.3} s | {:.3} s | {:.2} |",
        median / 1e3,
        min / 1e3,
        per_image / 1e3,
        1e3 / per_image
    );
    if profile {
        // One warm-up pass, then `iters` timed passes (the plain forward, nothing kept).
        let runs = (0..=iters)
            .map(|_| {
                let (rgb, prior) = fresh()?;
                model.forward_timed(rgb, prior).map(|(_, times)| times)
            })
            .collect::<Result<Vec<_>, _>>()?;
        print_model_profile(&runs[1..]);
    }
    Ok(())
}

/// Per-part medians over timed passes, with each part's share of their sum.
fn print_model_profile(runs: &[Vec<(String, f64)>]) {
    let names: Vec<String> = runs[0].iter().map(|(n, _)| n.clone()).collect();
    let medians: Vec<f64> = (0..names.len())
        .map(|k| {
            let mut t: Vec<f64> = runs.iter().map(|r| r[k].1).collect();
            t.sort_by(f64::total_cmp);
            t[t.len() / 2]
        })
        .collect();
    let total: f64 = medians.iter().sum();
    println!();
    println!("| part | median | share |");
    println!("|---|---|---|");
    for (name, t) in names.iter().zip(&medians) {
        println!("| {name} | {:.1} ms | {:.1} % |", t * 1e3, 100.0 * t / total);
    }
    println!("| sum of the parts | {:.1} ms | |", total * 1e3);
}

fn bench_train_step(weights: &Path, device: &Device, iters: usize, batch_size: usize) -> Result<()> {
    let mut model = load_model(weights, device, true)?;
    let index =
        read_index_csv(Path::new(EXAMPLE_INDEX)).context("the train-step bench runs from the workspace root")?;
    let samples = (0..batch_size)
        .map(|i| load_sample(&index.samples[i % index.samples.len()], i, &LoadOptions::default()))
        .collect::<Result<Vec<_>, _>>()?;
    let batch = training_batch(&samples, device)?;
    let mut optim = reference_adamw();
    let options = StepOptions { lr: LEARNING_RATE, inf_guidance: true, dropout_p: TRAIN_DROPOUT };
    let mut times = Vec::new();
    let mut phases = Vec::new();
    let mut last = None;
    for i in 0..=iters {
        let t = Instant::now();
        let (next, losses) = train_step(model, &mut optim, &batch, options)?;
        model = next;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64());
            phases.push(losses.times);
        }
        last = Some(losses.total);
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let phase = |f: fn(&StepTimes) -> f64| median(phases.iter().map(f).collect());
    println!(
        "| batch | threads | step median | min | forward | objective | backward | update | objective after the steps |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    println!(
        "| {batch_size} | {} | {:.2} s | {:.2} s | {:.2} s | {:.2} s | {:.2} s | {:.2} s | {:.4} |",
        rayon::current_num_threads(),
        median(times.clone()),
        times.iter().copied().fold(f64::INFINITY, f64::min),
        phase(|t| t.forward_s),
        phase(|t| t.objective_s),
        phase(|t| t.backward_s),
        phase(|t| t.update_s),
        last.unwrap_or(f64::NAN)
    );
    Ok(())
}

fn bench_synth(scene: &str, frames: usize, iters: usize) -> Result<()> {
    use uwdepth_core::io::TiffCompression;
    use uwdepth_core::io::depth::write_depth_tiff;
    use uwdepth_core::io::rgb::write_rgb_tiff;
    use uwdepth_synth::render::{Shot, auto_exposure, expose, render_radiance};
    use uwdepth_synth::scene::{DEFAULT_GRID_SPACING_M, DEFAULT_WATER_DEPTH_M};
    use uwdepth_synth::sequence::{Compression, SequenceConfig, prepare};
    use uwdepth_synth::trajectory::{DEFAULT_RATE_HZ, DEFAULT_SPEED_MPS};
    use uwdepth_synth::{CameraIntrinsics, Motion, RenderConfig, SceneConfig, SceneKind, Water};

    let render = RenderConfig::new(Water::preset("jerlov-iii")?);
    let config = SequenceConfig {
        scene: SceneConfig {
            kind: SceneKind::from_name(scene)?,
            seed: 0,
            water_depth_m: DEFAULT_WATER_DEPTH_M,
            grid_spacing_m: DEFAULT_GRID_SPACING_M,
            max_range_m: render.max_range_m,
        },
        motion: Motion::Forward,
        frames,
        speed_mps: DEFAULT_SPEED_MPS,
        rate_hz: DEFAULT_RATE_HZ,
        intrinsics: CameraIntrinsics::flsea_like(),
        render,
        priors_per_frame: 0,
        map_points_per_frame: 0,
        prior_noise: 0.0,
        exposure: None,
        seed: 0,
        compression: Compression::Deflate,
    };
    let start = Instant::now();
    let (scene_built, poses) = prepare(&config)?;
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let dir = std::env::temp_dir().join(format!("uwdepth-bench-synth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let shot = |f: usize| Shot {
        intrinsics: &config.intrinsics,
        pose: &poses[f],
        time_s: f as f64 / config.rate_hz,
        noise_seed: f as u64,
        exposure: 1.0,
    };
    let (_, first) = render_radiance(&scene_built, &shot(0), &config.render)?;
    let gain = auto_exposure(&first);
    let (mut cast, mut camera, mut write) = (Vec::new(), Vec::new(), Vec::new());
    // The scratch folder goes whether the timing loop succeeds or not.
    let timed = (|| -> Result<()> {
        for k in 0..=iters {
            let frame = k * (frames - 1) / iters;
            let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            let (depth, radiance) = render_radiance(&scene_built, &shot(frame), &config.render)?;
            let cast_ms = ms(t);
            let t = Instant::now();
            let rgb = expose(&radiance, &Shot { exposure: gain, ..shot(frame) }, &config.render)?;
            let camera_ms = ms(t);
            let t = Instant::now();
            write_depth_tiff(&dir.join("depth.tif"), &depth, TiffCompression::Deflate)?;
            write_rgb_tiff(&dir.join("rgb.tiff"), &rgb, TiffCompression::Deflate)?;
            let write_ms = ms(t);
            if k > 0 {
                cast.push(cast_ms);
                camera.push(camera_ms);
                write.push(write_ms);
            }
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&dir);
    timed?;
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (cast, camera, write) = (median(cast), median(camera), median(write));
    println!(
        "synth {scene}, {}x{}, {} threads: scene build {build_ms:.0} ms for {frames} frames",
        config.intrinsics.width,
        config.intrinsics.height,
        rayon::current_num_threads()
    );
    println!(
        "per frame (median of {iters}): ray casting + shading {cast:.1} ms, camera {camera:.1} ms, encode + write {write:.1} ms"
    );
    println!(
        "serial sum {:.1} ms = {:.2} frames/s (uwdepth synth overlaps writing with the next frame)",
        cast + camera + write,
        1e3 / (cast + camera + write)
    );
    Ok(())
}

fn bench_priors(iters: usize) -> Result<()> {
    use uwdepth_sparse::FrameFeatures;
    use uwdepth_sparse::matching::mutual_matches;

    let index = read_index_csv(Path::new("examples/flsea/dataset.csv")).context("run from the repository root")?;
    let images: Vec<uwdepth_core::RgbImage> =
        index.samples.iter().map(|s| uwdepth_core::io::rgb::read_rgb(&s.rgb)).collect::<std::result::Result<_, _>>()?;
    let (mut detect, mut matching, mut keypoints) = (Vec::new(), Vec::new(), 0usize);
    for pass in 0..=iters {
        let mut previous: Option<FrameFeatures> = None;
        for rgb in &images {
            let t = Instant::now();
            let features = FrameFeatures::detect(rgb)?;
            let detect_ms = t.elapsed().as_secs_f64() * 1e3;
            if let Some(prev) = &previous {
                let t = Instant::now();
                let m = mutual_matches(&features.matching.descriptors, &prev.matching.descriptors);
                std::hint::black_box(m);
                if pass > 0 {
                    matching.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            if pass > 0 {
                detect.push(detect_ms);
                keypoints += features.matching.keypoints.len();
            }
            previous = Some(features);
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let frames = detect.len();
    println!(
        "priors, {} threads: detect {:.1} ms per frame ({:.0} keypoints), mutual matching {:.1} ms per pair (medians over {frames} frames)",
        rayon::current_num_threads(),
        median(detect),
        keypoints as f64 / frames as f64,
        median(matching)
    );
    Ok(())
}
