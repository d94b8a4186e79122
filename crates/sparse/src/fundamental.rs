//! Robust fundamental matrix estimation: the 7-point solver inside LMedS (the reference's `cv2.FM_LMEDS`) or
//! RANSAC with a pixel threshold, scored with OpenCV's error, the larger of the two squared point-to-epipolar-line
//! distances. Convention: `x2ᵀ F x1 = 0` for matched points `x1` (first image) and `x2` (second image).

use uwdepth_core::rng::SplitMix64;

use crate::linalg::{eigenvectors_ascending, gram};

/// Points of the minimal solver.
const SAMPLE: usize = 7;
/// Confidence of both estimators (OpenCV's default).
pub const CONFIDENCE: f64 = 0.99;
/// Largest number of samples drawn (OpenCV's default).
pub const MAX_ITERATIONS: usize = 1000;
/// Outlier share LMedS plans its sample count for (OpenCV's).
const LMEDS_OUTLIER_RATIO: f64 = 0.45;
/// RANSAC's default inlier threshold (pixels).
pub const DEFAULT_RANSAC_THRESHOLD_PX: f64 = 3.0;

/// Which robust estimator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Least median of squares: inliers are within 2.5 robust standard deviations of the best model.
    LMedS,
    /// RANSAC with an inlier threshold in pixels.
    Ransac {
        /// Largest epipolar distance of an inlier (pixels).
        threshold_px: f64,
    },
}

/// A fundamental matrix (row-major) and which matches agree with it.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// `F`, row-major, `x2ᵀ F x1 = 0`.
    pub f: [f64; 9],
    /// One flag per input match.
    pub inliers: Vec<bool>,
}

impl Estimate {
    /// Number of inliers.
    pub fn inlier_count(&self) -> usize {
        self.inliers.iter().filter(|&&b| b).count()
    }
}

/// OpenCV's error of a match under `f`: the larger squared distance of each point to its epipolar line.
pub fn epipolar_error2(f: &[f64; 9], p1: (f64, f64), p2: (f64, f64)) -> f64 {
    let (a2, b2, c2) =
        (f[0] * p1.0 + f[1] * p1.1 + f[2], f[3] * p1.0 + f[4] * p1.1 + f[5], f[6] * p1.0 + f[7] * p1.1 + f[8]);
    let d2 = p2.0 * a2 + p2.1 * b2 + c2;
    let (a1, b1, c1) =
        (f[0] * p2.0 + f[3] * p2.1 + f[6], f[1] * p2.0 + f[4] * p2.1 + f[7], f[2] * p2.0 + f[5] * p2.1 + f[8]);
    let d1 = p1.0 * a1 + p1.1 * b1 + c1;
    let s2 = a2 * a2 + b2 * b2;
    let s1 = a1 * a1 + b1 * b1;
    if s1 <= 0.0 || s2 <= 0.0 {
        return f64::INFINITY;
    }
    (d1 * d1 / s1).max(d2 * d2 / s2)
}

