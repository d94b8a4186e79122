//! Rendering one frame: exact z-depth by ray casting every pixel centre, scene radiance by the revised
//! underwater image formation model ([`crate::water`]), then the camera: exposure, vignetting, optical blur,
//! sensor noise, gamma, 8 bits.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use uwdepth_core::{DepthMap, RgbImage};

use crate::error::SynthError;
use crate::math::{Vec3, smoothstep};
use crate::noise::{NoiseBank, hash64};
use crate::scene::Scene;
use crate::water::Water;
use uwdepth_core::camera::{CameraIntrinsics, Pose};

/// Side of the square pixel tiles over which objects are culled.
const TILE_PX: usize = 16;
/// Ambient share of the downwelling light (the underwater light field is diffuse).
pub const AMBIENT_FRACTION: f64 = 0.35;
/// Target of automatic exposure: the 99th percentile of the brightest channel.
const AUTO_EXPOSURE_TARGET: f64 = 0.85;
const AUTO_EXPOSURE_PERCENTILE: f64 = 0.99;

/// Sunlight caustics on surfaces facing up.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Caustics {
    /// Modulation depth in [0, 1] at the surface.
    pub strength: f64,
    /// Pattern size (metres).
    pub scale_m: f64,
    /// e-folding water depth of the modulation (metres).
    pub fade_depth_m: f64,
}

impl Default for Caustics {
    fn default() -> Self {
        Self { strength: 0.7, scale_m: 0.6, fade_depth_m: 12.0 }
    }
}

/// A pair of vehicle lamps beside the camera, aimed along its optical axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lights {
    /// Irradiance on axis at 1 m, per lamp, relative to the surface irradiance.
    pub intensity: f64,
    /// Half angle of the full beam (degrees).
    pub cone_half_angle_deg: f64,
    /// Width of the soft beam edge (degrees).
    pub cone_edge_deg: f64,
    /// Lamp offset left and right of the camera (metres).
    pub offset_m: f64,
}

impl Default for Lights {
    fn default() -> Self {
        Self { intensity: 0.6, cone_half_angle_deg: 45.0, cone_edge_deg: 15.0, offset_m: 0.3 }
    }
}

/// Sensor noise: Gaussian with variance `read_sigma² + shot_gain · signal` (signal in [0, 1] after exposure).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorNoise {
    /// Read noise standard deviation.
    pub read_sigma: f64,
    /// Shot noise variance per unit signal.
    pub shot_gain: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self { read_sigma: 0.004, shot_gain: 0.0006 }
    }
}

/// Everything about image formation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderConfig {
    /// Rays that hit nothing within this range (metres) see open water and get depth 0.
    pub max_range_m: f64,
    /// The water body.
    pub water: Water,
    /// Downwelling irradiance just below the surface, per channel.
    pub surface_irradiance: [f64; 3],
    /// Optional caustics.
    pub caustics: Option<Caustics>,
    /// Optional vehicle lights.
    pub lights: Option<Lights>,
    /// Optional sensor noise.
    pub noise: Option<SensorNoise>,
    /// Vignetting: the image is darkened by `1 - vignetting · (r / r_corner)²`.
    pub vignetting: f64,
    /// Optical blur, Gaussian sigma in pixels (0 = none).
    pub blur_sigma_px: f64,
    /// Display gamma of the 8-bit encoding.
    pub gamma: f64,
}

impl RenderConfig {
    /// Defaults for `water`: 20 m range, no caustics or lights, mild noise, vignetting and blur.
    pub fn new(water: Water) -> Self {
        Self {
            max_range_m: 20.0,
            water,
            surface_irradiance: [1.0; 3],
            caustics: None,
            lights: None,
            noise: Some(SensorNoise::default()),
            vignetting: 0.3,
            blur_sigma_px: 0.5,
            gamma: 2.2,
        }
    }

