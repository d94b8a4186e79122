//! MobileNetV2's fused blocks against plain convolutions in f64, on random shapes (odd sizes, strides 1 and 2,
//! batch > 1, with and without expansion and residual).

use uwdepth_kernels::mobilenet::{Depthwise, InvertedResidual, Pointwise, Stem};

mod common;

use common::Lcg;

/// Plain convolution in f64: `[batch, c_in, h, w]`, weight `[c_out, c_in / groups, k, k]`, padding (k-1)/2.
#[allow(clippy::too_many_arguments)]
fn conv(
    x: &[f64],
    (batch, c_in, h, w): (usize, usize, usize, usize),
    weight: &[f32],
    bias: &[f32],
    k: usize,
    stride: usize,
    groups: usize,
) -> (Vec<f64>, usize, usize) {
    let c_out = bias.len();
    let pad = (k - 1) / 2;
    let (ho, wo) = ((h + 2 * pad - k) / stride + 1, (w + 2 * pad - k) / stride + 1);
    let (cpg_in, cpg_out) = (c_in / groups, c_out / groups);
    let mut out = vec![0f64; batch * c_out * ho * wo];
    for b in 0..batch {
        for o in 0..c_out {
            let g = o / cpg_out;
            for y in 0..ho {
                for xo in 0..wo {
                    let mut acc = f64::from(bias[o]);
                    for ci in 0..cpg_in {
                        let c = g * cpg_in + ci;
                        for ky in 0..k {
                            for kx in 0..k {
                                let (iy, ix) = (
                                    (y * stride + ky) as isize - pad as isize,
                                    (xo * stride + kx) as isize - pad as isize,
                                );
                                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                                    let v = x[((b * c_in + c) * h + iy as usize) * w + ix as usize];
                                    acc += v * f64::from(weight[((o * cpg_in + ci) * k + ky) * k + kx]);
                                }
                            }
                        }
                    }
                    out[((b * c_out + o) * ho + y) * wo + xo] = acc;
                }
            }
        }
    }
    (out, ho, wo)
}

fn relu6(v: Vec<f64>) -> Vec<f64> {
    v.into_iter().map(|x| x.clamp(0.0, 6.0)).collect()
}

fn assert_close(got: &[f32], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (&g, &r)) in got.iter().zip(want).enumerate() {
        assert!((f64::from(g) - r).abs() <= 1e-4 * (1.0 + r.abs()), "{what} [{i}]: {g} vs {r}");
    }
}

#[test]
fn inverted_residual_matches_plain_convolutions() {
    let mut rng = Lcg(21);
    // (batch, c_in, expansion, c_out, stride, h, w)
    let cases = [
        (1, 4, 1, 3, 1, 5, 7),
        (2, 3, 6, 3, 1, 9, 11),
        (1, 5, 6, 7, 2, 13, 10),
        (3, 2, 6, 4, 2, 1, 1),
        (1, 8, 6, 8, 1, 40, 33),
        (2, 6, 6, 9, 2, 17, 50),
        // Widths around the AVX-512 and AVX2 vectors (16 and 8 columns), at both strides: whole vectors, an
        // overlapping last vector, rows narrower than one vector.
        (1, 3, 6, 5, 1, 6, 16),
        (2, 4, 6, 4, 1, 9, 17),
        (1, 16, 1, 8, 1, 5, 35),
        (1, 3, 6, 5, 2, 7, 33),
        (1, 4, 6, 4, 2, 11, 64),
        (2, 8, 1, 8, 2, 6, 37),
        (1, 2, 6, 3, 2, 4, 31),
    ];
    for (batch, c_in, t, c_out, stride, h, w) in cases {
        let hidden = c_in * t;
        let x = rng.vec(batch * c_in * h * w);
        let xf: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        let (we, be) = (rng.vec(hidden * c_in), rng.vec(hidden));
        let (wd, bd) = (rng.vec(hidden * 9), rng.vec(hidden));
        let (wp, bp) = (rng.vec(c_out * hidden), rng.vec(c_out));
        let expand = (t > 1).then(|| Pointwise::new(c_in, hidden, &we, &be, true).unwrap());
        let block = InvertedResidual::new(
            expand,
            Depthwise::new(hidden, stride, &wd, &bd).unwrap(),
            Pointwise::new(hidden, c_out, &wp, &bp, false).unwrap(),
        )
        .unwrap();
        let got = block.forward(&x, batch, h, w).unwrap();
        let e = if t > 1 { relu6(conv(&xf, (batch, c_in, h, w), &we, &be, 1, 1, 1).0) } else { xf.clone() };
        let (d, ho, wo) = conv(&e, (batch, hidden, h, w), &wd, &bd, 3, stride, hidden);
        let (mut want, _, _) = conv(&relu6(d), (batch, hidden, ho, wo), &wp, &bp, 1, 1, 1);
        if stride == 1 && c_in == c_out {
            want.iter_mut().zip(&xf).for_each(|(v, r)| *v += r);
        }
        assert_close(&got, &want, &format!("block {c_in}x{t}->{c_out} s{stride} {batch}x{h}x{w}"));
    }
    let bad = InvertedResidual::new(
        None,
        Depthwise::new(3, 1, &[0.0; 27], &[0.0; 3]).unwrap(),
        Pointwise::new(4, 2, &[0.0; 8], &[0.0; 2], false).unwrap(),
    );
    assert!(bad.is_err());
    assert!(Depthwise::new(3, 3, &[0.0; 27], &[0.0; 3]).is_err());
}

#[test]
fn stem_and_pointwise_match_plain_convolutions() {
    let mut rng = Lcg(4);
    // Even and odd widths and heights, one-pixel rows and columns, batch > 1.
    for (batch, c_in, c_out, h, w) in
        [(1, 3, 32, 20, 30), (2, 3, 5, 7, 9), (1, 2, 3, 1, 2), (2, 3, 4, 5, 1), (1, 3, 6, 2, 3), (3, 1, 2, 9, 4)]
    {
        let x = rng.vec(batch * c_in * h * w);
        let xf: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        let (wt, b) = (rng.vec(c_out * c_in * 9), rng.vec(c_out));
        let got = Stem::new(c_in, c_out, &wt, &b).unwrap().forward(&x, batch, h, w).unwrap();
        let want = relu6(conv(&xf, (batch, c_in, h, w), &wt, &b, 3, 2, 1).0);
        assert_close(&got, &want, &format!("stem {batch}x{c_in}x{h}x{w}"));
    }
    for (batch, c_in, c_out, pixels, act) in [(1, 20, 45, 300, true), (2, 7, 9, 37, false), (3, 320, 64, 20, true)] {
        let x = rng.vec(batch * c_in * pixels);
        let xf: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        let (wt, b) = (rng.vec(c_out * c_in), rng.vec(c_out));
        let got = Pointwise::new(c_in, c_out, &wt, &b, act).unwrap().forward(&x, batch, pixels).unwrap();
        let plain = conv(&xf, (batch, c_in, 1, pixels), &wt, &b, 1, 1, 1).0;
        let want = if act { relu6(plain) } else { plain };
        assert_close(&got, &want, &format!("1x1 {batch}x{c_in}->{c_out}x{pixels}"));
    }
    assert!(Stem::new(3, 2, &[0.0; 10], &[0.0; 2]).is_err());
    assert!(Pointwise::new(3, 2, &[0.0; 6], &[0.0; 2], true).unwrap().forward(&[0.0; 5], 1, 2).is_err());
}