/// Estimates `F` from matched points (`p1[i]` ↔ `p2[i]`); `None` with fewer than 8 matches or when every sample
/// is degenerate. Sampling is seeded, so the result is deterministic.
pub fn estimate(p1: &[(f64, f64)], p2: &[(f64, f64)], method: Method, seed: u64) -> Option<Estimate> {
    let n = p1.len().min(p2.len());
    if n < SAMPLE + 1 {
        return None;
    }
    let (t1, q1) = normalise(&p1[..n]);
    let (t2, q2) = normalise(&p2[..n]);
    let mut rng = SplitMix64::new(seed);
    let iterations = match method {
        Method::LMedS => sample_count(1.0 - LMEDS_OUTLIER_RATIO),
        Method::Ransac { .. } => MAX_ITERATIONS,
    };
    let mut errors = vec![0.0; n];
    let mut best: Option<([f64; 9], f64)> = None;
    let mut planned = iterations;
    let mut k = 0;
    while k < planned {
        k += 1;
        let idx = rng.sample_indices(n, SAMPLE);
        let s1: [(f64, f64); SAMPLE] = std::array::from_fn(|i| q1[idx[i]]);
        let s2: [(f64, f64); SAMPLE] = std::array::from_fn(|i| q2[idx[i]]);
        for fn_ in seven_point(&s1, &s2) {
            let f = denormalise(&fn_, &t1, &t2);
            for (i, e) in errors.iter_mut().enumerate() {
                *e = epipolar_error2(&f, p1[i], p2[i]);
            }
            let score = match method {
                Method::LMedS => median(&mut errors),
                Method::Ransac { threshold_px } => {
                    -(errors.iter().filter(|&&e| e <= threshold_px * threshold_px).count() as f64)
                }
            };
            if best.is_none_or(|(_, s)| score < s) {
                best = Some((f, score));
                if let Method::Ransac { .. } = method {
                    let inlier_share = -score / n as f64;
                    planned = planned.min(sample_count(inlier_share).max(k));
                }
            }
        }
    }
    let (f, score) = best?;
    let threshold2 = match method {
        Method::LMedS => {
            let sigma = (2.5 * 1.4826 * (1.0 + 5.0 / (n - SAMPLE) as f64) * score.sqrt()).max(0.001);
            sigma * sigma
        }
        Method::Ransac { threshold_px } => threshold_px * threshold_px,
    };
    let mut inliers: Vec<bool> = (0..n).map(|i| epipolar_error2(&f, p1[i], p2[i]) <= threshold2).collect();
    let mut f = f;
    if let Method::Ransac { .. } = method {
        // Local optimisation: refit on the inliers by the 8-point method while that gains inliers.
        for _ in 0..REFIT_ROUNDS {
            let chosen: Vec<usize> = (0..n).filter(|&i| inliers[i]).collect();
            let Some(refit) = eight_point(
                &chosen.iter().map(|&i| q1[i]).collect::<Vec<_>>(),
                &chosen.iter().map(|&i| q2[i]).collect::<Vec<_>>(),
            ) else {
                break;
            };
            let refit = denormalise(&refit, &t1, &t2);
            let again: Vec<bool> = (0..n).map(|i| epipolar_error2(&refit, p1[i], p2[i]) <= threshold2).collect();
            if again.iter().filter(|&&b| b).count() <= chosen.len() {
                break;
            }
            f = refit;
            inliers = again;
        }
    }
    Some(Estimate { f, inliers })
}

/// Rounds of RANSAC's final 8-point refit.
const REFIT_ROUNDS: usize = 5;

/// The normalised 8-point least-squares fit with rank 2 enforced, from at least 8 normalised matches.
fn eight_point(q1: &[(f64, f64)], q2: &[(f64, f64)]) -> Option<[f64; 9]> {
    if q1.len() < 8 {
        return None;
    }
    let ata = gram(q1.iter().zip(q2).map(|(&a, &b)| epipolar_row(a, b)));
    let f = *eigenvectors_ascending(ata).first()?;
    // Rank 2: F (I - v vᵀ) with v the right singular vector of the smallest singular value.
    let ft = transpose(&f);
    let ftf = mat_mul(&ft, &f);
    let m: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| ftf[i * 3 + j]));
    let v = *eigenvectors_ascending(m).first()?;
    let projector: [f64; 9] =
        std::array::from_fn(|idx| f64::from(u8::from(idx / 3 == idx % 3)) - v[idx / 3] * v[idx % 3]);
    Some(mat_mul(&f, &projector))
}

/// Samples needed to draw one all-inlier 7-point sample with [`CONFIDENCE`] at this inlier share.
fn sample_count(inlier_share: f64) -> usize {
    let good = inlier_share.clamp(0.0, 1.0).powi(SAMPLE as i32);
    if good <= 0.0 {
        return MAX_ITERATIONS;
    }
    if good >= 1.0 {
        return 1;
    }
    let n = (1.0 - CONFIDENCE).ln() / (1.0 - good).ln();
    (n.ceil() as usize).clamp(1, MAX_ITERATIONS)
}