    /// The same with no camera effects (no noise, vignetting or blur): the radiance is the formula.
    pub fn ideal(mut self) -> Self {
        self.noise = None;
        self.vignetting = 0.0;
        self.blur_sigma_px = 0.0;
        self
    }

    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |name: &'static str, value: f64, expected: &str| SynthError::InvalidParameter {
            name,
            value: format!("{value}"),
            expected: expected.into(),
        };
        if !(0.1..=500.0).contains(&self.max_range_m) {
            return Err(bad("max range (m)", self.max_range_m, "0.1 to 500"));
        }
        if !(0.0..1.0).contains(&self.vignetting) {
            return Err(bad("vignetting", self.vignetting, "0 to below 1"));
        }
        if !(0.0..=10.0).contains(&self.blur_sigma_px) {
            return Err(bad("blur sigma (px)", self.blur_sigma_px, "0 to 10"));
        }
        if !(0.1..=10.0).contains(&self.gamma) {
            return Err(bad("gamma", self.gamma, "0.1 to 10"));
        }
        Ok(())
    }
}

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// z-depth along the optical axis (metres), 0 where nothing is hit within the range.
    pub depth_m: DepthMap,
    /// Scene radiance at the camera per pixel, `[R, G, B]`, before exposure and camera effects.
    pub radiance: Vec<[f32; 3]>,
    /// The 8-bit image.
    pub rgb: RgbImage,
}

/// Per-frame inputs of the renderer.
#[derive(Clone, Copy, Debug)]
pub struct Shot<'a> {
    /// Camera intrinsics.
    pub intrinsics: &'a CameraIntrinsics,
    /// Camera pose.
    pub pose: &'a Pose,
    /// Time (seconds; animates caustics).
    pub time_s: f64,
    /// Seed of the sensor noise of this frame.
    pub noise_seed: u64,
    /// Exposure gain applied to the radiance.
    pub exposure: f64,
}

/// Renders depth and radiance (no camera effects).
pub fn render_radiance(
    scene: &Scene,
    shot: &Shot<'_>,
    config: &RenderConfig,
) -> Result<(DepthMap, Vec<[f32; 3]>), SynthError> {
    let k = shot.intrinsics;
    let (width, height) = (k.width, k.height);
    let tiles = TileCulling::new(scene, shot.pose, k, config.max_range_m);
    let caustic_noise = NoiseBank::new(0xca75_71c5, 2);
    let veil = config.water.veiling_light_at(-shot.pose.position.z);
    let rows: Vec<(Vec<f32>, Vec<[f32; 3]>)> = (0..height)
        .into_par_iter()
        .map(|row| {
            let mut depth = Vec::with_capacity(width);
            let mut radiance = Vec::with_capacity(width);
            for col in 0..width {
                let ray = shot.pose.ray(k, col as f64, row as f64);
                let dir_len = ray.dir.length();
                let t_max = config.max_range_m / dir_len;
                match scene.trace(&ray, t_max, tiles.candidates(row, col)) {
                    Some(hit) => {
                        let p = ray.at(hit.t);
                        let albedo = scene.textures.albedo(hit.material, p);
                        let j = surface_radiance(albedo, p, hit.normal, shot, config, &caustic_noise);
                        let i = config.water.at_range(j, hit.t * dir_len, veil);
                        depth.push(hit.t as f32);
                        radiance.push(i.map(|v| v as f32));
                    }
                    None => {
                        depth.push(0.0);
                        radiance.push(veil.map(|v| v as f32));
                    }
                }
            }
            (depth, radiance)
        })
        .collect();
    let mut depth = Vec::with_capacity(width * height);
    let mut radiance = Vec::with_capacity(width * height);
    for (d, r) in rows {
        depth.extend(d);
        radiance.extend(r);
    }
    Ok((DepthMap::new(width, height, depth)?, radiance))
}

