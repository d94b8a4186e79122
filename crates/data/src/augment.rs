//! The reference's training augmentations (spec §3), seeded and reproducible:
//!
//! 1. `ColorJitter(brightness = 0.1, hue = 0.05)` with torchvision's tensor semantics on the [0, 1] RGB: a factor
//!    `b ~ U[0.9, 1.1]` (`clamp(b · x, 0, 1)`) and a hue shift `h ~ U[-0.05, 0.05]` (RGB → HSV, `(H + h) mod 1`,
//!    HSV → RGB), applied in a random order;
//! 2. a depth factor `f ~ U[0.8, 1.2)` on the target (its replaced invalid pixels too) and on S1, not on S2;
//! 3. a horizontal flip with probability 0.5 of RGB, target, mask and both prior channels together.

pub use uwdepth_core::RgbPlanes;
use uwdepth_core::rng::SplitMix64;
use uwdepth_core::validity::Target;
use uwdepth_dense_priors::PriorMaps;

/// ColorJitter's brightness: factors in `[1 - 0.1, 1 + 0.1]`.
pub const BRIGHTNESS: f32 = 0.1;
/// ColorJitter's hue: shifts in `[-0.05, 0.05]` (fractions of the colour circle).
pub const HUE: f32 = 0.05;
/// `MutualRandomFactor((0.8, 1.2))`.
pub const DEPTH_FACTOR_RANGE: (f32, f32) = (0.8, 1.2);
/// `MutualRandomHorizontalFlip(p = 0.5)`.
pub const FLIP_PROBABILITY: f64 = 0.5;

/// torchvision `adjust_brightness` on a float image: `clamp(factor · x, 0, 1)`.
pub fn adjust_brightness(rgb: &mut RgbPlanes, factor: f32) {
    for v in &mut rgb.data {
        *v = (factor * *v).clamp(0.0, 1.0);
    }
}

/// torchvision `_rgb2hsv` of one pixel (its exact operations, in `f32`).
fn rgb_to_hsv(r: f32, g: f32, b: f32) -> (f32, f32, f32) {
    let maxc = r.max(g).max(b);
    let minc = r.min(g).min(b);
    let eqc = maxc == minc;
    let cr = maxc - minc;
    let s = cr / if eqc { 1.0 } else { maxc };
    let cr_divisor = if eqc { 1.0 } else { cr };
    let rc = (maxc - r) / cr_divisor;
    let gc = (maxc - g) / cr_divisor;
    let bc = (maxc - b) / cr_divisor;
    let hr = if maxc == r { bc - gc } else { 0.0 };
    let hg = if maxc == g && maxc != r { 2.0 + rc - bc } else { 0.0 };
    let hb = if maxc != g && maxc != r { 4.0 + gc - rc } else { 0.0 };
    let h = hr + hg + hb;
    // torch.fmod(h / 6 + 1, 1): the remainder with the sign of the dividend (always positive here).
    let h = (h / 6.0 + 1.0) % 1.0;
    (h, s, maxc)
}

/// torchvision `_hsv2rgb` of one pixel.
fn hsv_to_rgb(h: f32, s: f32, v: f32) -> (f32, f32, f32) {
    let i = (h * 6.0).floor();
    let f = h * 6.0 - i;
    let p = (v * (1.0 - s)).clamp(0.0, 1.0);
    let q = (v * (1.0 - s * f)).clamp(0.0, 1.0);
    let t = (v * (1.0 - s * (1.0 - f))).clamp(0.0, 1.0);
    match (i as i32).rem_euclid(6) {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    }
}

/// torchvision `adjust_hue` on a float image: HSV, `H ← (H + shift) mod 1` (Python's modulo: non-negative), RGB.
pub fn adjust_hue(rgb: &mut RgbPlanes, shift: f32) {
    let n = rgb.width * rgb.height;
    let (r_plane, rest) = rgb.data.split_at_mut(n);
    let (g_plane, b_plane) = rest.split_at_mut(n);
    for ((r, g), b) in r_plane.iter_mut().zip(g_plane.iter_mut()).zip(b_plane.iter_mut()) {
        let (h, s, v) = rgb_to_hsv(*r, *g, *b);
        let h = (h + shift).rem_euclid(1.0);
        (*r, *g, *b) = hsv_to_rgb(h, s, v);
    }
}

/// The random draws of one sample's augmentation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Augmentation {
    /// Brightness factor, in `[0.9, 1.1]`.
    pub brightness: f32,
    /// Hue shift, in `[-0.05, 0.05]`.
    pub hue: f32,
    /// Whether the hue shift comes before the brightness (ColorJitter's random order).
    pub hue_first: bool,
    /// Depth factor on target and S1, in `[0.8, 1.2)`.
    pub depth_factor: f32,
    /// Horizontal flip.
    pub flip: bool,
}

impl Augmentation {
    /// Draws an augmentation from `rng`, the reference's.
    pub fn draw(rng: &mut SplitMix64) -> Self {
        Self::draw_with_depth_factors(rng, DEPTH_FACTOR_RANGE)
    }

    /// [`Augmentation::draw`] with the depth factor uniform in `[lo, hi)` instead of the reference's
    /// [`DEPTH_FACTOR_RANGE`] (the same draws otherwise: with the reference's range it is [`Augmentation::draw`]).
    pub fn draw_with_depth_factors(rng: &mut SplitMix64, (lo, hi): (f32, f32)) -> Self {
        let uniform = |rng: &mut SplitMix64, lo: f32, hi: f32| lo + (hi - lo) * rng.next_f64() as f32;
        let brightness = uniform(rng, 1.0 - BRIGHTNESS, 1.0 + BRIGHTNESS);
        let hue = uniform(rng, -HUE, HUE);
        let hue_first = rng.next_f64() < 0.5;
        let depth_factor = uniform(rng, lo, hi);
        let flip = rng.next_f64() < FLIP_PROBABILITY;
        Self { brightness, hue, hue_first, depth_factor, flip }
    }

