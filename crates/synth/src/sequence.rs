//! Writing a synthetic sequence to disk in the FLSea layout, with an index CSV, poses and intrinsics.
//!
//! ```text
//! <out>/imgs/frame_000000.tiff                           8-bit RGB, LZW + predictor (as FLSea)
//! <out>/depth/frame_000000_SeaErra_abs_depth.tif         float32 z-depth in metres, 0 = open water
//! <out>/features/frame_000000_features.csv               priors: row,column,depth (240x320 grid), if asked for
//! <out>/dataset.csv                                      index: rgb,depth,features (relative paths, no header)
//! <out>/poses.txt                                        camera-to-world, TUM format (see below)
//! <out>/intrinsics.json                                  width, height, fx, fy, cx, cy (pixels)
//! <out>/synth.json                                       the full configuration, to reproduce the sequence
//! ```
//!
//! `poses.txt` has one line per frame, in frame order: `timestamp tx ty tz qx qy qz qw`, the camera-to-world
//! transform (`world = R · camera + t`; camera axes x right, y down, z forward; world x east, y north, z up,
//! metres, sea surface at z = 0), the timestamp in seconds from the first frame. Lines starting with `#` are
//! comments. This is the TUM RGB-D trajectory format most SLAM tools read.
//!
//! The folder is one FLSea location: placed at `<root>/red_sea/<name>/<name>` (or `canyons`) it is read by
//! `--flsea <root>`; `dataset.csv` is read by `--dataset`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use uwdepth_core::io::TiffCompression;
use uwdepth_core::io::atomic::write_bytes_atomic;
use uwdepth_core::io::depth::write_depth_tiff;
use uwdepth_core::io::prior_csv::write_sparse_priors;
use uwdepth_core::io::rgb::write_rgb_tiff;
use uwdepth_core::validity::is_valid_depth;

use uwdepth_core::DepthMap;

use crate::error::SynthError;
use crate::noise::hash64;
use crate::priors::{sample_depth_priors, sample_map_points};
use crate::render::{RenderConfig, Shot, auto_exposure, expose, render_radiance};
use crate::scene::{Scene, SceneConfig};
use crate::trajectory::{Motion, Track};
use uwdepth_core::camera::{CameraIntrinsics, Pose};
use uwdepth_core::io::map_points::write_map_points_csv;

/// Suffix of depth files (FLSea's).
pub const DEPTH_SUFFIX: &str = "_SeaErra_abs_depth.tif";
/// The map points file of a sequence written with [`SequenceConfig::map_points_per_frame`].
pub const MAP_POINTS_FILE: &str = "map_points.csv";
/// Suffix of prior files.
pub const FEATURES_SUFFIX: &str = "_features.csv";

/// Everything that defines a sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceConfig {
    /// The scene.
    pub scene: SceneConfig,
    /// Camera motion.
    pub motion: Motion,
    /// Number of frames.
    pub frames: usize,
    /// Vehicle speed (m/s).
    pub speed_mps: f64,
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Camera intrinsics.
    pub intrinsics: CameraIntrinsics,
    /// Image formation.
    pub render: RenderConfig,
    /// Priors per frame sampled from the rendered depth (0 = no prior files).
    pub priors_per_frame: usize,
    /// Relative (log-normal) noise of the prior depths.
    pub prior_noise: f64,
    /// World points sampled per frame from the rendered surfaces into `map_points.csv` (a SLAM-like map; 0 =
    /// no map).
    #[serde(default)]
    pub map_points_per_frame: usize,
    /// Exposure gain; `None` = automatic from the first frame, then fixed.
    pub exposure: Option<f64>,
    /// Seed of the trajectory, sensor noise and priors (the scene has its own in `scene.seed`).
    pub seed: u64,
    /// Compression of the TIFF files.
    pub compression: Compression,
}

/// Compression of the written TIFF files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Compression {
    /// LZW (RGB with the horizontal predictor), byte-compatible with FLSea's files.
    Lzw,
    /// Deflate, fastest level: about as small, several times faster to write.
    Deflate,
    /// None.
    None,
}

impl From<Compression> for TiffCompression {
    fn from(c: Compression) -> Self {
        match c {
            Compression::Lzw => Self::Lzw,
            Compression::Deflate => Self::Deflate,
            Compression::None => Self::None,
        }
    }
}