/// The radiance `J` leaving a surface point towards the camera, before the water column between them.
pub fn surface_radiance(
    albedo: [f64; 3],
    p: Vec3,
    normal: Vec3,
    shot: &Shot<'_>,
    config: &RenderConfig,
    caustic_noise: &NoiseBank,
) -> [f64; 3] {
    let water_depth = (-p.z).max(0.0);
    let down = config.water.downwelling(water_depth);
    let facing_up = normal.z.max(0.0);
    let mut direct = facing_up;
    if let Some(c) = config.caustics {
        let fade = (-water_depth / c.fade_depth_m).exp();
        let n1 = caustic_noise.layer(0).noise3(Vec3::new(p.x / c.scale_m, p.y / c.scale_m, shot.time_s * 0.8));
        let n2 = caustic_noise.layer(1).noise3(Vec3::new(p.x / c.scale_m * 1.7, p.y / c.scale_m * 1.7, shot.time_s));
        let ridge = (1.0 - n1.abs()).powi(6) + 0.5 * (1.0 - n2.abs()).powi(6);
        direct *= (1.0 + c.strength * fade * (2.0 * ridge - 0.6)).max(0.0);
    }
    let shade = AMBIENT_FRACTION + (1.0 - AMBIENT_FRACTION) * direct;
    let mut irradiance: [f64; 3] = std::array::from_fn(|c| config.surface_irradiance[c] * down[c] * shade);
    if let Some(lights) = config.lights {
        let axis = shot.pose.rotation.column(2);
        let right = shot.pose.rotation.column(0);
        for side in [-1.0, 1.0] {
            let lamp = shot.pose.position + right * (side * lights.offset_m);
            let to_point = p - lamp;
            let r = to_point.length();
            if r <= 0.0 {
                continue;
            }
            let l = to_point * (1.0 / r);
            let angle = axis.dot(l).clamp(-1.0, 1.0).acos().to_degrees();
            let cone =
                1.0 - smoothstep(lights.cone_half_angle_deg, lights.cone_half_angle_deg + lights.cone_edge_deg, angle);
            let lambert = (-normal.dot(l)).max(0.0);
            if cone <= 0.0 || lambert <= 0.0 {
                continue;
            }
            for (c, e) in irradiance.iter_mut().enumerate() {
                *e +=
                    lights.intensity * cone * lambert / (r * r) * (-config.water.direct_attenuation_per_m[c] * r).exp();
            }
        }
    }
    std::array::from_fn(|c| albedo[c] * irradiance[c])
}

/// Renders a frame: depth, radiance and the 8-bit image.
pub fn render(scene: &Scene, shot: &Shot<'_>, config: &RenderConfig) -> Result<Frame, SynthError> {
    let (depth_m, radiance) = render_radiance(scene, shot, config)?;
    let rgb = expose(&radiance, shot, config)?;
    Ok(Frame { depth_m, radiance, rgb })
}

/// The exposure gain that maps the 99th percentile of a frame's brightest channel to 0.85 (for a sequence,
/// computed once on its first frame so that brightness stays constant between frames).
pub fn auto_exposure(radiance: &[[f32; 3]]) -> f64 {
    let mut peaks: Vec<f32> = radiance.iter().map(|p| p[0].max(p[1]).max(p[2])).collect();
    if peaks.is_empty() {
        return 1.0;
    }
    let k = ((peaks.len() - 1) as f64 * AUTO_EXPOSURE_PERCENTILE) as usize;
    let (_, v, _) = peaks.select_nth_unstable_by(k, f32::total_cmp);
    if *v > 0.0 { AUTO_EXPOSURE_TARGET / f64::from(*v) } else { 1.0 }
}

