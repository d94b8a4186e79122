//! UDFNet's head on the CPU: per pixel, `depth = Σ_b softmax_b(W·x + bias) · centre_b` (the 1x1 `conv_out`, the
//! softmax over bins and the bin mixture, spec §1.5) in one pass over pixel blocks, without the
//! `n_bins x H x W` probability tensor.

use rayon::prelude::*;

use crate::KernelError;
use crate::gemm::{COL_ALIGN, PackedLhs, gemm};

/// Pixels per block: a multiple of [`COL_ALIGN`]; the block's logits (`n_bins x PIXELS`) stay in L1/L2.
pub(crate) const PIXELS: usize = 8 * COL_ALIGN;

/// `1.5 · 2²³`: adding it to an integer-valued f32 `n` (`|n| < 2²²`) puts `n` in the low bits of the sum's
/// representation, `bits(n + ROUND_MAGIC) = bits(ROUND_MAGIC) + n`.
const ROUND_MAGIC: f32 = 12_582_912.0;
/// The f32 exponent bias.
const EXPONENT_BIAS: u32 = 127;

/// `exp(x)` in f32 (Cephes' `expf`: range reduction by ln 2, degree-6 polynomial, about 1 ulp), written without
/// calls or branches so that loops over it vectorise. Inputs below -87.3 give about 1e-38 (the softmax's
/// shifted logits are ≤ 0).
///
/// The power of two `2ⁿ` is built from `n`'s bits through `ROUND_MAGIC` (1.5·2²³) rather than `n as i32`: Rust's
/// float-to-int cast saturates and maps NaN to 0, which LLVM did not vectorise (a scalar conversion per lane made
/// the head kernel twice as slow). For the clamped `x`, `n` is an integer in [-126, 128], so both give the same
/// bits; a NaN input gives NaN either way.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const P: [f32; 6] = [1.987_569_1e-4, 1.398_2e-3, 8.333_452e-3, 4.166_579_6e-2, 0.166_666_65, 0.5];
    let x = x.clamp(-87.336_55, 88.376_26);
    let n = (x * LOG2E + 0.5).floor();
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = P[0];
    for c in &P[1..] {
        p = p * r + c;
    }
    let y = p * r * r + r + 1.0;
    let biased = (n + ROUND_MAGIC).to_bits().wrapping_sub(ROUND_MAGIC.to_bits()).wrapping_add(EXPONENT_BIAS);
    y * f32::from_bits(biased << 23)
}

/// The head's weights: `conv_out` (`n_bins x channels`, packed) and its bias.
#[derive(Clone, Debug, PartialEq)]
pub struct BinHead {
    pub(crate) weight: PackedLhs,
    pub(crate) bias: Vec<f32>,
}

impl BinHead {
    /// From `conv_out.0`'s weight `[n_bins, channels, 1, 1]` (PyTorch layout) and bias `[n_bins]`.
    pub fn new(n_bins: usize, channels: usize, weight: &[f32], bias: &[f32]) -> Result<Self, KernelError> {
        if n_bins == 0 || weight.len() != n_bins * channels || bias.len() != n_bins {
            return Err(KernelError::Shape(format!(
                "head {channels} -> {n_bins} bins: weight {} values, bias {}",
                weight.len(),
                bias.len()
            )));
        }
        let weight = PackedLhs::from_fn(n_bins, channels, |b, c| weight[b * channels + c]);
        Ok(Self { weight, bias: bias.to_vec() })
    }

    /// Depth per pixel of one image from its features `[channels, pixels]` and bin centres `[n_bins]`.
    ///
    /// # Shapes
    /// features `[channels, pixels]`, centres `[n_bins]` → `[pixels]`
    pub fn forward(&self, features: &[f32], pixels: usize, centers: &[f32]) -> Result<Vec<f32>, KernelError> {
        Ok(self.run(features, pixels, centers, false)?.0)
    }

    /// [`forward`](Self::forward) and the spread of each pixel's bin distribution,
    /// `σ = sqrt(Σ_b p_b (c_b − d)²)` with `d = Σ_b p_b c_b` (in the centres' unit), a per-pixel uncertainty.
    ///
    /// # Shapes
    /// features `[channels, pixels]`, centres `[n_bins]` → depth `[pixels]`, σ `[pixels]`
    pub fn forward_with_spread(
        &self,
        features: &[f32],
        pixels: usize,
        centers: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>), KernelError> {
        self.run(features, pixels, centers, true)
    }