/// What was written.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SequenceSummary {
    /// Frames written.
    pub frames: usize,
    /// Mean share of pixels with a depth.
    pub mean_valid_fraction: f64,
    /// Smallest and largest depth over the sequence (metres).
    pub depth_range_m: (f64, f64),
    /// The exposure gain used.
    pub exposure: f64,
    /// The index CSV.
    pub index: PathBuf,
}

/// The stem of frame `index`.
pub fn frame_stem(index: usize) -> String {
    format!("frame_{index:06}")
}

/// Plans the trajectory and builds the scene of a sequence.
pub fn prepare(config: &SequenceConfig) -> Result<(Scene, Vec<Pose>), SynthError> {
    if config.frames == 0 {
        return Err(SynthError::InvalidParameter {
            name: "frame count",
            value: "0".into(),
            expected: "at least 1".into(),
        });
    }
    config.render.validate()?;
    let track = Track::plan(config.motion, config.frames, config.speed_mps, config.rate_hz, config.seed)?;
    Scene::build(&config.scene, &track)
}

/// Renders and writes the sequence into `out`, calling `on_frame(index)` after each frame.
pub fn write_sequence(
    config: &SequenceConfig,
    out: &Path,
    mut on_frame: impl FnMut(usize),
) -> Result<SequenceSummary, SynthError> {
    let (scene, poses) = prepare(config)?;
    for sub in ["imgs", "depth", "features"] {
        if sub == "features" && config.priors_per_frame == 0 {
            continue;
        }
        let dir = out.join(sub);
        std::fs::create_dir_all(&dir).map_err(|source| SynthError::CreateDir { path: dir.clone(), source })?;
    }
    write_bytes_atomic(&out.join("synth.json"), &to_json(config)?)?;
    write_bytes_atomic(&out.join("intrinsics.json"), &to_json(&config.intrinsics)?)?;
    write_bytes_atomic(&out.join("poses.txt"), tum_poses(&poses, config.rate_hz).as_bytes())?;
    // Frame 0 fixes the exposure; afterwards frame k is encoded and written while frame k + 1 renders.
    let shot = |frame: usize, exposure: f64| Shot {
        intrinsics: &config.intrinsics,
        pose: &poses[frame],
        time_s: frame as f64 / config.rate_hz,
        noise_seed: hash64(config.seed ^ 0x6e6f_6973 ^ (frame as u64).wrapping_mul(0x9e37_79b9)),
        exposure,
    };
    let (depth0, radiance0) = render_radiance(&scene, &shot(0, 1.0), &config.render)?;
    let exposure = config.exposure.unwrap_or_else(|| auto_exposure(&radiance0));
    let mut stats = Stats::default();
    let mut index = String::new();
    let mut pending = Some((0, depth0, radiance0));
    let mut map = Vec::new();
    while let Some((frame, depth_m, radiance)) = pending.take() {
        if config.map_points_per_frame > 0 {
            let seed = hash64(config.seed ^ 0x6d61_7070 ^ frame as u64);
            let k = &config.intrinsics;
            map.extend(sample_map_points(&depth_m, k, &poses[frame], config.map_points_per_frame, seed));
        }
        let next = frame + 1;
        let (written, rendered) = rayon::join(
            || write_frame(config, out, frame, &depth_m, &radiance, &shot(frame, exposure)),
            || (next < poses.len()).then(|| render_radiance(&scene, &shot(next, exposure), &config.render)),
        );
        index.push_str(&written?);
        stats.add(&depth_m);
        on_frame(frame);
        if let Some(rendered) = rendered {
            let (depth_m, radiance) = rendered?;
            pending = Some((next, depth_m, radiance));
        }
    }
    let index_path = out.join("dataset.csv");
    write_bytes_atomic(&index_path, index.as_bytes())?;
    if config.map_points_per_frame > 0 {
        write_map_points_csv(&out.join(MAP_POINTS_FILE), &map)?;
    }
    Ok(SequenceSummary {
        frames: poses.len(),
        mean_valid_fraction: stats.valid_fraction_sum / poses.len() as f64,
        depth_range_m: if stats.lo_m.is_finite() { (stats.lo_m, stats.hi_m) } else { (0.0, 0.0) },
        exposure,
        index: index_path,
    })
}

