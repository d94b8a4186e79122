//! The training convolutions on the CPU kernels (`train_ops`) against burn's own `Conv2d` on the autodiff CPU
//! device: outputs and the gradients of the input, weights and bias, for the decoder's 3x3 convolutions, the
//! depthwise convolutions (stride 1 and 2), 1x1 convolutions (padded or not) and patch embeddings, on odd sizes
//! with batch > 1; the train-mode
//! BatchNorm (+ ReLU6) against burn's `batch_norm_train` and `relu6`; the 3x3 convolution with its fused
//! LeakyReLU against burn's `leaky_relu`; the bilinear resize against burn's `interpolate`; the fused head
//! against burn's `conv_out`, softmax and mixture.
#![allow(clippy::unwrap_used)]

use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor, TensorData};
use uwdepth_model::train_ops::{bin_head, bin_head_folded, cat_channels, conv2d, conv2d_leaky, resize_bilinear};

/// Values in [-1, 1) from a linear congruential generator.
fn values(seed: &mut u64, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

fn tensor<const D: usize>(seed: &mut u64, dims: [usize; D], device: &Device) -> Tensor<D> {
    let n = dims.iter().product();
    Tensor::from_data(TensorData::new(values(seed, n), dims), device)
}

fn flat<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

/// Largest |a - b| relative to max(1, max |b|); NaN if any value is NaN or the lengths differ.
fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
    if a.len() != b.len() {
        return f32::NAN;
    }
    let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| {
        let d = (x - y).abs();
        if d.is_nan() || m.is_nan() { f32::NAN } else { m.max(d) }
    }) / scale
}

/// `(c_in, c_out, kernel, stride, padding, groups, bias)`.
type Spec = (usize, usize, usize, usize, usize, usize, bool);

/// The head tests' check: `got` within 1e-5 (relative) of `want`.
fn assert_close(case: &str, what: &str, got: Vec<f32>, want: Vec<f32>) {
    let d = rel_diff(&got, &want);
    assert!(d <= 1e-5, "{case}: {what} differs by {d:e}");
}

fn conv(spec: Spec, seed: &mut u64, device: &Device) -> Conv2d {
    let (c_in, c_out, k, stride, p, groups, bias) = spec;
    Conv2d {
        weight: Param::from_tensor(tensor(seed, [c_out, c_in / groups, k, k], device)),
        bias: bias.then(|| Param::from_tensor(tensor(seed, [c_out], device))),
        stride: [stride; 2],
        kernel_size: [k; 2],
        dilation: [1, 1],
        groups,
        padding: PaddingConfig2d::Explicit(p, p, p, p),
    }
}

#[test]
fn kernel_convolutions_match_burns_in_value_and_gradients() {
    use burn::tensor::activation::leaky_relu;

    let device = Device::flex().autodiff();
    let mut seed = 17;
    let specs: [(Spec, [usize; 3]); 9] = [
        ((7, 5, 3, 1, 1, 1, true), [2, 9, 13]),  // decoder conv, Winograd
        ((5, 3, 3, 1, 1, 1, true), [3, 1, 2]),   // below one Winograd tile
        ((6, 6, 3, 1, 1, 6, false), [2, 11, 7]), // depthwise, stride 1
        ((4, 4, 3, 2, 1, 4, false), [2, 9, 10]), // depthwise, stride 2, odd height
        ((6, 9, 1, 1, 0, 1, false), [2, 5, 7]),  // pointwise
        ((3, 4, 1, 1, 0, 1, true), [1, 4, 3]),   // pointwise with bias
        ((5, 6, 1, 1, 1, 1, true), [2, 3, 4]),   // the decoder's padded 1x1 bottleneck
        ((3, 5, 4, 4, 0, 1, true), [2, 9, 13]),  // patch embedding (4x4, stride 4), remainder rows dropped
        ((3, 5, 4, 4, 0, 1, true), [2, 8, 12]),  // patch embedding, whole patches only (no narrowing)
    ];
    // Each without an activation and with the decoder's fused LeakyReLU(0.2).
    for ((spec, [n, h, w]), slope) in specs.into_iter().flat_map(|c| [(c, None), (c, Some(0.2))]) {
        let layer = conv(spec, &mut seed, &device);
        let x = tensor(&mut seed, [n, spec.0, h, w], &device).require_grad();
        let (y_ref, y) = match slope {
            None => (layer.forward(x.clone()), conv2d(&layer, x.clone())),
            Some(s) => (leaky_relu(layer.forward(x.clone()), s), conv2d_leaky(&layer, x.clone(), s)),
        };
        let spec = (spec, slope);
        assert_eq!(y.dims(), y_ref.dims(), "{spec:?}");
        // A loss that weights every output differently, so that every gradient term is checked.
        let weights = tensor(&mut seed, y.dims(), &device);
        let grads_ref = (y_ref.clone() * weights.clone()).sum().backward();
        let grads = (y.clone() * weights).sum().backward();
        let d = rel_diff(&flat(y), &flat(y_ref));
        assert!(d <= 1e-5, "{spec:?}: output differs by {d:e}");
        let pairs = [
            ("input", x.grad(&grads), x.grad(&grads_ref)),
            ("weight", layer.weight.val().grad(&grads), layer.weight.val().grad(&grads_ref)),
        ];
        for (what, got, want) in pairs {
            let d = rel_diff(&flat(got.unwrap()), &flat(want.unwrap()));
            assert!(d <= 1e-5, "{spec:?}: {what} gradient differs by {d:e}");
        }
        if let Some(bias) = layer.bias.as_ref() {
            let d = rel_diff(&flat(bias.val().grad(&grads).unwrap()), &flat(bias.val().grad(&grads_ref).unwrap()));
            assert!(d <= 1e-5, "{spec:?}: bias gradient differs by {d:e}");
        }
    }
}

