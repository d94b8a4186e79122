//! The 3x3 and 1x1 convolutions' gradients against plain f64 sums, on random shapes (odd sizes, batch > 1,
//! several input tensors, images taller than one block of the weight gradient).

use uwdepth_kernels::conv_grad::{bias_grad, conv1x1_weight_grad, conv3x3_weight_grad, input_grad_weights};
use uwdepth_kernels::{Activation, Planes, Winograd2x2Conv3x3, WinogradConv3x3};

mod common;

use common::Lcg;

/// `(batch, height, width, channels per input, c_out)`.
type Case = (usize, usize, usize, Vec<usize>, usize);

fn cases(rng: &mut Lcg) -> Vec<Case> {
    let mut cases: Vec<Case> = vec![
        (1, 1, 1, vec![1], 1),
        (2, 5, 7, vec![3, 2], 9),
        (3, 9, 300, vec![2, 1, 2], 4), // 3 rows per block: a short last block
        (1, 4, 700, vec![3], 2),       // one row per block
        (2, 15, 20, vec![33], 17),     // more channels than one column block
    ];
    for _ in 0..3 {
        let inputs = (0..1 + rng.below(3)).map(|_| 1 + rng.below(6)).collect();
        cases.push((1 + rng.below(3), 1 + rng.below(13), 1 + rng.below(29), inputs, 1 + rng.below(11)));
    }
    cases
}

/// The channel planes of image `b` of the concatenation of `inputs`.
fn planes(inputs: &[(Vec<f32>, usize)], b: usize, plane: usize) -> Vec<&[f32]> {
    inputs.iter().flat_map(|(data, ch)| (0..*ch).map(move |c| &data[(b * ch + c) * plane..][..plane])).collect()
}

/// `X[c][y + ky - 1][x + kx - 1]`, zero outside the image.
fn tap(p: &[f32], h: usize, w: usize, y: usize, x: usize, ky: usize, kx: usize) -> f64 {
    let (iy, ix) = (y + ky, x + kx);
    if iy >= 1 && iy <= h && ix >= 1 && ix <= w { f64::from(p[(iy - 1) * w + ix - 1]) } else { 0.0 }
}

fn assert_close(got: &[f32], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (f64::from(g) - w).abs();
        assert!(err <= 2e-5 * scale, "{what}[{i}]: {g} vs {w} (scale {scale})");
    }
}

#[test]
fn weight_and_bias_gradients_match_plain_sums() {
    let mut rng = Lcg(5);
    for (batch, h, w, channels, c_out) in cases(&mut rng) {
        let plane = h * w;
        let inputs: Vec<(Vec<f32>, usize)> = channels.iter().map(|&c| (rng.vec(batch * c * plane), c)).collect();
        let c_in: usize = channels.iter().sum();
        let grad = rng.vec(batch * c_out * plane);
        let views: Vec<Planes<'_>> = inputs.iter().map(|(d, c)| Planes { data: d, channels: *c }).collect();
        let got = conv3x3_weight_grad(&views, &grad, c_out, batch, h, w).unwrap();
        let mut want = vec![0f64; c_out * c_in * 9];
        let mut want_bias = vec![0f64; c_out];
        for b in 0..batch {
            let ps = planes(&inputs, b, plane);
            for o in 0..c_out {
                let g = &grad[(b * c_out + o) * plane..][..plane];
                want_bias[o] += g.iter().map(|&v| f64::from(v)).sum::<f64>();
                for (c, p) in ps.iter().enumerate() {
                    for t in 0..9 {
                        let mut acc = 0.0;
                        for y in 0..h {
                            for x in 0..w {
                                acc += f64::from(g[y * w + x]) * tap(p, h, w, y, x, t / 3, t % 3);
                            }
                        }
                        want[(o * c_in + c) * 9 + t] += acc;
                    }
                }
            }
        }
        let case = format!("weight grad {batch}x{channels:?}x{h}x{w} -> {c_out}");
        assert_close(&got, &want, &case);
        assert_close(&bias_grad(&grad, c_out, batch, plane).unwrap(), &want_bias, "bias grad");
    }
}