/// The camera: exposure, vignetting, blur, noise, gamma and quantisation to 8 bits.
pub fn expose(radiance: &[[f32; 3]], shot: &Shot<'_>, config: &RenderConfig) -> Result<RgbImage, SynthError> {
    let k = shot.intrinsics;
    let (width, height) = (k.width, k.height);
    let corner2 = k.cx.max(width as f64 - 1.0 - k.cx).powi(2) + k.cy.max(height as f64 - 1.0 - k.cy).powi(2);
    let mut signal: Vec<[f32; 3]> = radiance.to_vec();
    signal.par_chunks_mut(width).enumerate().for_each(|(row, line)| {
        let dy2 = (row as f64 - k.cy).powi(2);
        for (col, px) in line.iter_mut().enumerate() {
            let r2 = ((col as f64 - k.cx).powi(2) + dy2) / corner2;
            let gain = (shot.exposure * (1.0 - config.vignetting * r2)) as f32;
            *px = px.map(|v| v * gain);
        }
    });
    if config.blur_sigma_px > 0.0 {
        gaussian_blur(&mut signal, width, height, config.blur_sigma_px);
    }
    let encoder = GammaEncoder::new(config.gamma);
    let mut bytes = vec![0u8; width * height * 3];
    bytes.par_chunks_mut(width * 3).zip(signal.par_chunks(width)).enumerate().for_each(|(row, (out, line))| {
        for (col, px) in line.iter().enumerate() {
            let i = row * width + col;
            for c in 0..3 {
                let mut v = f64::from(px[c]);
                if let Some(n) = config.noise {
                    let sigma = (n.read_sigma * n.read_sigma + n.shot_gain * v.max(0.0)).sqrt();
                    v += sigma * approx_gaussian(shot.noise_seed, (i * 3 + c) as u64);
                }
                out[col * 3 + c] = encoder.encode(v);
            }
        }
    });
    Ok(RgbImage::new(width, height, bytes)?)
}

/// Gamma-encodes a linear value in [0, 1] to 8 bits: `round(clamp(v)^(1/gamma) · 255)`.
pub fn encode_u8(linear: f64, gamma: f64) -> u8 {
    (linear.clamp(0.0, 1.0).powf(1.0 / gamma) * 255.0).round() as u8
}

/// [`encode_u8`] without a `powf` per value: a table of the code at the bottom of each of 65536 equal steps of the
/// linear range, corrected upwards against the exact code thresholds (one or two comparisons except near 0).
pub struct GammaEncoder {
    thresholds: [f64; 255],
    start: Vec<u8>,
}

/// Steps of [`GammaEncoder`]'s table.
const GAMMA_TABLE_STEPS: usize = 1 << 16;

impl GammaEncoder {
    /// The encoder for `gamma`.
    pub fn new(gamma: f64) -> Self {
        let thresholds: [f64; 255] = std::array::from_fn(|k| ((k as f64 + 0.5) / 255.0).powf(gamma));
        let start = (0..GAMMA_TABLE_STEPS)
            .map(|i| thresholds.partition_point(|&t| t <= i as f64 / GAMMA_TABLE_STEPS as f64) as u8)
            .collect();
        Self { thresholds, start }
    }

    /// The 8-bit code of a linear value.
    pub fn encode(&self, linear: f64) -> u8 {
        if linear.is_nan() || linear <= 0.0 {
            return 0;
        }
        if linear >= 1.0 {
            return 255;
        }
        let mut code = self.start[(linear * GAMMA_TABLE_STEPS as f64) as usize];
        while code < 255 && self.thresholds[usize::from(code)] <= linear {
            code += 1;
        }
        code
    }
}

/// An approximately standard normal number, a pure function of `(seed, index)`: the sum of four 16-bit
/// uniforms, centred and scaled to unit variance (Irwin–Hall; cheaper than Box–Muller, ample for sensor noise).
fn approx_gaussian(seed: u64, index: u64) -> f64 {
    let h = hash64(seed ^ index.wrapping_mul(0xd6e8_feb8_6659_fd93));
    let sum: u64 = (0..4).map(|k| (h >> (16 * k)) & 0xffff).sum();
    (sum as f64 / 65536.0 - 2.0) * 3f64.sqrt()
}

