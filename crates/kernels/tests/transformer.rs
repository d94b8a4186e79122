//! The transformer encoder layer against a plain implementation in f64 (token-major, the textbook formulas), on
//! random shapes: short and long sequences (one GEMM strip and several, lengths off the strip), several heads;
//! and the same values on 1 and 3 threads as on the default pool.

use uwdepth_kernels::transformer::{EncoderLayer, LayerNorm, Linear, Scratch};

mod common;

use common::Lcg;

struct Weights {
    e: usize,
    f: usize,
    heads: usize,
    /// in_proj, out_proj, linear1, linear2: (weight `[out][in]`, bias).
    linears: Vec<(Vec<f32>, Vec<f32>)>,
    /// norm1, norm2: (gamma, beta).
    norms: Vec<(Vec<f32>, Vec<f32>)>,
}

const EPS: f64 = 1e-5;

fn linear(x: &[Vec<f64>], (w, b): &(Vec<f32>, Vec<f32>)) -> Vec<Vec<f64>> {
    let d_in = x[0].len();
    x.iter()
        .map(|t| {
            b.iter()
                .enumerate()
                .map(|(o, &bo)| f64::from(bo) + (0..d_in).map(|i| f64::from(w[o * d_in + i]) * t[i]).sum::<f64>())
                .collect()
        })
        .collect()
}

fn layer_norm(x: &[Vec<f64>], (g, b): &(Vec<f32>, Vec<f32>)) -> Vec<Vec<f64>> {
    x.iter()
        .map(|t| {
            let n = t.len() as f64;
            let mean = t.iter().sum::<f64>() / n;
            let var = t.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
            t.iter()
                .enumerate()
                .map(|(i, v)| (v - mean) / (var + EPS).sqrt() * f64::from(g[i]) + f64::from(b[i]))
                .collect()
        })
        .collect()
}

/// Token-major `[S][E]` through one layer.
fn plain(w: &Weights, x: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let (e, s) = (w.e, x.len());
    let hd = e / w.heads;
    let qkv = linear(x, &w.linears[0]);
    let mut context = vec![vec![0.0; e]; s];
    for h in 0..w.heads {
        for i in 0..s {
            let score = |j: usize| {
                (0..hd).map(|d| qkv[i][h * hd + d] * qkv[j][e + h * hd + d]).sum::<f64>() / (hd as f64).sqrt()
            };
            let scores: Vec<f64> = (0..s).map(score).collect();
            let max = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let exp: Vec<f64> = scores.iter().map(|v| (v - max).exp()).collect();
            let sum: f64 = exp.iter().sum();
            for d in 0..hd {
                context[i][h * hd + d] = (0..s).map(|j| exp[j] / sum * qkv[j][2 * e + h * hd + d]).sum();
            }
        }
    }
    let attn = linear(&context, &w.linears[1]);
    let x1: Vec<Vec<f64>> = x.iter().zip(&attn).map(|(a, b)| a.iter().zip(b).map(|(a, b)| a + b).collect()).collect();
    let x1 = layer_norm(&x1, &w.norms[0]);
    let hidden: Vec<Vec<f64>> =
        linear(&x1, &w.linears[2]).into_iter().map(|t| t.into_iter().map(|v| v.max(0.0)).collect()).collect();
    let ff = linear(&hidden, &w.linears[3]);
    let x2: Vec<Vec<f64>> = x1.iter().zip(&ff).map(|(a, b)| a.iter().zip(b).map(|(a, b)| a + b).collect()).collect();
    layer_norm(&x2, &w.norms[1])
}

