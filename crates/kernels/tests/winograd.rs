//! Winograd F(4x4, 3x3), F(6x6, 3x3) and F(2x2, 3x3) against a plain direct convolution in f64, on random shapes
//! (odd sizes, batch > 1, several input tensors, both activations).

use uwdepth_kernels::{
    Activation, Input, KernelError, Planes, Winograd2x2Conv3x3, WinogradConv3x3, WinogradTile, resize_bilinear_aligned,
};

mod common;

use common::Lcg;

/// Direct 3x3 convolution, stride 1, zero padding 1, in f64, over the channel concatenation of `inputs`.
fn direct(inputs: &[(&[f32], usize)], weight: &[f32], bias: &[f32], batch: usize, h: usize, w: usize) -> Vec<f64> {
    let c_in: usize = inputs.iter().map(|p| p.1).sum();
    let c_out = bias.len();
    let mut out = vec![0f64; batch * c_out * h * w];
    for b in 0..batch {
        let planes: Vec<&[f32]> = inputs
            .iter()
            .flat_map(|&(data, ch)| (0..ch).map(move |c| &data[(b * ch + c) * h * w..][..h * w]))
            .collect();
        for o in 0..c_out {
            for y in 0..h {
                for x in 0..w {
                    let mut acc = f64::from(bias[o]);
                    for (c, plane) in planes.iter().enumerate() {
                        for ky in 0..3 {
                            for kx in 0..3 {
                                let (iy, ix) = (y + ky, x + kx);
                                if iy >= 1 && iy <= h && ix >= 1 && ix <= w {
                                    let v = f64::from(plane[(iy - 1) * w + ix - 1]);
                                    acc += v * f64::from(weight[((o * c_in + c) * 3 + ky) * 3 + kx]);
                                }
                            }
                        }
                    }
                    out[((b * c_out + o) * h + y) * w + x] = acc;
                }
            }
        }
    }
    out
}

fn leaky(x: f64, slope: f64) -> f64 {
    if x >= 0.0 { x } else { x * slope }
}

#[test]
fn matches_direct_convolution_on_random_shapes() {
    let mut rng = Lcg(11);
    // (batch, height, width, channels per input, c_out): odd sizes, sizes below one tile, batch > 1, the
    // decoder's three-input form and tile counts that are not multiples of the GEMM's column block.
    let mut cases = vec![
        (1, 1, 1, vec![1], 1),
        (2, 5, 7, vec![3, 2], 9),
        (3, 15, 20, vec![4, 5, 2], 17),
        (1, 33, 47, vec![6], 8),
        (2, 8, 164, vec![2, 3], 5),
        // F(2x2)'s chunks of whole tile rows: several, the last one shorter.
        (2, 37, 61, vec![3, 1], 4),
        // Enough channels for chunks of 32 tiles instead of 64 (a 3x18 tile grid: two chunks, crossing rows).
        (1, 9, 70, vec![100, 50], 3),
    ];
    for _ in 0..4 {
        let inputs = (0..1 + rng.below(3)).map(|_| 1 + rng.below(7)).collect();
        cases.push((1 + rng.below(3), 1 + rng.below(40), 1 + rng.below(70), inputs, 1 + rng.below(20)));
    }
    let (mut worst4, mut worst6) = (0f64, 0f64);
    for (batch, h, w, channels, c_out) in cases {
        let c_in: usize = channels.iter().sum();
        let data: Vec<Vec<f32>> = channels.iter().map(|&c| rng.vec(batch * c * h * w)).collect();
        let weight = rng.vec(c_out * c_in * 9);
        let bias = rng.vec(c_out);
        let conv = WinogradConv3x3::new(c_in, c_out, &weight, &bias).unwrap();
        let conv2x2 = Winograd2x2Conv3x3::new(c_in, c_out, &weight, &bias).unwrap();
        let conv6x6 = WinogradConv3x3::with_tile(WinogradTile::F6x6, c_in, c_out, &weight, &bias).unwrap();
        assert_eq!((conv.tile(), conv6x6.tile()), (WinogradTile::F4x4, WinogradTile::F6x6));
        let planes: Vec<Planes> = data.iter().zip(&channels).map(|(d, &c)| Planes { data: d, channels: c }).collect();
        let refs: Vec<(&[f32], usize)> = data.iter().zip(&channels).map(|(d, &c)| (d.as_slice(), c)).collect();
        let want = direct(&refs, &weight, &bias, batch, h, w);
        for act in [Activation::Identity, Activation::LeakyRelu(0.2)] {
            let got = conv.forward(&planes, batch, h, w, act).unwrap();
            let got2x2 = conv2x2.forward(&planes, batch, h, w, act).unwrap();
            let got6x6 = conv6x6.forward(&planes, batch, h, w, act).unwrap();
            assert_eq!(got.len(), want.len());
            assert_eq!(got6x6.len(), want.len());
            assert_eq!(got2x2.len(), want.len());
            let slope = if let Activation::LeakyRelu(s) = act { f64::from(s) } else { 1.0 };
            let scale = (c_in * 9) as f64;
            for (i, (&g, &r)) in got.iter().zip(&want).enumerate() {
                let r = leaky(r, slope);
                // f32 Winograd F(4,3): a few ulps times the magnitude of the sum's terms.
                worst4 = worst4.max((f64::from(g) - r).abs() / scale);
                let ok = (f64::from(g) - r).abs() <= 2e-6 * scale;
                assert!(ok, "batch {batch} {h}x{w} {channels:?} -> {c_out}, {act:?}: [{i}] {g} vs {r}");
                let g = got2x2[i];
                let ok = (f64::from(g) - r).abs() <= 1e-6 * scale;
                assert!(ok, "F(2x2): batch {batch} {h}x{w} {channels:?} -> {c_out}, {act:?}: [{i}] {g} vs {r}");
                let g = got6x6[i];
                worst6 = worst6.max((f64::from(g) - r).abs() / scale);
                let ok = (f64::from(g) - r).abs() <= 2.5e-6 * scale;
                assert!(ok, "F(6x6): batch {batch} {h}x{w} {channels:?} -> {c_out}, {act:?}: [{i}] {g} vs {r}");
            }
        }
    }
    eprintln!("worst error x c_in·9: F(4x4) {worst4:.2e}, F(6x6) {worst6:.2e}");
}

