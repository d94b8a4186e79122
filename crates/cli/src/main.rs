//! `uwdepth`: the command line of the uwdepth workspace. A thin layer: argument parsing, progress and reporting;
//! the work is done by the library crates.

mod commands;
mod compute;
mod counts;
mod cpu;
mod input;
mod progress;
mod recording;
mod weights;

use clap::{Parser, Subcommand};
use uwdepth_core::malloc::{Restart, TUNABLES_VAR, restart_with_tuned_malloc};

/// Dense metric depth for underwater robots from one camera image plus sparse depth priors (UDFNet).
#[derive(Parser, Debug)]
#[command(name = "uwdepth", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Predict depth maps with a UDFNet checkpoint from images and sparse priors.
    Infer(commands::infer::Args),
    /// Evaluate a checkpoint against ground truth: the paper's protocol and the per-image protocol, with the
    /// null prior and the prior-only baseline beside it; figure panels, plots and a JSON report.
    Eval(commands::eval::Args),
    /// Train or fine-tune UDFNet (the reference's losses, AdamW and schedule), with logs and atomic checkpoints.
    Train(commands::train::Args),
    /// Build the dense prior maps (S1 nearest-prior depth, S2 proximity) of every frame, with heatmaps.
    PriorMaps(commands::prior_maps::Args),
    /// Make sparse depth priors from consecutive frames as the reference extractor does (SIFT patch grid,
    /// mutual matching, epipolar inliers, depth from the ground truth).
    Priors(commands::priors::Args),
    /// Render a synthetic underwater sequence (FLSea layout) with exact depth, poses and intrinsics.
    Synth(commands::synth::Args),
    /// Convert a UDFNet checkpoint (.pth or .safetensors) to safetensors with the authors' key names.
    Convert(commands::convert::Args),
    /// Depth for every image of a ROS 2 bag (MCAP): reads Image/CompressedImage, CameraInfo and PointCloud2
    /// priors, writes depth and σ (32FC1) and coloured point clouds into a new bag.
    Bag(commands::bag::Args),
    /// Run as a live ROS 2 node: camera, CameraInfo and PointCloud2 priors in; depth, σ and clouds out
    /// (built with the cargo feature `ros2`).
    #[cfg(feature = "ros2")]
    Ros2(commands::ros2::Args),
    /// Measure the speed of a component.
    Bench(commands::bench::Args),
}

/// Exit status of a process whose output pipe was closed (128 + SIGPIPE, the shell's convention).
const BROKEN_PIPE_EXIT: i32 = 141;

/// `println!` panics when stdout is a pipe its reader has closed (`uwdepth ... | head -1`); exit quietly then,
/// as command-line tools do, instead of printing a panic.
fn exit_quietly_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.contains("Broken pipe") {
            std::process::exit(BROKEN_PIPE_EXIT);
        }
        default(info);
    }));
}

fn main() -> std::process::ExitCode {
    cpu::exit_if_unsupported();
    // glibc's malloc thresholds for the per-frame buffers (uwdepth_core::malloc); returns only if it did not
    // restart the process with them.
    if let Restart::Failed(e) = restart_with_tuned_malloc() {
        eprintln!("warning: could not restart with {TUNABLES_VAR} set ({e}); going on with glibc's default malloc");
    }
    exit_quietly_on_broken_pipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Infer(args) => commands::infer::run(&args),
        Command::Eval(args) => commands::eval::run(&args),
        Command::Train(args) => commands::train::run(&args),
        Command::PriorMaps(args) => commands::prior_maps::run(&args),
        Command::Bench(args) => commands::bench::run(&args),
        Command::Bag(args) => commands::bag::run(&args),
        #[cfg(feature = "ros2")]
        Command::Ros2(args) => commands::ros2::run(&args),
        Command::Convert(args) => commands::convert::run(&args),
        Command::Synth(args) => commands::synth::run(&args),
        Command::Priors(args) => commands::priors::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", progress::error_text(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}