fn median(values: &mut [f64]) -> f64 {
    let mid = values.len() / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// Hartley normalisation: centroid to the origin, mean distance √2. Returns the transform and the points.
fn normalise(points: &[(f64, f64)]) -> ([f64; 9], Vec<(f64, f64)>) {
    let n = points.len() as f64;
    let (cx, cy) = points.iter().fold((0.0, 0.0), |(x, y), p| (x + p.0, y + p.1));
    let (cx, cy) = (cx / n, cy / n);
    let mean = points.iter().map(|p| ((p.0 - cx).powi(2) + (p.1 - cy).powi(2)).sqrt()).sum::<f64>() / n;
    let s = if mean > 0.0 { std::f64::consts::SQRT_2 / mean } else { 1.0 };
    let t = [s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0];
    (t, points.iter().map(|p| (s * (p.0 - cx), s * (p.1 - cy))).collect())
}

fn mat_mul(a: &[f64; 9], b: &[f64; 9]) -> [f64; 9] {
    std::array::from_fn(|k| {
        let (r, c) = (k / 3, k % 3);
        (0..3).map(|i| a[r * 3 + i] * b[i * 3 + c]).sum()
    })
}

fn transpose(a: &[f64; 9]) -> [f64; 9] {
    std::array::from_fn(|k| a[(k % 3) * 3 + k / 3])
}

/// `F = T2ᵀ · Fn · T1`, scaled to unit Frobenius norm.
fn denormalise(fn_: &[f64; 9], t1: &[f64; 9], t2: &[f64; 9]) -> [f64; 9] {
    let f = mat_mul(&transpose(t2), &mat_mul(fn_, t1));
    let norm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm > 0.0 { f.map(|v| v / norm) } else { f }
}

/// The row of the epipolar system `x2ᵀ F x1 = 0` for one match, over F's entries in row-major order.
fn epipolar_row((x1, y1): (f64, f64), (x2, y2): (f64, f64)) -> [f64; 9] {
    [x2 * x1, x2 * y1, x2, y2 * x1, y2 * y1, y2, x1, y1, 1.0]
}

fn det3(m: &[f64; 9]) -> f64 {
    m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) + m[2] * (m[3] * m[7] - m[4] * m[6])
}

/// The 7-point algorithm: the two-dimensional null space of the 7x9 epipolar system and the real roots of
/// `det(α F1 + (1 − α) F2) = 0` (one to three solutions).
fn seven_point(p1: &[(f64, f64); SAMPLE], p2: &[(f64, f64); SAMPLE]) -> Vec<[f64; 9]> {
    let null_space = eigenvectors_ascending(gram((0..SAMPLE).map(|i| epipolar_row(p1[i], p2[i]))));
    let (f1, f2) = (null_space[0], null_space[1]);
    let at = |a: f64| -> f64 { det3(&std::array::from_fn(|i| a * f1[i] + (1.0 - a) * f2[i])) };
    // det is a cubic in α: fit it exactly from four values.
    let (d0, d1, dm1, d2) = (at(0.0), at(1.0), at(-1.0), at(2.0));
    let c0 = d0;
    let c2 = (d1 + dm1) / 2.0 - d0;
    let c3 = (d2 - 2.0 * d1 + d0 - 2.0 * c2) / 6.0;
    let c1 = d1 - d0 - c2 - c3;
    let mut solutions = Vec::new();
    for a in cubic_roots(c3, c2, c1, c0) {
        let f: [f64; 9] = std::array::from_fn(|i| a * f1[i] + (1.0 - a) * f2[i]);
        if f.iter().all(|v| v.is_finite()) && f.iter().any(|v| *v != 0.0) {
            solutions.push(f);
        }
    }
    solutions
}