/// Encodes and writes one frame's files; returns its index line.
fn write_frame(
    config: &SequenceConfig,
    out: &Path,
    frame: usize,
    depth_m: &DepthMap,
    radiance: &[[f32; 3]],
    shot: &Shot<'_>,
) -> Result<String, SynthError> {
    let stem = frame_stem(frame);
    let rgb_rel = format!("imgs/{stem}.tiff");
    let depth_rel = format!("depth/{stem}{DEPTH_SUFFIX}");
    let (rgb_written, depth_written) = rayon::join(
        || -> Result<(), SynthError> {
            let rgb = expose(radiance, shot, &config.render)?;
            Ok(write_rgb_tiff(&out.join(&rgb_rel), &rgb, config.compression.into())?)
        },
        || write_depth_tiff(&out.join(&depth_rel), depth_m, config.compression.into()),
    );
    rgb_written?;
    depth_written?;
    let mut features_rel = String::new();
    if config.priors_per_frame > 0 {
        features_rel = format!("features/{stem}{FEATURES_SUFFIX}");
        let seed = hash64(config.seed ^ 0x7072_696f ^ frame as u64);
        let points = sample_depth_priors(depth_m, config.priors_per_frame, config.prior_noise, seed);
        write_sparse_priors(&out.join(&features_rel), &points)?;
    }
    Ok(format!("{rgb_rel},{depth_rel},{features_rel}\n"))
}

/// Depth statistics over a sequence.
#[derive(Debug)]
struct Stats {
    valid_fraction_sum: f64,
    lo_m: f64,
    hi_m: f64,
}

impl Default for Stats {
    fn default() -> Self {
        Self { valid_fraction_sum: 0.0, lo_m: f64::INFINITY, hi_m: 0.0 }
    }
}

impl Stats {
    fn add(&mut self, depth_m: &DepthMap) {
        let mut valid = 0usize;
        for &d in depth_m.as_slice() {
            if is_valid_depth(d) {
                valid += 1;
                self.lo_m = self.lo_m.min(f64::from(d));
                self.hi_m = self.hi_m.max(f64::from(d));
            }
        }
        self.valid_fraction_sum += valid as f64 / depth_m.as_slice().len() as f64;
    }
}

/// Poses in the TUM trajectory format (see the module docs).
pub fn tum_poses(poses: &[Pose], rate_hz: f64) -> String {
    let mut text = String::from("# camera-to-world, camera x right y down z forward; world x east y north z up (m)\n");
    text.push_str("# timestamp tx ty tz qx qy qz qw\n");
    for (frame, pose) in poses.iter().enumerate() {
        let [w, x, y, z] = pose.rotation.to_quaternion();
        let p = pose.position;
        let _ = writeln!(text, "{:.6} {} {} {} {} {} {} {}", frame as f64 / rate_hz, p.x, p.y, p.z, x, y, z, w);
    }
    text
}

fn to_json<T: Serialize>(value: &T) -> Result<Vec<u8>, SynthError> {
    serde_json::to_vec_pretty(value)
        .map_err(|e| SynthError::Serialise { what: std::any::type_name::<T>(), reason: e.to_string() })
}

/// Reads a TUM trajectory (`timestamp tx ty tz qx qy qz qw` per line, `#` comments) as camera-to-world poses.
pub fn read_tum_poses(path: &Path) -> Result<Vec<(f64, Pose)>, SynthError> {
    let text = std::fs::read_to_string(path).map_err(|source| SynthError::Read { path: path.to_path_buf(), source })?;
    let mut poses = Vec::new();
    for (number, line) in uwdepth_core::io::text::numbered_lines(&text) {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let values: Result<Vec<f64>, _> = line.split_whitespace().map(str::parse::<f64>).collect();
        let bad = |reason: String| SynthError::BadPoseFile { path: path.to_path_buf(), line: number, reason };
        let values = values.map_err(|e| bad(format!("not a number: {e}")))?;
        let [t, x, y, z, qx, qy, qz, qw] = values[..] else {
            return Err(bad(format!("{} values, expected 8: timestamp tx ty tz qx qy qz qw", values.len())));
        };
        let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
        if values.iter().any(|v| !v.is_finite()) || !(0.5..2.0).contains(&norm) {
            return Err(bad(format!("non-finite value or quaternion of norm {norm} (expected about 1)")));
        }
        poses.push((t, Pose::from_tum([x, y, z], [qx, qy, qz, qw])));
    }
    Ok(poses)
}
