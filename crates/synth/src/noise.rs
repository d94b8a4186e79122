//! Seeded, deterministic gradient noise (Perlin's improved noise, with a permutation table shuffled from the
//! seed) and fractal sums.
//!
//! Every function is a pure function of its inputs and the seed, so a scene renders the same on any thread count.

use uwdepth_core::rng::SplitMix64;

use crate::math::Vec3;

/// Lattice period of the permutation table.
const PERIOD: usize = 256;
/// Offset between the octaves of a fractal sum, so that they do not share lattice points.
const OCTAVE_SHIFT: f64 = 19.19;

/// A seeded noise field.
#[derive(Clone, Debug)]
pub struct Noise {
    perm: [u8; 2 * PERIOD],
}

/// A 64-bit integer hash (the SplitMix64 finaliser).
pub fn hash64(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// A uniform value in [0, 1) from a hash.
pub fn hash_unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// `floor` without a libm call (exact for |x| < 2^52).
pub fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    i - i64::from((i as f64) > x)
}

/// Perlin's 12 edge gradients (4 repeated), selected by the low 4 bits of the hash.
fn grad(hash: u8, x: f64, y: f64, z: f64) -> f64 {
    match hash & 15 {
        0 | 12 => x + y,
        1 | 13 => -x + y,
        2 => x - y,
        3 => -x - y,
        4 => x + z,
        5 => -x + z,
        6 => x - z,
        7 => -x - z,
        8 => y + z,
        9 | 14 => -y + z,
        10 => y - z,
        _ => -y - z,
    }
}

impl Noise {
    /// A noise field; different seeds give independent fields.
    pub fn new(seed: u64) -> Self {
        let mut rng = SplitMix64::new(hash64(seed ^ 0x6e6f_6973_6520_3364));
        let mut table: [u8; PERIOD] = std::array::from_fn(|i| i as u8);
        for i in (1..PERIOD).rev() {
            let j = rng.below(i as u64 + 1) as usize;
            table.swap(i, j);
        }
        Self { perm: std::array::from_fn(|i| table[i % PERIOD]) }
    }

    /// An independent field derived from this seed family (build once, not per sample: it shuffles a table).
    pub fn layer(seed: u64, index: u64) -> Self {
        Self::new(hash64(seed.wrapping_add(index.wrapping_mul(0x9e37_79b9_7f4a_7c15))))
    }

    fn p(&self, i: usize) -> usize {
        usize::from(self.perm[i])
    }

    /// 3-D gradient noise at `p`, in about [-1, 1], zero at lattice points, lattice spacing 1.
    pub fn noise3(&self, p: Vec3) -> f64 {
        let (x0, y0, z0) = (floor_i64(p.x), floor_i64(p.y), floor_i64(p.z));
        let (x, y, z) = (p.x - x0 as f64, p.y - y0 as f64, p.z - z0 as f64);
        let (xi, yi, zi) = ((x0 & 255) as usize, (y0 & 255) as usize, (z0 & 255) as usize);
        let (u, v, w) = (fade(x), fade(y), fade(z));
        let a = self.p(xi) + yi;
        let (aa, ab) = (self.p(a) + zi, self.p(a + 1) + zi);
        let b = self.p(xi + 1) + yi;
        let (ba, bb) = (self.p(b) + zi, self.p(b + 1) + zi);
        let h = |i: usize| self.perm[i];
        lerp(
            lerp(
                lerp(grad(h(aa), x, y, z), grad(h(ba), x - 1.0, y, z), u),
                lerp(grad(h(ab), x, y - 1.0, z), grad(h(bb), x - 1.0, y - 1.0, z), u),
                v,
            ),
            lerp(
                lerp(grad(h(aa + 1), x, y, z - 1.0), grad(h(ba + 1), x - 1.0, y, z - 1.0), u),
                lerp(grad(h(ab + 1), x, y - 1.0, z - 1.0), grad(h(bb + 1), x - 1.0, y - 1.0, z - 1.0), u),
                v,
            ),
            w,
        )
    }

    /// 2-D gradient noise at `(x, y)` (a z = 0.5 slice of the 3-D field, so never locked to zero).
    pub fn noise2(&self, x: f64, y: f64) -> f64 {
        self.noise3(Vec3::new(x, y, 0.5))
    }

    /// Fractal sum of `octaves` layers of 3-D noise, each at twice the frequency and `gain` times the amplitude of
    /// the previous (and shifted, so that octaves do not share lattice points); normalised to about [-1, 1].
    pub fn fbm3(&self, p: Vec3, octaves: u32, gain: f64) -> f64 {
        let (mut sum, mut amplitude, mut norm, mut q) = (0.0, 1.0, 0.0, p);
        for _ in 0..octaves {
            sum += amplitude * self.noise3(q);
            norm += amplitude;
            amplitude *= gain;
            q = q * 2.0 + Vec3::new(OCTAVE_SHIFT, -OCTAVE_SHIFT, OCTAVE_SHIFT);
        }
        sum / norm
    }

    /// Fractal sum of 2-D noise (see [`Noise::fbm3`]).
    pub fn fbm2(&self, x: f64, y: f64, octaves: u32, gain: f64) -> f64 {
        self.fbm3(Vec3::new(x, y, 0.5), octaves, gain)
    }
}

/// Independent noise fields of one seed, built once and picked by index.
#[derive(Clone, Debug)]
pub struct NoiseBank {
    layers: Vec<Noise>,
}

impl NoiseBank {
    /// `count` fields from `seed`.
    pub fn new(seed: u64, count: usize) -> Self {
        Self { layers: (0..count as u64).map(|i| Noise::layer(seed, i)).collect() }
    }

    /// Field `index` (wrapping around the bank's size).
    pub fn layer(&self, index: u64) -> &Noise {
        &self.layers[index as usize % self.layers.len().max(1)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_bounded_and_seed_dependent() {
        let a = Noise::new(1);
        let b = Noise::new(2);
        let mut differ = 0;
        for i in 0..1000 {
            let p = Vec3::new(i as f64 * 0.137 - 50.0, i as f64 * -0.071, i as f64 * 0.03);
            let v = a.fbm3(p, 4, 0.5);
            assert!(v.abs() <= 1.5, "{v}");
            assert_eq!(v, Noise::new(1).fbm3(p, 4, 0.5));
            if (v - b.fbm3(p, 4, 0.5)).abs() > 1e-6 {
                differ += 1;
            }
        }
        assert!(differ > 900);
        for x in [-3.7, -1.0, -0.2, 0.0, 0.5, 2.0, 7.9] {
            assert_eq!(floor_i64(x), x.floor() as i64);
        }
    }
}