/// Real roots of `a x³ + b x² + c x + d` (degrading to lower degrees when leading coefficients vanish).
fn cubic_roots(a: f64, b: f64, c: f64, d: f64) -> Vec<f64> {
    let scale = a.abs().max(b.abs()).max(c.abs()).max(d.abs());
    if scale == 0.0 {
        return Vec::new();
    }
    if a.abs() < 1e-12 * scale {
        if b.abs() < 1e-12 * scale {
            return if c != 0.0 { vec![-d / c] } else { Vec::new() };
        }
        let disc = c * c - 4.0 * b * d;
        if disc < 0.0 {
            return Vec::new();
        }
        let q = -0.5 * (c + c.signum() * disc.sqrt());
        let mut roots = vec![q / b];
        if q != 0.0 {
            roots.push(d / q);
        }
        return roots;
    }
    let (b, c, d) = (b / a, c / a, d / a);
    let q = (b * b - 3.0 * c) / 9.0;
    let r = (2.0 * b * b * b - 9.0 * b * c + 27.0 * d) / 54.0;
    if r * r < q * q * q {
        let theta = (r / (q * q * q).sqrt()).clamp(-1.0, 1.0).acos();
        let m = -2.0 * q.sqrt();
        (0..3).map(|k| m * ((theta + std::f64::consts::TAU * k as f64) / 3.0).cos() - b / 3.0).collect()
    } else {
        let s = -r.signum() * (r.abs() + (r * r - q * q * q).sqrt()).cbrt();
        let t = if s != 0.0 { q / s } else { 0.0 };
        vec![s + t - b / 3.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Matches of random 3-D points seen by two cameras (the second moved and turned), plus outliers.
    type Matches = (Vec<(f64, f64)>, Vec<(f64, f64)>);

    fn scene(n_inliers: usize, n_outliers: usize) -> Matches {
        let mut rng = SplitMix64::new(3);
        let (f, cx, cy) = (500.0, 320.0, 240.0);
        let (yaw, tx, tz) = (0.05f64, 0.3, 0.1);
        let (mut p1, mut p2) = (Vec::new(), Vec::new());
        for _ in 0..n_inliers {
            let (x, y, z) = (rng.next_f64() * 4.0 - 2.0, rng.next_f64() * 3.0 - 1.5, 3.0 + rng.next_f64() * 5.0);
            p1.push((f * x / z + cx, f * y / z + cy));
            let (x2, z2) = (yaw.cos() * x + yaw.sin() * z - tx, -yaw.sin() * x + yaw.cos() * z - tz);
            p2.push((f * x2 / z2 + cx, f * y / z2 + cy));
        }
        for _ in 0..n_outliers {
            p1.push((rng.next_f64() * 640.0, rng.next_f64() * 480.0));
            p2.push((rng.next_f64() * 640.0, rng.next_f64() * 480.0));
        }
        (p1, p2)
    }

    #[test]
    fn both_estimators_separate_inliers_from_outliers() {
        let (p1, p2) = scene(200, 60);
        for method in [Method::LMedS, Method::Ransac { threshold_px: 1.0 }] {
            let est = estimate(&p1, &p2, method, 0).unwrap();
            let true_in = est.inliers[..200].iter().filter(|&&b| b).count();
            let false_in = est.inliers[200..].iter().filter(|&&b| b).count();
            assert!(true_in >= 198, "{method:?}: {true_in} of 200 inliers found");
            assert!(false_in <= 6, "{method:?}: {false_in} outliers accepted");
            for i in 0..200 {
                assert!(epipolar_error2(&est.f, p1[i], p2[i]) < 1e-2, "{method:?}: exact matches fit");
            }
        }
        assert!(estimate(&p1[..7], &p2[..7], Method::LMedS, 0).is_none(), "fewer than 8 matches");
    }

    #[test]
    fn degenerate_geometry_is_handled_without_a_panic() {
        // No motion (every match maps a point to itself), and all points on one line.
        let still: Vec<(f64, f64)> = (0..50).map(|i| (10.0 + 7.0 * i as f64, 20.0 + 3.0 * (i % 7) as f64)).collect();
        let line: Vec<(f64, f64)> = (0..50).map(|i| (5.0 * i as f64, 2.0 * i as f64)).collect();
        let shifted: Vec<(f64, f64)> = line.iter().map(|p| (p.0 + 3.0, p.1)).collect();
        let same = vec![(100.0, 100.0); 30];
        for (a, b) in [(&still, &still), (&line, &shifted), (&same, &same)] {
            for method in [Method::LMedS, Method::Ransac { threshold_px: 3.0 }] {
                if let Some(est) = estimate(a, b, method, 1) {
                    assert_eq!(est.inliers.len(), a.len());
                    assert!(est.f.iter().all(|v| v.is_finite()), "{method:?}: a finite F or none");
                }
            }
        }
    }

    #[test]
    fn cubic_roots_are_roots() {
        for (a, b, c, d) in [(1.0, -6.0, 11.0, -6.0), (2.0, 0.0, 0.0, -16.0), (0.0, 1.0, -3.0, 2.0)] {
            let roots = cubic_roots(a, b, c, d);
            assert!(!roots.is_empty());
            for x in roots {
                assert!((a * x * x * x + b * x * x + c * x + d).abs() < 1e-9, "{x}");
            }
        }
        assert_eq!(cubic_roots(1.0, -6.0, 11.0, -6.0).len(), 3);
    }
}
