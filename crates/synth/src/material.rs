//! Procedural albedo (diffuse reflectance per R, G, B channel) from the world position, so that textures stay
//! fixed to the scene from frame to frame and feature detectors find the same points again.
//!
//! Every material mixes large patches, mid-scale variation and centimetre-scale grain: the grain is what gives
//! SIFT-like detectors corners at the working range of 1–10 m.

use serde::{Deserialize, Serialize};

use crate::math::{Vec3, smoothstep};
use crate::noise::NoiseBank;

/// What a surface is made of.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Material {
    /// The seafloor: sand blended towards rock by the height field's rock weight (0..1).
    Seafloor {
        /// 0 = sand, 1 = rock.
        rockiness: f64,
    },
    /// Bare rock with coral and algae patches.
    Rock,
    /// Concrete (FLSea's cubes and pyramids, pier pillars) with fouling.
    Concrete,
    /// Rusted metal (pipes) with fouling.
    Metal,
    /// A constant albedo (for tests with known answers).
    Uniform([f64; 3]),
    /// The seafloor albedo baked into the height field's vertices ([`Textures::seafloor_coarse`]); the
    /// renderer adds the centimetre-scale grain per pixel.
    Baked([f64; 3]),
}

/// Relative amplitude of the per-pixel grain on baked albedo.
const BAKED_GRAIN: f64 = 0.2;
/// Frequency of that grain (1/m).
const BAKED_GRAIN_PER_M: f64 = 55.0;

const SAND: [f64; 3] = [0.62, 0.56, 0.42];
const SEAGRASS: [f64; 3] = [0.16, 0.24, 0.11];
const ROCK: [f64; 3] = [0.40, 0.37, 0.33];
const CORAL: [f64; 3] = [0.58, 0.32, 0.40];
const ALGAE: [f64; 3] = [0.30, 0.44, 0.19];
const CONCRETE: [f64; 3] = [0.56, 0.56, 0.53];
const RUST: [f64; 3] = [0.46, 0.30, 0.19];

fn mix(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    std::array::from_fn(|c| a[c] + (b[c] - a[c]) * t)
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    a.map(|v| (v * s).clamp(0.0, 1.0))
}

/// The albedo textures of one scene.
#[derive(Clone, Debug)]
pub struct Textures {
    noise: NoiseBank,
}

/// Noise layers the textures use.
const TEXTURE_LAYERS: usize = 16;

impl Textures {
    /// Textures seeded by the scene seed.
    pub fn new(seed: u64) -> Self {
        Self { noise: NoiseBank::new(seed ^ 0x7465_7874, TEXTURE_LAYERS) }
    }

    /// The albedo of `material` at world point `p`.
    pub fn albedo(&self, material: Material, p: Vec3) -> [f64; 3] {
        match material {
            Material::Seafloor { rockiness } => self.seafloor(p, rockiness, true),
            Material::Rock => self.rock(p, true),
            Material::Baked(albedo) => scale(albedo, 1.0 + BAKED_GRAIN * self.grain(p, BAKED_GRAIN_PER_M, 3)),
            Material::Concrete => self.fouled(p, CONCRETE, 4.0),
            Material::Metal => self.fouled(p, RUST, 6.0),
            Material::Uniform(albedo) => albedo,
        }
    }

    /// The seafloor albedo without its finest grain, to bake into height-field vertices of a few centimetres
    /// spacing (finer detail would alias there); [`Material::Baked`] adds the grain back per pixel.
    pub fn seafloor_coarse(&self, p: Vec3, rockiness: f64) -> [f64; 3] {
        self.seafloor(p, rockiness, false)
    }

    fn seafloor(&self, p: Vec3, rockiness: f64, fine: bool) -> [f64; 3] {
        if rockiness <= 0.0 {
            self.sand(p, fine)
        } else if rockiness >= 1.0 {
            self.rock(p, fine)
        } else {
            mix(self.sand(p, fine), self.rock(p, fine), rockiness)
        }
    }

    fn grain(&self, p: Vec3, frequency: f64, layer: u64) -> f64 {
        self.noise.layer(layer).noise3(p * frequency)
    }

    fn sand(&self, p: Vec3, fine: bool) -> [f64; 3] {
        let n = &self.noise;
        let patches = n.layer(1).fbm3(p * 0.6, 3, 0.5);
        let mid = n.layer(2).fbm3(p * 6.0, 2, 0.5);
        let grain = if fine { 0.18 * self.grain(p, BAKED_GRAIN_PER_M, 3) } else { 0.0 };
        let sand = scale(SAND, 0.85 + 0.25 * patches + 0.15 * mid + grain);
        let grass = smoothstep(0.22, 0.40, n.layer(4).fbm3(p * 0.35, 3, 0.5));
        if grass <= 0.0 {
            return sand;
        }
        mix(sand, scale(SEAGRASS, 0.8 + 0.5 * self.grain(p, 12.0, 5)), grass)
    }

    fn rock(&self, p: Vec3, fine: bool) -> [f64; 3] {
        let n = &self.noise;
        let grain = if fine { 0.2 * self.grain(p, 40.0, 7) } else { 0.0 };
        let tone = 0.75 + 0.35 * n.layer(6).fbm3(p * 3.0, 3, 0.55) + grain;
        let crack = 1.0 - n.layer(8).noise3(p * 7.0).abs();
        let mut rock = scale(ROCK, tone * (1.0 - 0.45 * smoothstep(0.9, 0.98, crack)));
        let life = smoothstep(0.08, 0.30, n.layer(9).fbm3(p * 1.2, 2, 0.5));
        if life > 0.0 {
            let kind = smoothstep(-0.2, 0.2, n.layer(10).noise3(p * 0.8));
            let colour = scale(mix(ALGAE, CORAL, kind), 0.75 + 0.5 * self.grain(p, 12.0, 11));
            rock = mix(rock, colour, life);
        }
        rock
    }

    fn fouled(&self, p: Vec3, base: [f64; 3], stain_frequency: f64) -> [f64; 3] {
        let n = &self.noise;
        let tone = 0.85 + 0.2 * n.layer(12).fbm3(p * stain_frequency, 3, 0.5) + 0.12 * self.grain(p, 50.0, 13);
        let surface = scale(base, tone);
        let fouling = smoothstep(0.05, 0.35, n.layer(14).fbm3(p * 0.9, 2, 0.5));
        if fouling <= 0.0 {
            return surface;
        }
        mix(surface, scale(ALGAE, 0.7 + 0.6 * self.grain(p, 35.0, 15)), fouling * 0.85)
    }
}