#[test]
fn kernel_resize_matches_burns_in_value_and_gradient() {
    use burn::tensor::module::interpolate;
    use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

    let device = Device::flex().autodiff();
    let mut seed = 41;
    // Up (the decoder's x2), down (the prior to a stage) and to one pixel, batch > 1, odd sizes.
    for ([n, c, h, w], [ho, wo]) in [([2, 3, 5, 7], [10, 14]), ([3, 2, 24, 32], [7, 9]), ([2, 1, 4, 3], [1, 1])] {
        let x = tensor(&mut seed, [n, c, h, w], &device).require_grad();
        let options =
            InterpolateOptions::new(InterpolateMode::Bilinear).with_align_corners(true).with_output_size([ho, wo]);
        let (y, y_ref) = (resize_bilinear(x.clone(), ho, wo), interpolate(x.clone(), options));
        assert_eq!(y.dims(), y_ref.dims());
        let weights = tensor(&mut seed, y.dims(), &device);
        let grads_ref = (y_ref.clone() * weights.clone()).sum().backward();
        let grads = (y.clone() * weights).sum().backward();
        let case = format!("{n}x{c}x{h}x{w} -> {ho}x{wo}");
        let d = rel_diff(&flat(y), &flat(y_ref));
        assert!(d <= 1e-5, "{case}: output differs by {d:e}");
        let d = rel_diff(&flat(x.grad(&grads).unwrap()), &flat(x.grad(&grads_ref).unwrap()));
        assert!(d <= 1e-5, "{case}: input gradient differs by {d:e}");
    }
}

#[test]
fn fused_and_folded_heads_match_burns_in_value_and_gradients() {
    use burn::tensor::activation::softmax;

    let device = Device::flex().autodiff();
    let mut seed = 43;
    // (batch, channels, bins, height, width): partial pixel blocks, more than one block, one pixel. Each case
    // runs the fused head on x, and the folded head on x with query kernels K against burn on the maps K·x.
    for (n, c, bins, h, w) in [(2, 5, 7, 9, 13), (1, 48, 80, 20, 30), (3, 2, 3, 1, 1)] {
        for folded in [false, true] {
            let conv_out = conv((c, bins, 1, 1, 0, 1, true), &mut seed, &device);
            let x = tensor(&mut seed, [n, c, h, w], &device).mul_scalar(2.0).require_grad();
            let kernels = tensor(&mut seed, [n, c, c], &device).require_grad();
            let centers = tensor(&mut seed, [n, bins], &device).add_scalar(2.0).require_grad();
            let (y, maps) = if folded {
                let y = bin_head_folded(&conv_out, kernels.clone(), x.clone(), centers.clone()).unwrap();
                (y, kernels.clone().matmul(x.clone().reshape([n, c, h * w])).reshape([n, c, h, w]))
            } else {
                (bin_head(&conv_out, x.clone(), centers.clone()), x.clone())
            };
            let probs = softmax(conv_out.forward(maps), 1);
            let y_ref = (probs * centers.clone().reshape([n, bins, 1, 1])).sum_dim(1);
            assert_eq!(y.dims(), [n, 1, h, w]);
            let weights = tensor(&mut seed, [n, 1, h, w], &device);
            let grads_ref = (y_ref.clone() * weights.clone()).sum().backward();
            let grads = (y.clone() * weights).sum().backward();
            let case = format!("{n}x{c}x{h}x{w}, {bins} bins, folded {folded}");
            assert_close(&case, "output", flat(y), flat(y_ref));
            let (weight, bias) = (conv_out.weight.val(), conv_out.bias.as_ref().unwrap().val());
            let mut pairs = vec![
                ("input", flat(x.grad(&grads).unwrap()), flat(x.grad(&grads_ref).unwrap())),
                ("centres", flat(centers.grad(&grads).unwrap()), flat(centers.grad(&grads_ref).unwrap())),
                ("weight", flat(weight.grad(&grads).unwrap()), flat(weight.grad(&grads_ref).unwrap())),
                ("bias", flat(bias.grad(&grads).unwrap()), flat(bias.grad(&grads_ref).unwrap())),
            ];
            if folded {
                pairs.push(("kernels", flat(kernels.grad(&grads).unwrap()), flat(kernels.grad(&grads_ref).unwrap())));
            }
            for (what, got, want) in pairs {
                assert_close(&case, what, got, want);
            }
        }
    }
}

