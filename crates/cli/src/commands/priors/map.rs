//! `uwdepth priors --images DIR --map-points MAP --poses TRAJ --intrinsics CAM`: priors of every frame from a SLAM
//! map's 3-D points projected with the frame's pose ([`uwdepth_sparse::map_projection`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use uwdepth_core::SparsePoint;
use uwdepth_core::camera::CameraIntrinsics;
use uwdepth_core::io::map_points::read_map_points;
use uwdepth_core::io::prior_csv::{write_sparse_priors, write_sparse_priors_with_uncertainty};
use uwdepth_core::io::text::numbered_lines;
use uwdepth_sparse::lookup::{PRIOR_COLS, PRIOR_ROWS};
use uwdepth_sparse::map_projection::{MapPriors, ZBufferOptions, match_frame_poses};
use uwdepth_synth::read_tum_poses;

use super::{NoGroundTruthArgs, check_unique_targets, nothing_written_is_an_error, read_frame_of};
use crate::input::{file_stem, image_files};
use crate::progress;
use uwdepth_data::naming::prior_file_for;

/// Runs the map mode.
pub fn run_map(args: &NoGroundTruthArgs, map_path: &Path, dir: &Path, out: &Path, overwrite: bool) -> Result<()> {
    let (Some(poses_path), Some(k_path)) = (&args.poses, &args.intrinsics) else {
        bail!("--map-points needs --poses FILE and --intrinsics FILE");
    };
    let images = image_files(dir)?;
    if images.is_empty() {
        bail!("{}: no .tif/.tiff/.png/.jpg images", dir.display());
    }
    let stems: Vec<String> = images.iter().map(|p| file_stem(p)).collect();
    let camera = CameraIntrinsics::read(k_path)?;
    let source = load_map_priors(map_path, poses_path, camera, &stems, args.timestamps.as_deref(), args.max_time_diff)?;
    let source =
        MapPriors { zbuffer: ZBufferOptions { splat_radius_px: args.splat_radius_px, ..source.zbuffer }, ..source };
    let k = source.camera;
    let targets: Vec<PathBuf> = images.iter().map(|path| prior_file_for(path, Some(out))).collect();
    check_unique_targets(targets.iter().zip(images.iter().map(PathBuf::as_path)))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bar = progress::bar(images.len(), "map priors");
    let (mut total, mut written) = (0, 0);
    for (i, (path, target)) in images.iter().zip(&targets).enumerate() {
        bar.inc(1);
        read_frame_of(path, target, overwrite, &k, k_path)?;
        let Some((points, seen)) = source.frame(i, (PRIOR_COLS, PRIOR_ROWS)) else { continue };
        if points.is_empty() {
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
        if points.iter().all(|p| p.1.is_some()) {
            let rows: Vec<(SparsePoint, f64)> = points.iter().map(|(p, s)| (*p, s.unwrap_or(0.0))).collect();
            write_sparse_priors_with_uncertainty(target, &rows)?;
        } else {
            write_sparse_priors(target, &points.iter().map(|p| p.0).collect::<Vec<_>>())?;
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

/// The map and the trajectory matched to the frames `stems` (by `timestamps`, time-stamp names or order), from
/// their files, for `camera`; every error names the file. Shared by `priors --map-points` and `infer --map-points`.
pub fn load_map_priors(
    map_path: &Path,
    poses_path: &Path,
    camera: CameraIntrinsics,
    stems: &[String],
    timestamps: Option<&Path>,
    max_time_diff_s: f64,
) -> Result<MapPriors> {
    let poses = load_frame_poses(poses_path, stems, timestamps, max_time_diff_s)?;
    let map = read_map_points(map_path)?;
    if map.is_empty() {
        bail!("{}: no map points", map_path.display());
    }
    Ok(MapPriors { map, poses, camera, zbuffer: ZBufferOptions::default() })
}

/// The pose of each frame `stems` from a TUM trajectory, matched by `timestamps`, time-stamp names or order.
pub fn load_frame_poses(
    poses_path: &Path,
    stems: &[String],
    timestamps: Option<&Path>,
    max_time_diff_s: f64,
) -> Result<Vec<uwdepth_core::camera::Pose>> {
    if !(max_time_diff_s.is_finite() && max_time_diff_s >= 0.0) {
        bail!("--max-time-diff {max_time_diff_s} must be a number of seconds ≥ 0");
    }
    let trajectory = read_tum_poses(poses_path)?;
    let times = timestamps.map(read_timestamps).transpose()?;
    match_frame_poses(&trajectory, stems, times.as_deref(), max_time_diff_s).map_err(|e| {
        let with = timestamps.map_or(String::new(), |t| format!(" and {}", t.display()));
        anyhow::anyhow!("{}{with}: {e}", poses_path.display())
    })
}

/// One time stamp (seconds) per line (`#` comments; the first field of a line counts).
fn read_timestamps(path: &Path) -> Result<Vec<f64>> {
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
    Ok(times)
}
