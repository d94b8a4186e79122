//! `uwdepth bench`: in-process timing of components (median of repeated runs after a warm-up).

use std::time::Instant;

use anyhow::Result;
use clap::Subcommand;
use uwdepth_core::SparsePoint;
use uwdepth_core::rng::SplitMix64;
use uwdepth_dense_priors::nearest::nearest_sites_brute_force;
use uwdepth_dense_priors::{PriorMapConfig, prior_maps};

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
        /// Timed runs per case (after as many warm-up runs, capped at 5).
        #[arg(long, default_value_t = 100)]
        iters: usize,
        /// Seed of the random prior locations.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Skip the (slow) K x H x W baseline.
        #[arg(long)]
        no_baseline: bool,
    },
}

pub fn run(args: &Args) -> Result<()> {
    match &args.what {
        What::PriorMaps { iters, seed, no_baseline } => bench_prior_maps((*iters).max(1), *seed, !*no_baseline),
    }
}

/// Median and minimum wall time of `f` in milliseconds.
fn time_ms(iters: usize, mut f: impl FnMut()) -> (f64, f64) {
    for _ in 0..iters.min(5) {
        f();
    }
    let mut times: Vec<f64> = (0..iters)
        .map(|_| {
            let t = Instant::now();
            f();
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
            let (ours, ours_min) = time_ms(iters, || {
                result = prior_maps(std::hint::black_box(&points), &config).map(|m| {
                    std::hint::black_box(m);
                });
            });
            result?;
            let (scan, ratio) = if baseline {
                let sites: Vec<(i64, i64)> =
                    points.iter().map(|p| (p.row.round_ties_even() as i64, p.col.round_ties_even() as i64)).collect();
                // The scan is slow: a few runs suffice for a stable median.
                let (scan, _) = time_ms(iters.min(5), || {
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
