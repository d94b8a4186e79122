//! The training depthwise convolution (forward, input and weight gradients) against plain f64 loops, on random
//! shapes: odd sizes, stride 1 and 2, batch > 1, images narrower than the kernel.

use uwdepth_kernels::depthwise_train::{
    DepthwiseShape, depthwise_forward, depthwise_input_grad, depthwise_weight_grad,
};

mod common;

use common::Lcg;

/// Input `(iy, ix)` that output `(oy, ox)` reads through tap `t`, if inside the image.
fn source(shape: DepthwiseShape, oy: usize, ox: usize, t: usize) -> Option<usize> {
    let (iy, ix) = (shape.stride * oy + t / 3, shape.stride * ox + t % 3);
    (iy >= 1 && ix >= 1 && iy <= shape.height && ix <= shape.width).then(|| (iy - 1) * shape.width + ix - 1)
}

fn assert_close(got: &[f32], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!((f64::from(g) - w).abs() <= 1e-5 * scale, "{what}[{i}]: {g} vs {w}");
    }
}

#[test]
fn forward_and_gradients_match_plain_loops() {
    let mut rng = Lcg(21);
    let mut shapes = vec![(1, 1, 1, 1, 1), (2, 3, 1, 2, 2), (2, 5, 7, 9, 1), (3, 4, 8, 11, 2), (1, 2, 30, 40, 2)];
    for _ in 0..6 {
        shapes.push((1 + rng.below(3), 1 + rng.below(5), 1 + rng.below(17), 1 + rng.below(23), 1 + rng.below(2)));
    }
    for (batch, channels, height, width, stride) in shapes {
        let shape = DepthwiseShape { batch, channels, height, width, stride };
        let (ho, wo) = shape.output();
        let (plane, out_plane) = (height * width, ho * wo);
        let x = rng.vec(batch * channels * plane);
        let weight = rng.vec(channels * 9);
        let grad = rng.vec(batch * channels * out_plane);
        let mut y = vec![0f64; grad.len()];
        let mut dx = vec![0f64; x.len()];
        let mut dw = vec![0f64; weight.len()];
        for n in 0..batch {
            for c in 0..channels {
                let p = n * channels + c;
                for oy in 0..ho {
                    for ox in 0..wo {
                        let o = p * out_plane + oy * wo + ox;
                        for t in 0..9 {
                            let Some(i) = source(shape, oy, ox, t) else { continue };
                            let (xv, wv, gv) =
                                (f64::from(x[p * plane + i]), f64::from(weight[c * 9 + t]), f64::from(grad[o]));
                            y[o] += xv * wv;
                            dx[p * plane + i] += gv * wv;
                            dw[c * 9 + t] += gv * xv;
                        }
                    }
                }
            }
        }
        let case = format!("{shape:?}");
        assert_close(&depthwise_forward(&x, &weight, shape).unwrap(), &y, &format!("forward {case}"));
        assert_close(&depthwise_input_grad(&grad, &weight, shape).unwrap(), &dx, &format!("input grad {case}"));
        assert_close(&depthwise_weight_grad(&x, &grad, shape).unwrap(), &dw, &format!("weight grad {case}"));
    }
}

#[test]
fn mismatched_shapes_are_errors() {
    let shape = DepthwiseShape { batch: 1, channels: 2, height: 4, width: 4, stride: 2 };
    assert!(depthwise_forward(&[0.0; 32], &[0.0; 17], shape).is_err());
    assert!(depthwise_forward(&[0.0; 31], &[0.0; 18], shape).is_err());
    assert!(depthwise_input_grad(&[0.0; 9], &[0.0; 18], shape).is_err());
    assert!(depthwise_weight_grad(&[0.0; 32], &[0.0; 32], shape).is_err());
    let bad_stride = DepthwiseShape { stride: 3, ..shape };
    assert!(depthwise_forward(&[0.0; 32], &[0.0; 18], bad_stride).is_err());
}