/// Separable Gaussian blur with clamped borders.
fn gaussian_blur(image: &mut [[f32; 3]], width: usize, height: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as usize;
    let raw: Vec<f32> = (0..=2 * radius)
        .map(|k| {
            let d = k as f64 - radius as f64;
            (-(d * d) / (2.0 * sigma * sigma)).exp() as f32
        })
        .collect();
    let total: f32 = raw.iter().sum();
    let weights: Vec<f32> = raw.iter().map(|w| w / total).collect();
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    // Horizontal, row by row in place (each row reads a copy of itself).
    image.par_chunks_mut(width).for_each(|line| {
        let src = line.to_vec();
        for (col, px) in line.iter_mut().enumerate() {
            let mut acc = [0.0f32; 3];
            for (k, w) in weights.iter().enumerate() {
                let s = src[clamp(col as isize + k as isize - radius as isize, width)];
                for c in 0..3 {
                    acc[c] += w * s[c];
                }
            }
            *px = acc;
        }
    });
    // Vertical, from a copy.
    let src = image.to_vec();
    image.par_chunks_mut(width).enumerate().for_each(|(row, line)| {
        line.fill([0.0; 3]);
        for (k, w) in weights.iter().enumerate() {
            let r = clamp(row as isize + k as isize - radius as isize, height);
            for (px, s) in line.iter_mut().zip(&src[r * width..(r + 1) * width]) {
                for c in 0..3 {
                    px[c] += w * s[c];
                }
            }
        }
    });
}

/// Per-tile lists of the objects whose bounding sphere may cover a tile.
struct TileCulling {
    tiles_x: usize,
    lists: Vec<Vec<u32>>,
}

impl TileCulling {
    fn new(scene: &Scene, pose: &Pose, k: &CameraIntrinsics, max_range_m: f64) -> Self {
        let tiles_x = k.width.div_ceil(TILE_PX);
        let tiles_y = k.height.div_ceil(TILE_PX);
        let mut lists = vec![Vec::new(); tiles_x * tiles_y];
        for (index, object) in scene.objects.iter().enumerate() {
            let rect = match object.bound {
                None => Some((0.0, k.width as f64, 0.0, k.height as f64)),
                Some((center, radius)) => screen_rect(pose, k, center, radius, max_range_m),
            };
            let Some((u0, u1, v0, v1)) = rect else { continue };
            let tile = |v: f64, n: usize| ((v / TILE_PX as f64).floor().max(0.0) as usize).min(n - 1);
            if u1 < -0.5 || v1 < -0.5 || u0 > k.width as f64 || v0 > k.height as f64 {
                continue;
            }
            for ty in tile(v0, tiles_y)..=tile(v1, tiles_y) {
                for tx in tile(u0, tiles_x)..=tile(u1, tiles_x) {
                    lists[ty * tiles_x + tx].push(index as u32);
                }
            }
        }
        Self { tiles_x, lists }
    }

    fn candidates(&self, row: usize, col: usize) -> &[u32] {
        &self.lists[(row / TILE_PX) * self.tiles_x + col / TILE_PX]
    }
}

