//! Train-mode BatchNorm (+ ReLU6) and its backward pass against plain f64 formulas, on random shapes (batch > 1,
//! odd plane sizes, values that ReLU6 clamps at both ends).

use uwdepth_kernels::batch_norm::{ChannelShape, batch_norm_backward, batch_norm_forward, channel_stats};

mod common;

use common::Lcg;

const EPS: f64 = 1e-5;

fn assert_close(got: &[f32], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (f64::from(g) - w).abs();
        assert!(err <= tol * scale, "{what}[{i}]: {g} vs {w}");
    }
}

#[test]
fn forward_and_backward_match_the_formulas() {
    let mut rng = Lcg(33);
    let shapes = [(1, 1, 1), (2, 3, 7), (3, 5, 300), (2, 4, 1037)];
    for (batch, channels, plane) in shapes {
        for relu6 in [false, true] {
            let shape = ChannelShape { batch, channels, plane };
            // Offset channels, and γ, β large enough that ReLU6 clamps at 0 and at 6.
            let x: Vec<f32> =
                (0..batch * channels * plane).map(|i| rng.next() * 2.0 + ((i / plane) % channels) as f32).collect();
            let gamma: Vec<f32> = rng.scaled(channels, 4.0);
            let beta: Vec<f32> = rng.scaled(channels, 3.0).iter().map(|b| b + 3.0).collect();
            let dy = rng.vec(x.len());
            let m = (batch * plane) as f64;
            let at = |n: usize, c: usize, i: usize| (n * channels + c) * plane + i;
            let (mut mean, mut var) = (vec![0f64; channels], vec![0f64; channels]);
            for c in 0..channels {
                let vals: Vec<f64> = (0..batch)
                    .flat_map(|n| (0..plane).map(move |i| (n, i)))
                    .map(|(n, i)| f64::from(x[at(n, c, i)]))
                    .collect();
                mean[c] = vals.iter().sum::<f64>() / m;
                var[c] = vals.iter().map(|v| (v - mean[c]).powi(2)).sum::<f64>() / m;
            }
            let (got_mean, got_var) = channel_stats(&x, shape).unwrap();
            assert_close(&got_mean, &mean, 1e-6, "mean");
            assert_close(&got_var, &var, 1e-5, "variance");
            let y = batch_norm_forward(&x, shape, &gamma, &beta, (&got_mean, &got_var), EPS, relu6).unwrap();
            let (dx, dgamma, dbeta) =
                batch_norm_backward(&x, &dy, shape, &gamma, &beta, (&got_mean, &got_var), EPS, relu6).unwrap();
            let (mut want_y, mut want_dx) = (vec![0f64; x.len()], vec![0f64; x.len()]);
            let (mut want_dg, mut want_db) = (vec![0f64; channels], vec![0f64; channels]);
            for c in 0..channels {
                let is = 1.0 / (var[c] + EPS).sqrt();
                let (g, b) = (f64::from(gamma[c]), f64::from(beta[c]));
                let idx: Vec<usize> = (0..batch).flat_map(|n| (0..plane).map(move |i| at(n, c, i))).collect();
                let xhat = |j: usize| (f64::from(x[j]) - mean[c]) * is;
                let dz = |j: usize| {
                    let z = g * xhat(j) + b;
                    if !relu6 || (z > 0.0 && z < 6.0) { f64::from(dy[j]) } else { 0.0 }
                };
                for &j in &idx {
                    let z = g * xhat(j) + b;
                    want_y[j] = if relu6 { z.clamp(0.0, 6.0) } else { z };
                }
                let sum_dz: f64 = idx.iter().map(|&j| dz(j)).sum();
                let sum_dz_xhat: f64 = idx.iter().map(|&j| dz(j) * xhat(j)).sum();
                want_db[c] = sum_dz;
                want_dg[c] = sum_dz_xhat;
                for &j in &idx {
                    want_dx[j] = g * is / m * (m * dz(j) - sum_dz - xhat(j) * sum_dz_xhat);
                }
            }
            let case = format!("{shape:?} relu6 {relu6}");
            assert_close(&y, &want_y, 1e-5, &format!("output {case}"));
            assert_close(&dx, &want_dx, 1e-4, &format!("input gradient {case}"));
            assert_close(&dgamma, &want_dg, 1e-5, &format!("gamma gradient {case}"));
            assert_close(&dbeta, &want_db, 1e-5, &format!("beta gradient {case}"));
        }
    }
}

#[test]
fn mismatched_shapes_are_errors() {
    let shape = ChannelShape { batch: 2, channels: 3, plane: 4 };
    let x = vec![0f32; 24];
    assert!(channel_stats(&x[..23], shape).is_err());
    let s = [0f32; 3];
    assert!(batch_norm_forward(&x, shape, &s[..2], &s, (&s, &s), 1e-5, false).is_err());
    assert!(batch_norm_backward(&x, &x[..20], shape, &s, &s, (&s, &s), 1e-5, true).is_err());
    assert!(channel_stats(&[], ChannelShape { batch: 0, channels: 3, plane: 4 }).is_err());
}