/// Layers with many chunks per thread, where the chunks run in parallel and each transforms, multiplies and
/// scatters its tiles serially (the decoder's large maps), on one and on two threads, against the direct
/// convolution: the small shapes above run their few chunks with parallel channels instead.
#[test]
fn many_chunks_match_direct_convolution_on_one_and_two_threads() {
    let mut rng = Lcg(17);
    // (batch, height, width, channels per input, c_out)
    let cases = [(1, 40, 100, vec![2, 1], 3), (2, 45, 61, vec![3], 5), (1, 66, 70, vec![1, 2, 1], 4)];
    for (batch, h, w, channels, c_out) in cases {
        let c_in: usize = channels.iter().sum();
        let data: Vec<Vec<f32>> = channels.iter().map(|&c| rng.vec(batch * c * h * w)).collect();
        let (weight, bias) = (rng.vec(c_out * c_in * 9), rng.vec(c_out));
        let planes: Vec<Planes> = data.iter().zip(&channels).map(|(d, &c)| Planes { data: d, channels: c }).collect();
        let refs: Vec<(&[f32], usize)> = data.iter().zip(&channels).map(|(d, &c)| (d.as_slice(), c)).collect();
        let want = direct(&refs, &weight, &bias, batch, h, w);
        for tile in [WinogradTile::F4x4, WinogradTile::F6x6] {
            let conv = WinogradConv3x3::with_tile(tile, c_in, c_out, &weight, &bias).unwrap();
            for threads in [1, 2] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let got = pool.install(|| conv.forward(&planes, batch, h, w, Activation::Identity)).unwrap();
                let scale = (c_in * 9) as f64;
                for (i, (&g, &r)) in got.iter().zip(&want).enumerate() {
                    let ok = (f64::from(g) - r).abs() <= 2.5e-6 * scale;
                    assert!(ok, "{tile:?}, {threads} threads, batch {batch} {h}x{w} {channels:?}: [{i}] {g} vs {r}");
                }
            }
        }
    }
}

