//! The bin head (forward and backward) and the resize (forward and backward) against plain implementations in
//! f64, on random shapes.

use uwdepth_kernels::head_train::BinHeadTrain;
use uwdepth_kernels::resize::resize_bilinear_aligned_backward;
use uwdepth_kernels::{BinHead, resize_bilinear_aligned};

mod common;

use common::Lcg;

#[test]
fn head_matches_conv_softmax_and_mixture() {
    let mut rng = Lcg(5);
    // (bins, channels, pixels): partial blocks, one pixel, more than one block, the model's 80 bins x 48.
    for (bins, channels, pixels) in [(1, 1, 1), (3, 5, 37), (80, 48, 700), (17, 9, 256), (80, 48, 2 * 256 + 31)] {
        let weight = rng.scaled(bins * channels, 1.0);
        let bias = rng.scaled(bins, 1.0);
        let features = rng.scaled(channels * pixels, 4.0);
        let centers: Vec<f32> = (0..bins).map(|b| 0.1 + b as f32 * 0.05).collect();
        let head = BinHead::new(bins, channels, &weight, &bias).unwrap();
        let got = head.forward(&features, pixels, &centers).unwrap();
        for p in 0..pixels {
            let logits: Vec<f64> = (0..bins)
                .map(|b| {
                    f64::from(bias[b])
                        + (0..channels)
                            .map(|c| f64::from(weight[b * channels + c]) * f64::from(features[c * pixels + p]))
                            .sum::<f64>()
                })
                .collect();
            let max = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = logits.iter().map(|l| (l - max).exp()).collect();
            let s: f64 = e.iter().sum();
            let want: f64 = e.iter().zip(&centers).map(|(e, &c)| e / s * f64::from(c)).sum();
            // f32 logits carry an error of a few ulps of their terms' magnitude; the mixture inherits it times the
            // centres' spread.
            let magnitude = (0..bins)
                .map(|b| {
                    (0..channels)
                        .map(|c| f64::from((weight[b * channels + c] * features[c * pixels + p]).abs()))
                        .sum::<f64>()
                        + f64::from(bias[b].abs())
                })
                .fold(0.0, f64::max);
            let spread = f64::from(centers[bins - 1]);
            let tol = 8.0 * f64::from(f32::EPSILON) * (magnitude * spread + want.abs());
            let err = (f64::from(got[p]) - want).abs();
            assert!(err <= tol, "{bins}x{channels}x{pixels} pixel {p}: {} vs {want}", got[p]);
        }
    }
    assert!(BinHead::new(2, 3, &[0.0; 5], &[0.0; 2]).is_err());
    let head = BinHead::new(2, 3, &[0.0; 6], &[0.0; 2]).unwrap();
    assert!(head.forward(&[0.0; 7], 2, &[0.0; 2]).is_err());
}

#[test]
fn resize_matches_align_corners_bilinear() {
    let mut rng = Lcg(9);
    for (planes, ih, iw, oh, ow) in
        [(1, 1, 1, 4, 5), (2, 17, 22, 15, 20), (3, 15, 20, 30, 40), (1, 5, 7, 5, 7), (2, 9, 4, 3, 11)]
    {
        let src = rng.scaled(planes * ih * iw, 3.0);
        let got = resize_bilinear_aligned(&src, planes, (ih, iw), (oh, ow)).unwrap();
        let axis = |i: usize, n_in: usize, n_out: usize| {
            let s = if n_out > 1 { i as f64 * (n_in - 1) as f64 / (n_out - 1) as f64 } else { 0.0 };
            let i0 = (s.floor() as usize).min(n_in - 1);
            (i0, (i0 + 1).min(n_in - 1), s - i0 as f64)
        };
        for p in 0..planes {
            for y in 0..oh {
                let (r0, r1, ly) = axis(y, ih, oh);
                for x in 0..ow {
                    let (c0, c1, lx) = axis(x, iw, ow);
                    let v = |r: usize, c: usize| f64::from(src[(p * ih + r) * iw + c]);
                    let want = (1.0 - ly) * ((1.0 - lx) * v(r0, c0) + lx * v(r0, c1))
                        + ly * ((1.0 - lx) * v(r1, c0) + lx * v(r1, c1));
                    let g = f64::from(got[(p * oh + y) * ow + x]);
                    assert!((g - want).abs() <= 1e-5, "{ih}x{iw} -> {oh}x{ow} [{p},{y},{x}]: {g} vs {want}");
                }
            }
        }
    }
}