#[test]
fn encoder_layer_matches_the_plain_formulas() {
    let mut rng = Lcg(11);
    // (E, heads, F, S): one head, the model's 48/4/1024 at its 300 tokens, sequences of 1, 31, 33 and 70 tokens.
    for (e, heads, f, s) in [(8, 1, 16, 1), (12, 3, 20, 31), (16, 4, 40, 33), (8, 2, 24, 70), (48, 4, 1024, 300)] {
        let dims = [(e, 3 * e), (e, e), (e, f), (f, e)];
        let linears: Vec<(Vec<f32>, Vec<f32>)> = dims
            .iter()
            .map(|&(d_in, d_out)| (rng.scaled(d_in * d_out, 1.0 / (d_in as f32).sqrt()), rng.scaled(d_out, 0.2)))
            .collect();
        let norms: Vec<(Vec<f32>, Vec<f32>)> =
            (0..2).map(|_| ((0..e).map(|_| 1.0 + 0.3 * rng.next()).collect(), rng.scaled(e, 0.3))).collect();
        let w = Weights { e, f, heads, linears, norms };
        let lin = |k: usize| {
            let (d_in, d_out) = dims[k];
            Linear::new(d_in, d_out, &w.linears[k].0, &w.linears[k].1).unwrap()
        };
        let norm = |k: usize| LayerNorm::new(&w.norms[k].0, &w.norms[k].1, EPS as f32).unwrap();
        let layer = EncoderLayer {
            in_proj: lin(0),
            out_proj: lin(1),
            linear1: lin(2),
            linear2: lin(3),
            norm1: norm(0),
            norm2: norm(1),
            heads,
        };
        layer.check().unwrap();
        assert_eq!(w.f, f);
        let tokens: Vec<Vec<f32>> = (0..s).map(|_| rng.scaled(e, 2.0)).collect();
        let ld = EncoderLayer::stride(s);
        let mut x = vec![0f32; e * ld];
        for (t, token) in tokens.iter().enumerate() {
            for (c, &v) in token.iter().enumerate() {
                x[c * ld + t] = v;
            }
        }
        let input = x.clone();
        layer.forward(&mut x, s, &mut Scratch::default()).unwrap();
        // The heads and the linear layers' row panels are split across threads: any split gives the same values.
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut y = input.clone();
            pool.install(|| layer.forward(&mut y, s, &mut Scratch::default())).unwrap();
            assert!(y == x, "E {e}, {heads} heads, F {f}, S {s}: {threads} threads differ from the pool's");
        }
        let want = plain(&w, &tokens.iter().map(|t| t.iter().map(|&v| f64::from(v)).collect()).collect::<Vec<_>>());
        let mut worst = 0f64;
        for (t, token) in want.iter().enumerate() {
            for (c, &v) in token.iter().enumerate() {
                let d = (f64::from(x[c * ld + t]) - v).abs();
                worst = if d.is_nan() { f64::NAN } else { worst.max(d) };
            }
        }
        // LayerNorm outputs are O(1); f32 through two GEMMs of depth up to 1024 and a softmax over 300 keys: 1.1e-6.
        assert!(worst <= 4e-6, "E {e}, {heads} heads, F {f}, S {s}: max |diff| {worst:e}");
        eprintln!("E {e}, {heads} heads, F {f}, S {s}: max |diff| {worst:e}");
    }
    let layer = EncoderLayer {
        in_proj: Linear::new(4, 12, &[0.0; 48], &[0.0; 12]).unwrap(),
        out_proj: Linear::new(4, 4, &[0.0; 16], &[0.0; 4]).unwrap(),
        linear1: Linear::new(4, 8, &[0.0; 32], &[0.0; 8]).unwrap(),
        linear2: Linear::new(8, 4, &[0.0; 32], &[0.0; 4]).unwrap(),
        norm1: LayerNorm::new(&[1.0; 4], &[0.0; 4], 1e-5).unwrap(),
        norm2: LayerNorm::new(&[1.0; 4], &[0.0; 4], 1e-5).unwrap(),
        heads: 3,
    };
    assert!(layer.check().is_err(), "4 features do not split into 3 heads");
    let good = EncoderLayer { heads: 2, ..layer };
    assert!(good.forward(&mut [0.0; 4], 3, &mut Scratch::default()).is_err(), "too short an input");
}
