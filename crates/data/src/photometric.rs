//! A strong photometric augmentation, beyond the reference's (not in the paper or the authors' code), for models
//! trained on synthetic water that must run in real water.
//!
//! A network trained on rendered dives learns how *that* water's colour and haze grow with range, and then reads
//! range from the colour of real frames instead of from their priors. Randomising the whole image's colour
//! response per sample breaks the absolute link between colour and range and leaves the priors as the reliable
//! scale. One draw, applied to the `[0, 1]` RGB planes in this order, then clamped to `[0, 1]`:
//!
//! 1. a gamma `x ← x^γ`, `γ` log-uniform in `[1/1.5, 1.5]`;
//! 2. a gain per channel, log-uniform in `[1/1.5, 1.5]` (white balance, the water's colour cast), times an
//!    exposure log-uniform in `[0.2, 1.2]` (the renders are much brighter than real dives: the mean green of
//!    `uwdepth synth` frames is about 0.77, of the FLSea example frames 0.15-0.58);
//! 3. a contrast `c ~ U[0.5, 1.5]` about each channel's mean (`x ← m + c · (x − m)`);
//! 4. a veil: a blend `x ← (1 − α) · x + α · v` with a random colour `v ~ U[0, 1]³`, `α ~ U[0, 0.3]`
//!    (backscatter);
//! 5. with probability 0.2, grey: every channel the Rec. 601 luma `0.299 R + 0.587 G + 0.114 B`.
//!
//! Depth, target, mask and priors are untouched. It is off by default (`train --photometric-augment`).

use uwdepth_core::RgbPlanes;
use uwdepth_core::rng::SplitMix64;

/// Gamma and channel gains are log-uniform in `[1 / SPREAD, SPREAD]`.
pub const GAMMA_GAIN_SPREAD: f32 = 1.5;
/// The exposure factor is log-uniform in this range.
pub const EXPOSURE_RANGE: (f32, f32) = (0.2, 1.2);
/// Contrast factors in `[1 - 0.5, 1 + 0.5]`.
pub const CONTRAST: f32 = 0.5;
/// The veil's largest blend weight.
pub const MAX_VEIL: f32 = 0.3;
/// Probability of a grey image.
pub const GREY_PROBABILITY: f64 = 0.2;
/// Rec. 601 luma weights of R, G, B.
pub const LUMA: [f32; 3] = [0.299, 0.587, 0.114];

/// The random draws of one sample's photometric augmentation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Photometric {
    /// Exponent on every value.
    pub gamma: f32,
    /// Gain of R, G, B.
    pub gains: [f32; 3],
    /// Factor on all three channels, with the gains.
    pub exposure: f32,
    /// Contrast about each channel's mean.
    pub contrast: f32,
    /// Veil colour (R, G, B) in `[0, 1]`.
    pub veil: [f32; 3],
    /// Veil blend weight in `[0, MAX_VEIL]`.
    pub veil_weight: f32,
    /// Whether the result is made grey.
    pub grey: bool,
}

impl Photometric {
    /// The identity: no change to any value in `[0, 1]`.
    pub const IDENTITY: Self = Self {
        gamma: 1.0,
        gains: [1.0; 3],
        exposure: 1.0,
        contrast: 1.0,
        veil: [0.0; 3],
        veil_weight: 0.0,
        grey: false,
    };

    /// Draws one from `rng`.
    pub fn draw(rng: &mut SplitMix64) -> Self {
        let mut uniform = |lo: f32, hi: f32| lo + (hi - lo) * rng.next_f64() as f32;
        let spread = GAMMA_GAIN_SPREAD.ln();
        let gamma = uniform(-spread, spread).exp();
        let gains = [uniform(-spread, spread).exp(), uniform(-spread, spread).exp(), uniform(-spread, spread).exp()];
        let exposure = uniform(EXPOSURE_RANGE.0.ln(), EXPOSURE_RANGE.1.ln()).exp();
        let contrast = uniform(1.0 - CONTRAST, 1.0 + CONTRAST);
        let veil = [uniform(0.0, 1.0), uniform(0.0, 1.0), uniform(0.0, 1.0)];
        let veil_weight = uniform(0.0, MAX_VEIL);
        let grey = f64::from(uniform(0.0, 1.0)) < GREY_PROBABILITY;
        Self { gamma, gains, exposure, contrast, veil, veil_weight, grey }
    }