#[test]
fn resize_backward_is_the_transposed_map() {
    let mut rng = Lcg(10);
    let axis = |i: usize, n_in: usize, n_out: usize| {
        let s = if n_out > 1 { i as f64 * (n_in - 1) as f64 / (n_out - 1) as f64 } else { 0.0 };
        let i0 = (s.floor() as usize).min(n_in - 1);
        (i0, (i0 + 1).min(n_in - 1), s - i0 as f64)
    };
    for (planes, ih, iw, oh, ow) in [
        (1, 1, 1, 4, 5),
        (2, 17, 22, 15, 20),
        (3, 15, 20, 30, 40),
        (1, 5, 7, 5, 7),
        (4, 9, 4, 3, 11),
        (2, 60, 80, 120, 160),
    ] {
        let grad = rng.scaled(planes * oh * ow, 2.0);
        let got = resize_bilinear_aligned_backward(&grad, planes, (ih, iw), (oh, ow)).unwrap();
        // Each output gradient value scattered to its four source pixels, in f64.
        let mut want = vec![0f64; planes * ih * iw];
        for p in 0..planes {
            for y in 0..oh {
                let (r0, r1, ly) = axis(y, ih, oh);
                for x in 0..ow {
                    let (c0, c1, lx) = axis(x, iw, ow);
                    let g = f64::from(grad[(p * oh + y) * ow + x]);
                    want[(p * ih + r0) * iw + c0] += (1.0 - ly) * (1.0 - lx) * g;
                    want[(p * ih + r0) * iw + c1] += (1.0 - ly) * lx * g;
                    want[(p * ih + r1) * iw + c0] += ly * (1.0 - lx) * g;
                    want[(p * ih + r1) * iw + c1] += ly * lx * g;
                }
            }
        }
        // The kernel's weights are PyTorch's f32 ones (source positions up to ~4e-6 off at 60 rows).
        assert_eq!(got.len(), want.len());
        for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
            assert!((f64::from(g) - w).abs() <= 1e-4 * (1.0 + w.abs()), "{ih}x{iw} <- {oh}x{ow} [{i}]: {g} vs {w}");
        }
        // The adjoint identity <R x, g> = <x, R^T g> with the forward kernel.
        let x = rng.vec(planes * ih * iw);
        let rx = resize_bilinear_aligned(&x, planes, (ih, iw), (oh, ow)).unwrap();
        let lhs: f64 = rx.iter().zip(&grad).map(|(&a, &b)| f64::from(a) * f64::from(b)).sum();
        let rhs: f64 = x.iter().zip(&got).map(|(&a, &b)| f64::from(a) * f64::from(b)).sum();
        assert!((lhs - rhs).abs() <= 1e-4 * (1.0 + lhs.abs()), "adjoint {lhs} vs {rhs}");
    }
    assert!(resize_bilinear_aligned_backward(&[0.0; 5], 1, (2, 2), (2, 3)).is_err());
}

#[test]
fn head_backward_matches_the_analytic_gradients() {
    let mut rng = Lcg(6);
    for (bins, channels, pixels) in [(1, 1, 1), (3, 5, 37), (80, 48, 2 * 256 + 31), (17, 40, 256)] {
        let weight = rng.scaled(bins * channels, 1.0);
        let bias = rng.scaled(bins, 1.0);
        let features = rng.scaled(channels * pixels, 2.0);
        let centers: Vec<f32> = (0..bins).map(|b| 0.1 + b as f32 * 0.05).collect();
        let grad = rng.vec(pixels);
        let head = BinHeadTrain::new(bins, channels, &weight, &bias).unwrap();
        let got = head.backward(&features, pixels, &centers, &grad).unwrap();
        let (mut d_feat, mut d_w) = (vec![0f64; channels * pixels], vec![0f64; bins * channels]);
        let (mut d_b, mut d_c) = (vec![0f64; bins], vec![0f64; bins]);
        for p in 0..pixels {
            let f = |c: usize| f64::from(features[c * pixels + p]);
            let logits: Vec<f64> = (0..bins)
                .map(|b| {
                    f64::from(bias[b]) + (0..channels).map(|c| f64::from(weight[b * channels + c]) * f(c)).sum::<f64>()
                })
                .collect();
            let max = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = logits.iter().map(|l| (l - max).exp()).collect();
            let s: f64 = e.iter().sum();
            let depth: f64 = e.iter().zip(&centers).map(|(e, &c)| e / s * f64::from(c)).sum();
            let g = f64::from(grad[p]);
            for b in 0..bins {
                let prob = e[b] / s;
                let dl = g * prob * (f64::from(centers[b]) - depth);
                d_c[b] += g * prob;
                d_b[b] += dl;
                for c in 0..channels {
                    d_w[b * channels + c] += dl * f(c);
                    d_feat[c * pixels + p] += dl * f64::from(weight[b * channels + c]);
                }
            }
        }
        let case = format!("{bins}x{channels}x{pixels}");
        for (what, got, want) in [
            ("features", &got.features, &d_feat),
            ("weight", &got.weight, &d_w),
            ("bias", &got.bias, &d_b),
            ("centres", &got.centers, &d_c),
        ] {
            assert_eq!(got.len(), want.len(), "{case} {what}");
            let scale = want.iter().fold(1e-3f64, |m, v| m.max(v.abs()));
            for (i, (&g, &w)) in got.iter().zip(want.iter()).enumerate() {
                assert!((f64::from(g) - w).abs() <= 1e-5 * scale, "{case} {what}[{i}]: {g} vs {w}");
            }
        }
    }
    let head = BinHeadTrain::new(2, 3, &[0.0; 6], &[0.0; 2]).unwrap();
    assert!(head.backward(&[0.0; 6], 2, &[0.0; 2], &[0.0; 3]).is_err());
}