#[test]
fn input_gradient_is_the_flipped_convolution() {
    let mut rng = Lcg(9);
    for (batch, h, w, channels, c_out) in cases(&mut rng) {
        let plane = h * w;
        let c_in: usize = channels.iter().sum();
        let weight = rng.vec(c_out * c_in * 9);
        let grad = rng.vec(batch * c_out * plane);
        // dX[c][y][x] = Σ_o Σ_taps dY[o][y - ky + 1][x - kx + 1] · w[o][c][ky][kx]
        let mut want = vec![0f64; batch * c_in * plane];
        for b in 0..batch {
            for c in 0..c_in {
                for y in 0..h {
                    for x in 0..w {
                        let mut acc = 0.0;
                        for o in 0..c_out {
                            let g = &grad[(b * c_out + o) * plane..][..plane];
                            for t in 0..9 {
                                // output (y', x') = (y - ky + 1, x - kx + 1) reads input (y, x) through tap t.
                                let (ky, kx) = (t / 3, t % 3);
                                let (oy, ox) = (y + 1, x + 1);
                                if oy >= ky && ox >= kx && oy - ky < h && ox - kx < w {
                                    let wv = f64::from(weight[(o * c_in + c) * 9 + t]);
                                    acc += f64::from(g[(oy - ky) * w + ox - kx]) * wv;
                                }
                            }
                        }
                        want[(b * c_in + c) * plane + y * w + x] = acc;
                    }
                }
            }
        }
        let flipped = input_grad_weights(&weight, c_in, c_out).unwrap();
        let zero_bias = vec![0f32; c_in];
        let src = [Planes { data: &grad, channels: c_out }];
        let wino = WinogradConv3x3::new(c_out, c_in, &flipped, &zero_bias).unwrap();
        let case = format!("input grad {batch}x{c_in}x{h}x{w} <- {c_out}");
        assert_close(&wino.forward(&src, batch, h, w, Activation::Identity).unwrap(), &want, &case);
        let wino2x2 = Winograd2x2Conv3x3::new(c_out, c_in, &flipped, &zero_bias).unwrap();
        assert_close(&wino2x2.forward(&src, batch, h, w, Activation::Identity).unwrap(), &want, &case);
    }
}

#[test]
fn the_1x1_weight_gradient_matches_plain_sums() {
    let mut rng = Lcg(11);
    // (batch, plane, c_in, c_out): one pixel, planes of several blocks with a short last one, more input
    // channels than one column block, and random ones.
    let mut cases = vec![(1, 1, 1, 1), (2, 2500, 3, 5), (3, 1030, 40, 9), (1, 77, 70, 33)];
    for _ in 0..3 {
        cases.push((1 + rng.below(3), 1 + rng.below(2100), 1 + rng.below(37), 1 + rng.below(19)));
    }
    for (batch, plane, c_in, c_out) in cases {
        let x = rng.vec(batch * c_in * plane);
        let grad = rng.vec(batch * c_out * plane);
        let mut want = vec![0f64; c_out * c_in];
        for b in 0..batch {
            for o in 0..c_out {
                let g = &grad[(b * c_out + o) * plane..][..plane];
                for c in 0..c_in {
                    let xc = &x[(b * c_in + c) * plane..][..plane];
                    want[o * c_in + c] += g.iter().zip(xc).map(|(&a, &v)| f64::from(a) * f64::from(v)).sum::<f64>();
                }
            }
        }
        let got = conv1x1_weight_grad(&x, &grad, (c_in, c_out), batch, plane).unwrap();
        assert_close(&got, &want, &format!("1x1 weight grad {batch}x{c_in}x{plane} -> {c_out}"));
    }
    assert!(conv1x1_weight_grad(&[0.0; 6], &[0.0; 4], (3, 2), 1, 2).is_ok());
    assert!(conv1x1_weight_grad(&[0.0; 6], &[0.0; 5], (3, 2), 1, 2).is_err());
    assert!(conv1x1_weight_grad(&[], &[], (0, 2), 1, 2).is_err());
}

#[test]
fn mismatched_shapes_are_errors() {
    let x = vec![0f32; 2 * 3 * 4 * 5];
    let views = [Planes { data: &x, channels: 3 }];
    assert!(conv3x3_weight_grad(&views, &[0.0; 10], 2, 2, 4, 5).is_err());
    assert!(conv3x3_weight_grad(&views, &x, 3, 1, 4, 5).is_err());
    assert!(input_grad_weights(&[0.0; 17], 1, 2).is_err());
    assert!(bias_grad(&[0.0; 7], 2, 1, 4).is_err());
}