    /// Applies it to `rgb` in place (planes R, G, B; values in `[0, 1]` before and after).
    pub fn apply(&self, rgb: &mut RgbPlanes) {
        let n = rgb.width * rgb.height;
        if n == 0 {
            return;
        }
        for (c, plane) in rgb.data.chunks_exact_mut(n).enumerate().take(3) {
            let gain = self.gains[c] * self.exposure;
            for v in plane.iter_mut() {
                *v = v.max(0.0).powf(self.gamma) * gain;
            }
            let mean = plane.iter().map(|&v| f64::from(v)).sum::<f64>() as f32 / n as f32;
            let (keep, veil) = (1.0 - self.veil_weight, self.veil_weight * self.veil[c]);
            for v in plane.iter_mut() {
                *v = ((mean + self.contrast * (*v - mean)) * keep + veil).clamp(0.0, 1.0);
            }
        }
        if self.grey && rgb.data.len() >= 3 * n {
            let (r, rest) = rgb.data.split_at_mut(n);
            let (g, b) = rest.split_at_mut(n);
            for ((r, g), b) in r.iter_mut().zip(g.iter_mut()).zip(b.iter_mut()) {
                let luma = LUMA[0] * *r + LUMA[1] * *g + LUMA[2] * *b;
                (*r, *g, *b) = (luma, luma, luma);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image() -> RgbPlanes {
        let (width, height) = (4, 3);
        let data = (0..3 * width * height).map(|i| (i as f32 * 0.37).fract()).collect();
        RgbPlanes { width, height, data }
    }

    #[test]
    fn identity_changes_nothing() {
        let mut rgb = image();
        let before = rgb.data.clone();
        Photometric::IDENTITY.apply(&mut rgb);
        for (a, b) in rgb.data.iter().zip(&before) {
            assert!((a - b).abs() < 1e-6, "{a} {b}");
        }
    }

    #[test]
    fn each_step_does_what_it_says() {
        // Gain 2 on R, then contrast 0 (each channel its mean), then a half veil of white: R = (2·m_R)/2 + 0.5.
        let mut rgb = RgbPlanes { width: 2, height: 1, data: vec![0.1, 0.3, 0.2, 0.4, 0.0, 1.0] };
        let p = Photometric {
            gains: [2.0, 1.0, 1.0],
            contrast: 0.0,
            veil: [1.0; 3],
            veil_weight: 0.5,
            ..Photometric::IDENTITY
        };
        p.apply(&mut rgb);
        let expected = [0.4 * 0.5 + 0.5, 0.3 * 0.5 + 0.5, 0.5 * 0.5 + 0.5];
        for (c, e) in expected.iter().enumerate() {
            assert!((rgb.data[2 * c] - e).abs() < 1e-6 && (rgb.data[2 * c + 1] - e).abs() < 1e-6, "{:?}", rgb.data);
        }
        // Grey: the three planes equal the luma.
        let mut rgb = RgbPlanes { width: 1, height: 1, data: vec![1.0, 0.0, 0.0] };
        Photometric { grey: true, ..Photometric::IDENTITY }.apply(&mut rgb);
        assert_eq!(rgb.data, vec![LUMA[0]; 3]);
        // Exposure scales all channels.
        let mut rgb = RgbPlanes { width: 1, height: 1, data: vec![0.5, 0.2, 0.9] };
        Photometric { exposure: 0.5, ..Photometric::IDENTITY }.apply(&mut rgb);
        assert!(rgb.data.iter().zip([0.25f32, 0.1, 0.45]).all(|(a, b)| (a - b).abs() < 1e-6), "{:?}", rgb.data);
        // Gamma 2 squares.
        let mut rgb = RgbPlanes { width: 1, height: 1, data: vec![0.5, 0.2, 0.9] };
        Photometric { gamma: 2.0, ..Photometric::IDENTITY }.apply(&mut rgb);
        assert!(rgb.data.iter().zip([0.25f32, 0.04, 0.81]).all(|(a, b)| (a - b).abs() < 1e-6), "{:?}", rgb.data);
    }

    #[test]
    fn draws_are_seeded_in_range_and_stay_in_the_unit_interval() {
        assert_eq!(Photometric::draw(&mut SplitMix64::new(5)), Photometric::draw(&mut SplitMix64::new(5)));
        let mut rng = SplitMix64::new(11);
        let mut greys = 0;
        for _ in 0..1000 {
            let p = Photometric::draw(&mut rng);
            let in_spread = |v: f32| (1.0 / GAMMA_GAIN_SPREAD - 1e-6..=GAMMA_GAIN_SPREAD + 1e-6).contains(&v);
            assert!(in_spread(p.gamma) && p.gains.iter().all(|&g| in_spread(g)), "{p:?}");
            assert!((EXPOSURE_RANGE.0 - 1e-6..=EXPOSURE_RANGE.1 + 1e-6).contains(&p.exposure), "{p:?}");
            assert!((0.5..=1.5).contains(&p.contrast) && (0.0..=MAX_VEIL).contains(&p.veil_weight), "{p:?}");
            greys += usize::from(p.grey);
            let mut rgb = image();
            p.apply(&mut rgb);
            assert!(rgb.data.iter().all(|v| (0.0..=1.0).contains(v)), "{p:?}");
        }
        assert!((150..250).contains(&greys), "{greys} grey of 1000");
    }
}
