//! Procedural scenes: a seafloor height field (large-scale relief, sand ripples, boulders, canyon walls) plus
//! analytic objects (FLSea's Red Sea structures: cubes, pyramids, tables, pipes, pier pillars), all placed from
//! a seed and kept clear of the camera's path.

use serde::{Deserialize, Serialize};

use crate::error::SynthError;
use crate::heightfield::Heightfield;
use crate::material::{Material, Textures};
use crate::math::{Ray, Vec3, smoothstep};
use crate::noise::{NoiseBank, hash_unit, hash64};
use crate::shapes::Shape;
use crate::trajectory::{Motion, Track};
use uwdepth_core::camera::Pose;

/// Default height-field vertex spacing (metres): fine enough for sand ripples of ~15 cm wavelength.
pub const DEFAULT_GRID_SPACING_M: f64 = 0.03;
/// Default water depth of the seafloor (metres below the surface).
pub const DEFAULT_WATER_DEPTH_M: f64 = 10.0;
/// Largest height field we build (megabytes).
pub const MAX_HEIGHTFIELD_MB: usize = 2048;
/// Nearest ray parameter considered a hit (metres of z-depth).
pub const T_NEAR_M: f64 = 1e-6;
/// Horizontal clearance between the camera and anything taller than it (metres).
const CLEARANCE_M: f64 = 0.8;
/// Vertical clearance below the camera for things it flies over (metres).
const HEADROOM_M: f64 = 0.6;
/// Sand ripple wavelength and amplitude (metres).
const RIPPLE_WAVELENGTH_M: f64 = 0.15;
const RIPPLE_AMPLITUDE_M: f64 = 0.015;
/// Memory per height-field vertex: height, rock weight and baked RGB albedo as f32.
const BYTES_PER_VERTEX: usize = 20;
/// Noise layers of the terrain.
const TERRAIN_LAYERS: usize = 32;
/// Bin size of the boulder lookup (metres).
const ROCK_BIN_M: f64 = 2.0;

/// The scene presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SceneKind {
    /// Sand with ripples, seagrass and scattered boulders.
    Seafloor,
    /// Red Sea-like man-made structures (cubes, pyramids, tables, pipes) on sand.
    Structures,
    /// Two rows of pier pillars up to the surface.
    Pier,
    /// A rocky canyon: steep walls on both sides and many boulders.
    Canyon,
}

impl SceneKind {
    /// The preset names.
    pub const NAMES: [&'static str; 4] = ["seafloor", "structures", "pier", "canyon"];

    /// Parses a preset name.
    pub fn from_name(name: &str) -> Result<Self, SynthError> {
        match name {
            "seafloor" => Ok(Self::Seafloor),
            "structures" => Ok(Self::Structures),
            "pier" => Ok(Self::Pier),
            "canyon" => Ok(Self::Canyon),
            other => Err(SynthError::InvalidParameter {
                name: "scene",
                value: other.to_string(),
                expected: format!("one of {}", Self::NAMES.join(", ")),
            }),
        }
    }

    /// Boulders per square metre.
    fn rock_density(self) -> f64 {
        match self {
            Self::Seafloor => 0.04,
            Self::Structures => 0.012,
            Self::Pier => 0.006,
            Self::Canyon => 0.06,
        }
    }
}

/// How to build a scene.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneConfig {
    /// The preset.
    pub kind: SceneKind,
    /// Seed of the geometry and textures.
    pub seed: u64,
    /// Mean seafloor depth below the surface (metres).
    pub water_depth_m: f64,
    /// Height-field vertex spacing (metres).
    pub grid_spacing_m: f64,
    /// How far the cameras see (metres): the height field covers every camera's surroundings to this range.
    pub max_range_m: f64,
}

/// An analytic object and its material.
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    /// Geometry.
    pub shape: Shape,
    /// Surface.
    pub material: Material,
    /// Bounding sphere (`None`: unbounded).
    pub bound: Option<(Vec3, f64)>,
}

impl Object {
    /// An object with its bounding sphere computed.
    pub fn new(shape: Shape, material: Material) -> Self {
        let bound = shape.bounding_sphere();
        Self { shape, material, bound }
    }
}