    /// Applies the augmentation to one sample's network inputs and target, in place.
    pub fn apply(&self, rgb: &mut RgbPlanes, target: &mut Target, prior: &mut PriorMaps) {
        if self.hue_first {
            adjust_hue(rgb, self.hue);
            adjust_brightness(rgb, self.brightness);
        } else {
            adjust_brightness(rgb, self.brightness);
            adjust_hue(rgb, self.hue);
        }
        for d in target.depth_m.as_mut_slice() {
            *d *= self.depth_factor;
        }
        target.max_valid_m *= self.depth_factor;
        for d in prior.s1_depth_m.as_mut_slice() {
            *d *= self.depth_factor;
        }
        if self.flip {
            let (w, h) = (rgb.width, rgb.height);
            for plane in rgb.data.chunks_exact_mut(w * h) {
                flip_rows(plane, w);
            }
            let tw = target.depth_m.width();
            flip_rows(target.depth_m.as_mut_slice(), tw);
            flip_rows(target.mask.as_mut_slice(), tw);
            let pw = prior.s1_depth_m.width();
            flip_rows(prior.s1_depth_m.as_mut_slice(), pw);
            flip_rows(prior.s2_proximity.as_mut_slice(), pw);
        }
    }
}

/// Mirrors every row of a row-major buffer of width `width`.
fn flip_rows<T>(values: &mut [T], width: usize) {
    for row in values.chunks_exact_mut(width.max(1)) {
        row.reverse();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_round_trip_and_known_hues() {
        for &(r, g, b) in &[(0.2f32, 0.4f32, 0.9f32), (1.0, 0.0, 0.0), (0.5, 0.5, 0.5), (0.0, 0.8, 0.1)] {
            let (h, s, v) = rgb_to_hsv(r, g, b);
            let (r2, g2, b2) = hsv_to_rgb(h, s, v);
            assert!((r - r2).abs() < 1e-6 && (g - g2).abs() < 1e-6 && (b - b2).abs() < 1e-6, "{r} {g} {b}");
        }
        // Pure red shifted by a third of the circle is pure green.
        let mut img = RgbPlanes { width: 1, height: 1, data: vec![1.0, 0.0, 0.0] };
        adjust_hue(&mut img, 1.0 / 3.0);
        assert!((img.data[0]).abs() < 1e-6 && (img.data[1] - 1.0).abs() < 1e-6 && img.data[2].abs() < 1e-6);
    }

    #[test]
    fn depth_factor_and_flip_act_on_the_right_channels() {
        use uwdepth_core::Grid;
        let depth = Grid::new(2, 1, vec![1.0f32, 0.0]).unwrap();
        let mut target = uwdepth_core::validity::replace_invalid_with_max(&depth, "t").unwrap();
        let mut prior = PriorMaps {
            s1_depth_m: Grid::new(2, 1, vec![2.0, 3.0]).unwrap(),
            s2_proximity: Grid::new(2, 1, vec![1.0, 0.5]).unwrap(),
            used_points: 1,
        };
        let mut rgb = RgbPlanes { width: 2, height: 1, data: vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6] };
        let aug = Augmentation { brightness: 1.0, hue: 0.0, hue_first: false, depth_factor: 1.1, flip: true };
        aug.apply(&mut rgb, &mut target, &mut prior);
        // Flipped, and target (with its replaced invalid pixel) and S1 scaled; S2 only flipped.
        assert_eq!(target.mask.as_slice(), &[false, true]);
        assert_eq!(target.depth_m.as_slice(), &[1.1, 1.1]);
        assert_eq!(prior.s1_depth_m.as_slice(), &[3.0 * 1.1, 2.0 * 1.1]);
        assert_eq!(prior.s2_proximity.as_slice(), &[0.5, 1.0]);
        // (the HSV round trip of a zero hue shift is exact to rounding only)
        assert!((rgb.data[0] - 0.2).abs() < 1e-6 && (rgb.data[1] - 0.1).abs() < 1e-6, "{:?}", rgb.data);
    }

    #[test]
    fn draws_are_seeded_and_in_range() {
        let a = Augmentation::draw(&mut SplitMix64::new(3));
        assert_eq!(a, Augmentation::draw(&mut SplitMix64::new(3)));
        let mut rng = SplitMix64::new(9);
        let draws: Vec<Augmentation> = (0..1000).map(|_| Augmentation::draw(&mut rng)).collect();
        assert!(draws.iter().all(|d| (0.9..=1.1).contains(&d.brightness) && d.hue.abs() <= HUE));
        assert!(draws.iter().all(|d| (0.8..1.2).contains(&d.depth_factor)));
        let flips = draws.iter().filter(|d| d.flip).count();
        assert!((400..600).contains(&flips), "{flips} flips of 1000");
        // A wider depth factor range changes only the depth factor.
        let (mut a, mut b) = (SplitMix64::new(9), SplitMix64::new(9));
        for _ in 0..100 {
            let (reference, wide) =
                (Augmentation::draw(&mut a), Augmentation::draw_with_depth_factors(&mut b, (0.5, 2.0)));
            assert!((0.5..2.0).contains(&wide.depth_factor), "{wide:?}");
            assert_eq!(Augmentation { depth_factor: reference.depth_factor, ..wide }, reference);
        }
    }
}