/// Inputs resized as they are read give exactly what resizing them first gives (the same arithmetic), on odd
/// sizes, upsampling and downsampling, one-pixel sources and batch > 1.
#[test]
fn resized_inputs_match_resizing_first_exactly() {
    let mut rng = Lcg(5);
    /// An input's channels and its size before resizing (None: the convolution's size).
    type Spec = (usize, Option<(usize, usize)>);
    // (batch, height, width, inputs, c_out)
    let cases: Vec<(usize, usize, usize, Vec<Spec>, usize)> = vec![
        (1, 8, 10, vec![(3, Some((4, 5))), (2, None), (2, Some((4, 5)))], 4),
        (2, 15, 21, vec![(5, Some((7, 11))), (1, None)], 7),
        (3, 9, 70, vec![(2, Some((1, 1))), (3, Some((20, 100)))], 5),
        (1, 1, 1, vec![(1, Some((3, 2)))], 1),
        (2, 33, 47, vec![(4, Some((17, 24))), (2, None), (2, Some((16, 23)))], 9),
        // Source rows of 32 values and more, so AVX-512 CPUs resize them 16 columns at a time: upsampling by
        // about 2 (the decoder's case, odd sizes), near 1, and downsampling by 5 (blocks wider than a window).
        (1, 37, 83, vec![(3, Some((19, 42))), (1, None)], 5),
        (2, 12, 130, vec![(2, Some((6, 65))), (1, None), (1, Some((12, 129)))], 3),
        (1, 9, 40, vec![(2, Some((5, 200))), (1, Some((9, 33)))], 2),
    ];
    for (batch, h, w, specs, c_out) in cases {
        let c_in: usize = specs.iter().map(|s| s.0).sum();
        let (weight, bias) = (rng.vec(c_out * c_in * 9), rng.vec(c_out));
        let convs = [WinogradTile::F4x4, WinogradTile::F6x6]
            .map(|tile| WinogradConv3x3::with_tile(tile, c_in, c_out, &weight, &bias).unwrap());
        let sources: Vec<Vec<f32>> = specs
            .iter()
            .map(|&(c, size)| {
                let (sh, sw) = size.unwrap_or((h, w));
                rng.vec(batch * c * sh * sw)
            })
            .collect();
        let resized: Vec<Vec<f32>> = sources
            .iter()
            .zip(&specs)
            .map(|(d, &(c, size))| {
                let (sh, sw) = size.unwrap_or((h, w));
                resize_bilinear_aligned(d, batch * c, (sh, sw), (h, w)).unwrap()
            })
            .collect();
        let inputs: Vec<Input> = sources
            .iter()
            .zip(&specs)
            .map(|(d, &(channels, size))| {
                let planes = Planes { data: d, channels };
                match size {
                    Some((height, width)) => Input::Resized { planes, height, width },
                    None => Input::Full(planes),
                }
            })
            .collect();
        let planes: Vec<Planes> = resized.iter().zip(&specs).map(|(d, s)| Planes { data: d, channels: s.0 }).collect();
        let act = Activation::LeakyRelu(0.1);
        for conv in &convs {
            let want = conv.forward(&planes, batch, h, w, act).unwrap();
            let got = conv.forward_inputs(&inputs, batch, h, w, act).unwrap();
            assert_eq!(got.len(), want.len());
            let same = got.iter().zip(&want).all(|(g, r)| g.to_bits() == r.to_bits());
            let tile = conv.tile();
            assert!(same, "{tile:?} batch {batch} {h}x{w} {specs:?}: resized on the fly differs from resized first");
        }
    }
}

#[test]
fn wrong_shapes_are_errors() {
    let conv = WinogradConv3x3::new(3, 2, &[0.0; 54], &[0.0; 2]).unwrap();
    let data = vec![0f32; 2 * 4 * 4];
    let err = conv.forward(&[Planes { data: &data, channels: 2 }], 1, 4, 4, Activation::Identity);
    assert!(matches!(err, Err(KernelError::Shape(m)) if m.contains("3 input channels")));
    let err = conv.forward(&[Planes { data: &data, channels: 3 }], 1, 4, 4, Activation::Identity);
    assert!(matches!(err, Err(KernelError::Shape(m)) if m.contains("expected 1x3x4x4")));
    assert!(WinogradConv3x3::new(3, 2, &[0.0; 53], &[0.0; 2]).is_err());
    assert!(WinogradConv3x3::new(0, 2, &[], &[0.0; 2]).is_err());
    let resized = |height, width| [Input::Resized { planes: Planes { data: &data, channels: 3 }, height, width }];
    let err = conv.forward_inputs(&resized(2, 3), 1, 4, 4, Activation::Identity);
    assert!(matches!(err, Err(KernelError::Shape(m)) if m.contains("expected 1x3x2x3")));
    let empty = [Input::Resized { planes: Planes { data: &[], channels: 3 }, height: 0, width: 4 }];
    let err = conv.forward_inputs(&empty, 1, 4, 4, Activation::Identity);
    assert!(matches!(err, Err(KernelError::Shape(m)) if m.contains("cannot resize 0x4 to 4x4")));
    let conv2x2 = Winograd2x2Conv3x3::new(3, 2, &[0.0; 54], &[0.0; 2]).unwrap();
    let err = conv2x2.forward(&[Planes { data: &data, channels: 2 }], 1, 4, 4, Activation::Identity);
    assert!(matches!(err, Err(KernelError::Shape(m)) if m.contains("3 input channels")));
    let err = conv2x2.forward(&[Planes { data: &data, channels: 3 }], 1, 4, 4, Activation::Identity);
    assert!(matches!(err, Err(KernelError::Shape(m)) if m.contains("expected 1x3x4x4")));
    assert!(Winograd2x2Conv3x3::new(3, 2, &[0.0; 53], &[0.0; 2]).is_err());
    assert!(Winograd2x2Conv3x3::new(3, 0, &[], &[]).is_err());
}