/// What a ray hit.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    /// Ray parameter (z-depth for camera rays).
    pub t: f64,
    /// Unit normal facing the ray's origin side.
    pub normal: Vec3,
    /// Surface material.
    pub material: Material,
}

/// Geometry, materials and textures of one scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The seafloor (absent in test scenes of objects only).
    pub heightfield: Option<Heightfield>,
    /// Analytic objects.
    pub objects: Vec<Object>,
    /// Albedo textures.
    pub textures: Textures,
}

#[derive(Clone, Copy, Debug)]
struct Boulder {
    x: f64,
    y: f64,
    radius_m: f64,
    height_m: f64,
}

/// The large-scale seafloor and canyon walls, without ripples and boulders.
struct Terrain<'a> {
    kind: SceneKind,
    water_depth_m: f64,
    noise: NoiseBank,
    track: &'a Track,
    canyon_half_width_m: f64,
    wall_height_m: f64,
}

impl Terrain<'_> {
    /// Height of the large-scale surface and its rock weight.
    fn base(&self, x: f64, y: f64) -> (f64, f64) {
        let relief = 0.5 * self.noise.layer(20).fbm2(x / 12.0, y / 12.0, 3, 0.5);
        let mut h = -self.water_depth_m + relief;
        let mut rock = 0.0;
        if self.kind == SceneKind::Canyon {
            let (a, l) = self.track.to_track(x, y);
            let lateral = (l - self.track.centreline(a)).abs();
            let jag = 0.8 * self.noise.layer(21).fbm2(x / 3.0, y / 3.0, 4, 0.55);
            let d = lateral + jag - self.canyon_half_width_m;
            let wall = smoothstep(0.0, 2.5, d);
            h += self.wall_height_m * wall + 0.6 * wall * self.noise.layer(22).fbm2(x / 0.8, y / 0.8, 3, 0.5);
            rock = smoothstep(-0.4, 0.4, d);
        }
        (h, rock)
    }

    /// Ripples and fine roughness on sediment.
    fn detail(&self, x: f64, y: f64) -> f64 {
        let n = &self.noise;
        let mask = smoothstep(-0.25, 0.25, n.layer(23).fbm2(x / 6.0, y / 6.0, 2, 0.5));
        let phase = std::f64::consts::TAU / RIPPLE_WAVELENGTH_M * (0.8 * x + 0.6 * y)
            + 6.0 * n.layer(24).fbm2(x / 4.0, y / 4.0, 2, 0.5);
        RIPPLE_AMPLITUDE_M * mask * phase.sin() + 0.012 * n.layer(25).fbm2(x * 3.0, y * 3.0, 2, 0.5)
    }
}

/// Boulders binned on a coarse grid for lookup while sampling the height field.
struct BoulderBins {
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    bins: Vec<Vec<Boulder>>,
}

impl BoulderBins {
    fn new(x0: f64, y0: f64, x1: f64, y1: f64, boulders: &[Boulder]) -> Self {
        let nx = (((x1 - x0) / ROCK_BIN_M).ceil() as usize).max(1);
        let ny = (((y1 - y0) / ROCK_BIN_M).ceil() as usize).max(1);
        let mut bins = vec![Vec::new(); nx * ny];
        let clamp = |v: f64, n: usize| (v.floor().max(0.0) as usize).min(n - 1);
        for b in boulders {
            let (i0, i1) =
                (clamp((b.x - b.radius_m - x0) / ROCK_BIN_M, nx), clamp((b.x + b.radius_m - x0) / ROCK_BIN_M, nx));
            let (j0, j1) =
                (clamp((b.y - b.radius_m - y0) / ROCK_BIN_M, ny), clamp((b.y + b.radius_m - y0) / ROCK_BIN_M, ny));
            for j in j0..=j1 {
                for i in i0..=i1 {
                    bins[j * nx + i].push(*b);
                }
            }
        }
        Self { x0, y0, nx, ny, bins }
    }