#[test]
fn kernel_concatenation_matches_burns_in_value_and_gradients() {
    let device = Device::flex().autodiff();
    let mut seed = 53;
    for channels in [vec![3, 1, 2], vec![5, 2]] {
        let (n, h, w) = (2, 7, 9);
        let parts: Vec<Tensor<4>> =
            channels.iter().map(|&c| tensor(&mut seed, [n, c, h, w], &device).require_grad()).collect();
        let y = cat_channels(parts.clone());
        let y_ref = Tensor::cat(parts.clone(), 1);
        let weights = tensor(&mut seed, y_ref.dims(), &device);
        let grads_ref = (y_ref.clone() * weights.clone()).sum().backward();
        let grads = (y.clone() * weights).sum().backward();
        let case = format!("cat of {channels:?}");
        assert_eq!(flat(y), flat(y_ref), "{case}: values");
        for (i, part) in parts.iter().enumerate() {
            assert_eq!(flat(part.grad(&grads).unwrap()), flat(part.grad(&grads_ref).unwrap()), "{case}: gradient {i}");
        }
    }
}

#[test]
fn kernel_batch_norm_matches_burns_in_value_statistics_and_gradients() {
    use burn::tensor::activation::relu6;
    use burn::tensor::module::batch_norm_train as burn_batch_norm_train;
    use uwdepth_model::train_ops::batch_norm_train;

    let device = Device::flex().autodiff();
    let mut seed = 29;
    for (dims, relu6_after) in [([2, 3, 5, 7], true), ([3, 4, 1, 9], false), ([1, 2, 16, 16], true)] {
        let c = dims[1];
        // Offset and scaled so that ReLU6 clamps at both ends.
        let x = (tensor(&mut seed, dims, &device).mul_scalar(3.0).add_scalar(1.0)).require_grad();
        let gamma = tensor(&mut seed, [c], &device).mul_scalar(4.0).require_grad();
        let beta = tensor(&mut seed, [c], &device).add_scalar(3.0).require_grad();
        let reference = burn_batch_norm_train(x.clone(), gamma.clone(), beta.clone(), 1e-5);
        let y_ref = if relu6_after { relu6(reference.output) } else { reference.output };
        let (y, mean, variance) = batch_norm_train(x.clone(), gamma.clone(), beta.clone(), 1e-5, relu6_after);
        let weights = tensor(&mut seed, dims, &device);
        let grads_ref = (y_ref.clone() * weights.clone()).sum().backward();
        let grads = (y.clone() * weights).sum().backward();
        let case = format!("{dims:?} relu6 {relu6_after}");
        let checks = [
            ("output", flat(y), flat(y_ref)),
            ("mean", flat(mean), flat(reference.mean)),
            ("variance", flat(variance), flat(reference.variance)),
            ("input gradient", flat(x.grad(&grads).unwrap()), flat(x.grad(&grads_ref).unwrap())),
            ("gamma gradient", flat(gamma.grad(&grads).unwrap()), flat(gamma.grad(&grads_ref).unwrap())),
            ("beta gradient", flat(beta.grad(&grads).unwrap()), flat(beta.grad(&grads_ref).unwrap())),
        ];
        for (what, got, want) in checks {
            let d = rel_diff(&got, &want);
            assert!(d <= 1e-5, "{case}: {what} differs by {d:e}");
        }
    }
}
