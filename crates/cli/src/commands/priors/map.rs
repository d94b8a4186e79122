//! `uwdepth priors --images DIR --map-points MAP --poses TRAJ --intrinsics CAM`: priors of every frame from a SLAM
//! map's 3-D points projected with the frame's pose ([`uwdepth_sparse::map_projection`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use uwdepth_core::SparsePoint;
use uwdepth_core::camera::CameraIntrinsics;
use uwdepth_core::io::map_points::read_map_points;
use uwdepth_core::io::prior_csv::{write_sparse_priors, write_sparse_priors_with_uncertainty};
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_core::io::text::numbered_lines;
use uwdepth_sparse::map_projection::{ZBufferOptions, frame_times_from_stems, poses_for_frames, project_map_points};
use uwdepth_sparse::triangulate::prior_grid_position;
use uwdepth_synth::read_tum_poses;

use super::{NoGroundTruthArgs, check_unique_targets, nothing_written_is_an_error, output_path};
use crate::input::{file_stem, image_files};
use crate::progress;

/// Runs the map mode.
pub fn run_map(args: &NoGroundTruthArgs, map_path: &Path, dir: &Path, out: &Path, overwrite: bool) -> Result<()> {
    let (Some(poses_path), Some(k_path)) = (&args.poses, &args.intrinsics) else {
        bail!("--map-points needs --poses FILE and --intrinsics FILE");
    };
    if !(args.max_time_diff.is_finite() && args.max_time_diff >= 0.0) {
        bail!("--max-time-diff {} must be a number of seconds ≥ 0", args.max_time_diff);
    }
    let images = image_files(dir)?;
    if images.is_empty() {
        bail!("{}: no .tif/.tiff/.png/.jpg images", dir.display());
    }
    let trajectory = read_tum_poses(poses_path)?;
    let stems: Vec<String> = images.iter().map(|p| file_stem(p)).collect();
    let times = match &args.timestamps {
        Some(path) => Some(read_timestamps(path, images.len(), dir)?),
        None => frame_times_from_stems(&stems),
    };
    let poses = match times {
        Some(t) => poses_for_frames(&trajectory, &t, args.max_time_diff)
            .map_err(|e| anyhow::anyhow!("{}: {e}", poses_path.display()))?,
        None if trajectory.len() == images.len() => trajectory.iter().map(|p| p.1).collect(),
        None => bail!(
            "{} has {} poses for {} images in {}, and the image names are not time stamps: give --timestamps FILE \
             (one time per image, in name order) or one pose per image",
            poses_path.display(),
            trajectory.len(),
            images.len(),
            dir.display()
        ),
    };
    let k = CameraIntrinsics::read(k_path)?;
    let map = read_map_points(map_path)?;
    if map.is_empty() {
        bail!("{}: no map points", map_path.display());
    }
    let zbuffer = ZBufferOptions { splat_radius_px: args.splat_radius_px, ..ZBufferOptions::default() };
    let targets: Vec<PathBuf> = images.iter().map(|path| output_path(path, Some(out))).collect();
    check_unique_targets(targets.iter().zip(images.iter().map(PathBuf::as_path)))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bar = progress::bar(images.len(), "map priors");
    let (mut total, mut written) = (0, 0);
    for ((path, target), pose) in images.iter().zip(&targets).zip(&poses) {
        bar.inc(1);
        if target.exists() && !overwrite {
            bail!("{} exists: pass --overwrite to replace it", target.display());
        }
        let image = read_rgb(path)?;
        k.check_image_size(image.width(), image.height(), &format!("{} with {}", path.display(), k_path.display()))?;
        let seen = project_map_points(&map, pose, &k, &zbuffer);
        if seen.points.is_empty() {
            progress::warn(
                &bar,
                &format!(
                    "{}: skipped: no map point is visible ({} behind the camera, {} outside the image, {} hidden)",
                    path.display(),
                    seen.behind,
                    seen.outside,
                    seen.hidden
                ),
            );
            continue;
        }
        let grid = |u: f64, v: f64| prior_grid_position(u, v, k.width, k.height);
        if seen.points.iter().all(|p| p.uncertainty_m.is_some()) {
            let rows: Vec<(SparsePoint, f64)> = seen
                .points
                .iter()
                .map(|p| {
                    let (row, col) = grid(p.u, p.v);
                    (SparsePoint { row, col, depth_m: p.depth_m }, p.uncertainty_m.unwrap_or(0.0))
                })
                .collect();
            write_sparse_priors_with_uncertainty(target, &rows)?;
        } else {
            let rows: Vec<SparsePoint> = seen
                .points
                .iter()
                .map(|p| {
                    let (row, col) = grid(p.u, p.v);
                    SparsePoint { row, col, depth_m: p.depth_m }
                })
                .collect();
            write_sparse_priors(target, &rows)?;
        }
        total += seen.points.len();
        written += 1;
        let line = format!(
            "{}: {} priors from the map ({} hidden, {} behind, {} outside)",
            path.display(),
            seen.points.len(),
            seen.hidden,
            seen.behind,
            seen.outside
        );
        progress::info(&bar, &line);
    }
    bar.finish_and_clear();
    println!("{written} of {} frame(s) written, {total} priors in {}", images.len(), out.display());
    nothing_written_is_an_error(written)
}

/// One time stamp (seconds) per line, as many as images.
fn read_timestamps(path: &Path, images: usize, dir: &Path) -> Result<Vec<f64>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut times = Vec::new();
    for (line_no, line) in numbered_lines(&text) {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let first = line.split([' ', ',', '\t']).next().unwrap_or("");
        match first.parse::<f64>() {
            Ok(t) if t.is_finite() => times.push(t),
            _ => bail!("{}: line {line_no}: {first:?} is not a time in seconds", path.display()),
        }
    }
    if times.len() != images {
        bail!("{} has {} time stamps but {} holds {images} images", path.display(), times.len(), dir.display());
    }
    Ok(times)
}