    fn near(&self, x: f64, y: f64) -> &[Boulder] {
        let i = ((x - self.x0) / ROCK_BIN_M).floor();
        let j = ((y - self.y0) / ROCK_BIN_M).floor();
        if i < 0.0 || j < 0.0 || i as usize >= self.nx || j as usize >= self.ny {
            return &[];
        }
        &self.bins[j as usize * self.nx + i as usize]
    }
}

/// A seeded stream of uniform numbers for placement.
struct Draw {
    seed: u64,
    k: u64,
}

impl Draw {
    fn unit(&mut self) -> f64 {
        self.k += 1;
        hash_unit(hash64(self.seed ^ self.k.wrapping_mul(0x9e37_79b9_7f4a_7c15)))
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

impl Scene {
    /// A scene of analytic objects only (tests, custom scenes).
    pub fn from_objects(objects: Vec<Object>, seed: u64) -> Self {
        Self { heightfield: None, objects, textures: Textures::new(seed) }
    }

    /// Builds the preset scene around `track` and returns it with one camera pose per track point.
    pub fn build(config: &SceneConfig, track: &Track) -> Result<(Self, Vec<Pose>), SynthError> {
        check_config(config)?;
        let noise = NoiseBank::new(config.seed, TERRAIN_LAYERS);
        let mut draw = Draw { seed: hash64(config.seed ^ 0x0070_6c61_6365), k: 0 };
        let terrain = Terrain {
            kind: config.kind,
            water_depth_m: config.water_depth_m,
            noise: noise.clone(),
            track,
            canyon_half_width_m: draw.range(1.8, 2.6)
                + if track.motion() == Motion::Lanes { track.centreline(0.0) } else { 0.0 },
            wall_height_m: draw.range(4.0, 6.0),
        };
        let poses: Vec<Pose> = track
            .points
            .iter()
            .map(|p| {
                let z = terrain.base(p.x, p.y).0 + p.altitude_m;
                let position = Vec3::new(p.x, p.y, z);
                match p.pitch_rad {
                    Some(pitch) => {
                        let (c, s) = (pitch.cos(), pitch.sin());
                        Pose::looking(position, Vec3::new(c * p.heading_rad.cos(), c * p.heading_rad.sin(), -s))
                    }
                    None => Pose::looking_down(position, p.heading_rad),
                }
            })
            .collect();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for pose in &poses {
            x0 = x0.min(pose.position.x);
            y0 = y0.min(pose.position.y);
            x1 = x1.max(pose.position.x);
            y1 = y1.max(pose.position.y);
        }
        let r = config.max_range_m;
        let (x0, y0, x1, y1) = (x0 - r, y0 - r, x1 + r, y1 + r);
        let spacing = config.grid_spacing_m;
        let nx = ((x1 - x0) / spacing).ceil() as usize + 1;
        let ny = ((y1 - y0) / spacing).ceil() as usize + 1;
        let needed_mb = nx.saturating_mul(ny).saturating_mul(BYTES_PER_VERTEX) / (1 << 20);
        if needed_mb > MAX_HEIGHTFIELD_MB {
            return Err(SynthError::TooLarge {
                what: "seafloor height field",
                needed_mb,
                limit_mb: MAX_HEIGHTFIELD_MB,
                hint: "use fewer frames per sequence, a shorter --max-range or a coarser --grid-spacing",
            });
        }
        let camera_clear = |x: f64, y: f64, radius: f64, top_z: f64| {
            poses.iter().step_by(5).all(|p| {
                let horizontal = ((p.position.x - x).powi(2) + (p.position.y - y).powi(2)).sqrt();
                horizontal > radius + CLEARANCE_M || top_z < p.position.z - HEADROOM_M
            })
        };
        let area = (x1 - x0) * (y1 - y0);
        let mut boulders = Vec::new();
        let rock_count = (area * config.kind.rock_density()) as usize;
        for _ in 0..rock_count {
            let (x, y) = (draw.range(x0, x1), draw.range(y0, y1));
            let radius_m = 0.15 + 1.1 * draw.unit().powi(2);
            let height_m = radius_m * draw.range(0.4, 0.9);
            if camera_clear(x, y, radius_m, terrain.base(x, y).0 + height_m) {
                boulders.push(Boulder { x, y, radius_m, height_m });
            }
        }
        let bins = BoulderBins::new(x0, y0, x1, y1, &boulders);
        let rock_noise = noise.layer(30);
        let heightfield = Heightfield::sample(x0, y0, spacing, nx, ny, |x, y| {
            let (base, wall_rock) = terrain.base(x, y);
            let ground = base + terrain.detail(x, y) * (1.0 - wall_rock);
            let mut top = ground;
            for b in bins.near(x, y) {
                let r2 = ((x - b.x).powi(2) + (y - b.y).powi(2)) / (b.radius_m * b.radius_m);
                if r2 < 1.0 {
                    let rough = 1.0 + 0.25 * rock_noise.fbm2(x / 0.35, y / 0.35, 3, 0.55);
                    let bump = b.height_m * (1.0 - r2).powf(0.6) * rough - 0.1 * b.radius_m;
                    top = top.max(terrain.base(b.x, b.y).0 + bump);
                }
            }
            let rock = wall_rock.max(smoothstep(0.0, 0.02, top - ground));
            (top, rock)
        });
        let textures = Textures::new(config.seed);
        let mut heightfield = heightfield;
        heightfield.bake_albedo(|p, rockiness| textures.seafloor_coarse(p, rockiness));
        let mut objects = Vec::new();
        place_objects(config.kind, track, &terrain, &mut draw, &camera_clear, &mut objects);
        Ok((Self { heightfield: Some(heightfield), objects, textures }, poses))
    }

    /// The nearest hit of `ray` in `(T_NEAR_M, t_max)` among the objects `candidates` (indices into
    /// [`Scene::objects`]) and the seafloor.
    pub fn trace(&self, ray: &Ray, t_max: f64, candidates: &[u32]) -> Option<SurfaceHit> {
        let mut best = None;
        let mut limit = t_max;
        for &k in candidates {
            let object = &self.objects[k as usize];
            if let Some(hit) = object.shape.intersect(ray, T_NEAR_M, limit) {
                limit = hit.t;
                best = Some(SurfaceHit { t: hit.t, normal: hit.normal, material: object.material });
            }
        }
        if let Some(field) = &self.heightfield
            && let Some(hit) = field.intersect(ray, T_NEAR_M, limit)
        {
            let material = match hit.albedo {
                Some(albedo) => Material::Baked(albedo),
                None => Material::Seafloor { rockiness: hit.rockiness },
            };
            best = Some(SurfaceHit { t: hit.t, normal: hit.normal, material });
        }
        best
    }
}

fn check_config(config: &SceneConfig) -> Result<(), SynthError> {
    let checks: [(&'static str, f64, f64, f64); 3] = [
        ("water depth (m)", config.water_depth_m, 1.0, 1000.0),
        ("grid spacing (m)", config.grid_spacing_m, 0.005, 1.0),
        ("max range (m)", config.max_range_m, 0.5, 200.0),
    ];
    for (name, value, lo, hi) in checks {
        if !(lo..=hi).contains(&value) {
            return Err(SynthError::InvalidParameter {
                name,
                value: format!("{value}"),
                expected: format!("{lo} to {hi}"),
            });
        }
    }
    Ok(())
}

/// Places the preset's analytic objects near the route, each kept clear of the cameras.
fn place_objects(
    kind: SceneKind,
    track: &Track,
    terrain: &Terrain<'_>,
    draw: &mut Draw,
    camera_clear: &dyn Fn(f64, f64, f64, f64) -> bool,
    objects: &mut Vec<Object>,
) {
    let along: Vec<f64> = track.points.iter().map(|p| track.to_track(p.x, p.y).0).collect();
    let a_lo = along.iter().copied().fold(f64::INFINITY, f64::min) - 4.0;
    let a_hi = along.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 12.0;
    let floor = |x: f64, y: f64| terrain.base(x, y).0;
    let mut push = |shape: Shape, material: Material| {
        let object = Object::new(shape, material);
        let Some((c, r)) = object.bound else { return };
        // A vertical cylinder's footprint is its radius, not its (tall) bounding sphere.
        let (radius, top) = match &object.shape {
            Shape::Cylinder { base, axis, length, radius } if axis.z.abs() > 0.999 => {
                (*radius, base.z + length * axis.z.max(0.0))
            }
            _ => (r, c.z + r),
        };
        if camera_clear(c.x, c.y, radius, top) {
            objects.push(object);
        }
    };
    match kind {
        SceneKind::Structures => {
            let count = ((a_hi - a_lo) / 1.5) as usize + 6;
            for _ in 0..count {
                let a = draw.range(a_lo, a_hi);
                let side = if draw.unit() < 0.5 { -1.0 } else { 1.0 };
                let l = track.centreline(a) + side * draw.range(1.2, 7.0);
                let (x, y) = track.to_world(a, l);
                let z = floor(x, y);
                let yaw = draw.range(0.0, std::f64::consts::PI);
                match (draw.unit() * 4.0) as u32 {
                    0 => {
                        let half = draw.range(0.3, 0.7);
                        push(
                            Shape::yawed_box(Vec3::new(x, y, z + half - 0.05), Vec3::new(half, half, half), yaw),
                            Material::Concrete,
                        );
                    }
                    1 => {
                        let half = draw.range(0.5, 1.0);
                        push(
                            Shape::pyramid(Vec3::new(x, y, z - 0.05), half, draw.range(0.8, 1.5), yaw),
                            Material::Concrete,
                        );
                    }
                    2 => {
                        let radius = draw.range(0.08, 0.25);
                        let length = draw.range(2.0, 6.0);
                        let axis = Vec3::new(yaw.cos(), yaw.sin(), 0.0);
                        let base = Vec3::new(x, y, z + radius - 0.03) - axis * (length / 2.0);
                        push(Shape::Cylinder { base, axis, length, radius }, Material::Metal);
                    }
                    _ => {
                        let (half_x, half_y, height) =
                            (draw.range(0.6, 1.0), draw.range(0.4, 0.7), draw.range(0.6, 1.0));
                        push(
                            Shape::yawed_box(Vec3::new(x, y, z + height), Vec3::new(half_x, half_y, 0.06), yaw),
                            Material::Concrete,
                        );
                        let (c, s) = (yaw.cos(), yaw.sin());
                        for (dx, dy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                            let (lx, ly) = (dx * (half_x - 0.1), dy * (half_y - 0.1));
                            let base = Vec3::new(x + lx * c - ly * s, y + lx * s + ly * c, z - 0.05);
                            push(
                                Shape::Cylinder { base, axis: Vec3::UP, length: height + 0.05, radius: 0.05 },
                                Material::Metal,
                            );
                        }
                    }
                }
            }
        }
        SceneKind::Pier => {
            let spacing = draw.range(2.5, 3.5);
            let mut a = a_lo - spacing * draw.unit();
            while a < a_hi {
                for side in [-1.0, 1.0] {
                    let l = side * draw.range(2.6, 3.0);
                    let (x, y) = track.to_world(a, l);
                    let radius = draw.range(0.2, 0.3);
                    let z = floor(x, y) - 0.2;
                    push(
                        Shape::Cylinder { base: Vec3::new(x, y, z), axis: Vec3::UP, length: -z, radius },
                        Material::Concrete,
                    );
                }
                a += spacing;
            }
            for _ in 0..((a_hi - a_lo) / 8.0) as usize + 1 {
                let a = draw.range(a_lo, a_hi);
                let (x, y) = track.to_world(a, track.centreline(a) + draw.range(-5.0, 5.0));
                let yaw = draw.range(0.0, std::f64::consts::PI);
                let radius = draw.range(0.1, 0.2);
                let length = draw.range(1.5, 4.0);
                let axis = Vec3::new(yaw.cos(), yaw.sin(), 0.0);
                let base = Vec3::new(x, y, floor(x, y) + radius - 0.03) - axis * (length / 2.0);
                push(Shape::Cylinder { base, axis, length, radius }, Material::Metal);
            }
        }
        SceneKind::Seafloor | SceneKind::Canyon => {}
    }
}