    fn run(
        &self,
        features: &[f32],
        pixels: usize,
        centers: &[f32],
        spread: bool,
    ) -> Result<(Vec<f32>, Vec<f32>), KernelError> {
        let (n_bins, channels) = (self.weight.rows(), self.weight.depth());
        if features.len() != channels * pixels || centers.len() != n_bins {
            return Err(KernelError::Shape(format!(
                "head expects {channels}x{pixels} features and {n_bins} centres, got {} and {}",
                features.len(),
                centers.len()
            )));
        }
        let mut depth = vec![0f32; pixels];
        let mut sigma = vec![0f32; if spread { pixels } else { 0 }];
        // Without σ, every block gets an empty σ slice.
        let sigma_blocks: Vec<&mut [f32]> = if spread {
            sigma.chunks_mut(PIXELS).collect()
        } else {
            (0..pixels.div_ceil(PIXELS)).map(|_| &mut [][..]).collect()
        };
        depth.par_chunks_mut(PIXELS).zip(sigma_blocks).enumerate().for_each_init(
            || vec![0f32; self.weight.padded_rows() * PIXELS],
            |logits, (i, (out, sigma_out))| {
                let p0 = i * PIXELS;
                let width = out.len();
                let ncols = width.div_ceil(COL_ALIGN) * COL_ALIGN;
                // The last, partial block's padding columns get zero logits from the GEMM.
                gemm(&self.weight, &features[p0..], pixels, width, logits, ncols);
                let logits = &mut logits[..n_bins * ncols];
                pulp::Arch::new().dispatch(Mixture { head: self, logits, ncols, centers, out, sigma_out });
            },
        );
        Ok((depth, sigma))
    }

    /// Softmax over the bins of `logits` (`[n_bins][ncols]`, bias not yet added) and the centre mixture, into
    /// `out` (the block's first `out.len()` columns); the distribution's spread into `sigma_out` unless it is
    /// empty: the exponentials are kept in `logits` for a second pass over the probabilities (so σ does not lose
    /// digits to `E[c²] − d²`).
    #[inline(always)]
    fn mixture(&self, logits: &mut [f32], ncols: usize, centers: &[f32], out: &mut [f32], sigma_out: &mut [f32]) {
        let mut max = vec![f32::NEG_INFINITY; ncols];
        for (row, &b) in logits.chunks_exact(ncols).zip(&self.bias) {
            max.iter_mut().zip(row).for_each(|(m, &l)| *m = m.max(l + b));
        }
        let mut sum = vec![0f32; ncols];
        let mut weighted = vec![0f32; ncols];
        let keep = !sigma_out.is_empty();
        for ((row, &b), &c) in logits.chunks_exact_mut(ncols).zip(&self.bias).zip(centers) {
            for (((s, wsum), &m), l) in sum.iter_mut().zip(weighted.iter_mut()).zip(&max).zip(row.iter_mut()) {
                let e = exp_f32(*l + b - m);
                *s += e;
                *wsum += e * c;
                if keep {
                    *l = e;
                }
            }
        }
        // The mixture over the block's columns, in place of the weighted sums.
        weighted.iter_mut().zip(&sum).for_each(|(w, &s)| *w /= s);
        out.copy_from_slice(&weighted[..out.len()]);
        if !keep {
            return;
        }
        let depth = &weighted;
        let mut spread = vec![0f32; ncols];
        for (row, &c) in logits.chunks_exact(ncols).zip(centers) {
            for ((v, &e), &d) in spread.iter_mut().zip(row).zip(depth) {
                *v += e * (c - d) * (c - d);
            }
        }
        for ((o, &v), &s) in sigma_out.iter_mut().zip(&spread).zip(&sum) {
            *o = (v / s).sqrt();
        }
    }
}

/// [`BinHead::mixture`]'s arguments, run with the widest SIMD the CPU has (AVX-512 where present; the build's
/// baseline is AVX2).
struct Mixture<'a> {
    head: &'a BinHead,
    logits: &'a mut [f32],
    ncols: usize,
    centers: &'a [f32],
    out: &'a mut [f32],
    sigma_out: &'a mut [f32],
}