/// A conservative image rectangle `(u0, u1, v0, v1)` of a sphere; `None` when it is behind the camera or
/// out of range, the whole plane when the camera is near or inside it.
fn screen_rect(
    pose: &Pose,
    k: &CameraIntrinsics,
    center: Vec3,
    radius: f64,
    max_range_m: f64,
) -> Option<(f64, f64, f64, f64)> {
    let c = pose.world_to_camera(center);
    if c.z + radius <= 0.0 || c.length() - radius > max_range_m {
        return None;
    }
    let near = c.z - radius;
    if near <= 1e-3 {
        return Some((f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY));
    }
    let far = c.z + radius;
    let bounds = |lo: f64, hi: f64| {
        let q = [lo / near, lo / far, hi / near, hi / far];
        (q.iter().copied().fold(f64::INFINITY, f64::min), q.iter().copied().fold(f64::NEG_INFINITY, f64::max))
    };
    let (x0, x1) = bounds(c.x - radius, c.x + radius);
    let (y0, y1) = bounds(c.y - radius, c.y + radius);
    Some((k.fx * x0 + k.cx - 1.0, k.fx * x1 + k.cx + 1.0, k.fy * y0 + k.cy - 1.0, k.fy * y1 + k.cy + 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gamma_encoder_matches_the_formula() {
        for gamma in [1.0, 2.2] {
            let encoder = GammaEncoder::new(gamma);
            for i in 0..=20000 {
                let v = i as f64 / 18000.0 - 0.05;
                assert_eq!(encoder.encode(v), encode_u8(v, gamma), "{v} at gamma {gamma}");
            }
        }
        let samples: Vec<f64> = (0..20000).map(|i| approx_gaussian(3, i)).collect();
        let mean = samples.iter().sum::<f64>() / samples.len() as f64;
        let var = samples.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / samples.len() as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{mean} {var}");
    }

    fn head_on(distance_m: f64, config: &RenderConfig) -> [f64; 3] {
        let k = CameraIntrinsics::from_hfov(8, 8, 60.0).unwrap();
        let pose = Pose::looking(Vec3::ZERO, Vec3::new(0.0, 1.0, 0.0));
        let shot = Shot { intrinsics: &k, pose: &pose, time_s: 0.0, noise_seed: 0, exposure: 1.0 };
        let noise = NoiseBank::new(1, 2);
        // A wall facing the camera, at the camera's depth 0 (full downwelling).
        surface_radiance([0.5; 3], Vec3::new(0.0, distance_m, 0.0), Vec3::new(0.0, -1.0, 0.0), &shot, config, &noise)
    }

    #[test]
    fn vehicle_lights_fall_off_with_the_inverse_square_and_the_water() {
        let mut config = RenderConfig::new(Water::preset("coastal-1c").unwrap()).ideal();
        config.surface_irradiance = [0.0; 3];
        let lights = Lights::default();
        config.lights = Some(lights);
        for r in [1.0, 2.0, 4.0] {
            let got = head_on(r, &config);
            // Two lamps at ±offset beside the camera, both aimed along +y: distance d, angle off axis and
            // Lambert factor against the wall's normal.
            let d = (r * r + lights.offset_m * lights.offset_m).sqrt();
            let cos = r / d;
            let angle = cos.acos().to_degrees();
            assert!(angle < lights.cone_half_angle_deg, "on the beam's flat part");
            for (value, beta) in got.iter().zip(config.water.direct_attenuation_per_m) {
                let expected = 0.5 * 2.0 * lights.intensity * cos / (d * d) * (-beta * d).exp();
                assert!((value - expected).abs() < 1e-12, "r {r}: {value} vs {expected}");
            }
        }
        // Outside the cone the lamps add nothing.
        let mut narrow = config;
        narrow.lights = Some(Lights { cone_half_angle_deg: 1.0, cone_edge_deg: 0.5, offset_m: 1.0, ..lights });
        assert_eq!(head_on(1.0, &narrow), [0.0; 3]);
    }

    #[test]
    fn caustics_modulate_upward_faces_in_space_and_time() {
        let mut config = RenderConfig::new(Water::preset("jerlov-i").unwrap()).ideal();
        config.caustics = Some(Caustics::default());
        let k = CameraIntrinsics::from_hfov(8, 8, 60.0).unwrap();
        let pose = Pose::looking_down(Vec3::new(0.0, 0.0, -3.0), 0.0);
        let noise = NoiseBank::new(0xca75_71c5, 2);
        let radiance = |config: &RenderConfig, x: f64, t: f64| {
            let shot = Shot { intrinsics: &k, pose: &pose, time_s: t, noise_seed: 0, exposure: 1.0 };
            surface_radiance([0.5; 3], Vec3::new(x, 0.0, -5.0), Vec3::UP, &shot, config, &noise)[1]
        };
        let at = |x: f64, t: f64| radiance(&config, x, t);
        let samples: Vec<f64> = (0..200).map(|i| at(i as f64 * 0.05, 0.0)).collect();
        let (lo, hi) = samples.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(hi > 1.3 * lo, "bright and dark bands: {lo}..{hi}");
        assert_ne!(at(0.3, 0.0), at(0.3, 1.0), "they move");
        let plain = RenderConfig { caustics: None, ..config };
        assert_eq!(radiance(&plain, 0.3, 0.0), radiance(&plain, 2.3, 1.0), "without caustics a flat floor is uniform");
    }
}