impl pulp::WithSimd for Mixture<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self { head, logits, ncols, centers, out, sigma_out } = self;
        head.mixture(logits, ncols, centers, out, sigma_out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_within_two_ulps_of_libm() {
        let mut x = -87.0f32;
        while x < 88.0 {
            let (got, want) = (exp_f32(x), x.exp());
            assert!((got - want).abs() <= 2.0 * f32::EPSILON * want, "exp({x}) = {got}, libm {want}");
            x += 0.013;
        }
        assert!(exp_f32(-200.0) < 1e-37 && exp_f32(-200.0) >= 0.0);
    }

    /// The power of two from the magic-number bits equals the one from the integer cast for every `n` the
    /// clamped input gives.
    #[test]
    fn the_power_of_two_from_bits_matches_the_cast() {
        for n in -126i32..=128 {
            let nf = n as f32;
            let biased = (nf + ROUND_MAGIC).to_bits().wrapping_sub(ROUND_MAGIC.to_bits()).wrapping_add(EXPONENT_BIAS);
            assert_eq!(biased, ((n + 127) as u32), "n = {n}");
        }
        for x in [-87.336_55f32, -87.0, -10.5, -1.0, -0.0, 0.0, 0.3, 1.0, 20.0, 88.0] {
            let n = (x * std::f32::consts::LOG2_E + 0.5).floor();
            let cast = f32::from_bits(((n as i32 + 127) as u32) << 23);
            let bits = f32::from_bits(
                (n + ROUND_MAGIC).to_bits().wrapping_sub(ROUND_MAGIC.to_bits()).wrapping_add(EXPONENT_BIAS) << 23,
            );
            assert_eq!(cast.to_bits(), bits.to_bits(), "x = {x}");
        }
    }

    /// A head whose logits are set by the bias alone (zero weights): every pixel gets the same distribution, so
    /// depth and σ have closed forms.
    #[test]
    fn spread_is_the_standard_deviation_of_the_bin_distribution() {
        let (n_bins, channels, pixels) = (4, 3, PIXELS + 5); // a full block and a partial one
        let weight = vec![0f32; n_bins * channels];
        // p ∝ exp(bias) = [1, 2, 3, 4] / 10
        let bias: Vec<f32> = [1f32, 2.0, 3.0, 4.0].iter().map(|p| p.ln()).collect();
        let centers = [1f32, 2.0, 4.0, 8.0];
        let head = BinHead::new(n_bins, channels, &weight, &bias).unwrap();
        let features: Vec<f32> = (0..channels * pixels).map(|i| (i % 7) as f32 - 3.0).collect();
        let (depth, sigma) = head.forward_with_spread(&features, pixels, &centers).unwrap();
        // d = (1·1 + 2·2 + 3·4 + 4·8) / 10 = 4.9; σ² = (1·3.9² + 2·2.9² + 3·0.9² + 4·3.1²) / 10 = 7.29
        let (want_d, want_sigma) = (4.9f32, 7.29f32.sqrt());
        assert_eq!(depth.len(), pixels);
        assert_eq!(sigma.len(), pixels);
        for (&d, &s) in depth.iter().zip(&sigma) {
            assert!((d - want_d).abs() <= 2e-6 * want_d, "depth {d}, want {want_d}");
            assert!((s - want_sigma).abs() <= 4e-6 * want_sigma, "sigma {s}, want {want_sigma}");
        }
        assert_eq!(head.forward(&features, pixels, &centers).unwrap(), depth);
    }

    #[test]
    fn one_certain_bin_has_no_spread_to_speak_of() {
        let bias = [0f32, 200.0, 0.0];
        let head = BinHead::new(3, 1, &[0.0; 3], &bias).unwrap();
        let (depth, sigma) = head.forward_with_spread(&[0.5; 10], 10, &[1.0, 3.0, 9.0]).unwrap();
        assert!(depth.iter().all(|&d| d == 3.0), "{depth:?}");
        // The other bins keep exp(-87) ≈ 1e-38 of the mass.
        assert!(sigma.iter().all(|&s| (0.0..1e-15).contains(&s)), "{sigma:?}");
    }
}
