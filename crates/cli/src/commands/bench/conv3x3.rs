//! `uwdepth bench conv3x3`: the decoder's Winograd 3x3 convolutions at their 480x640 shapes on random values
//! (F(4x4, 3x3) and F(6x6, 3x3) for up2-up5, F(2x2, 3x3) for the deep up0 and up1), each F(4x4) convA also with
//! its `x` input at half size, resized first (the tensor built) or as the convolution reads it. The model runs
//! up3-up5 on F(6x6) where the CPU has AVX-512 and on F(4x4) where not, and up2 on F(4x4) (`uwdepth-model`'s
//! `cpu_stage`).

use anyhow::Result;
use uwdepth_core::rng::SplitMix64;
use uwdepth_kernels::{
    Activation, Input, KernelError, Planes, Winograd2x2Conv3x3, WinogradConv3x3, WinogradTile, resize_bilinear_aligned,
};

use super::time_ms;

/// `(layer, channels of x / skip / prior, c_out, height, width)` (spec §1.3 at a 480x640 input).
const LAYERS: [(&str, &[usize], usize, usize, usize); 10] = [
    ("up5.convA", &[96, 16, 2], 46, 240, 320),
    ("up5.convB", &[46], 46, 240, 320),
    ("up4.convA", &[96, 24, 2], 96, 120, 160),
    ("up4.convB", &[96], 96, 120, 160),
    ("up3.convA", &[192, 32, 2], 96, 60, 80),
    ("up2.convA", &[384, 64, 2], 192, 30, 40),
    ("up1.convA", &[384, 160, 2], 384, 15, 20),
    ("up1.convB", &[384], 384, 15, 20),
    ("up0.convA", &[768, 320, 2], 384, 15, 20),
    ("up0.convB", &[384], 384, 15, 20),
];

/// up0 and up1 run on F(2x2, 3x3) in the model (`uwdepth-model`'s `cpu_stage`).
fn is_deep(name: &str) -> bool {
    name.starts_with("up0") || name.starts_with("up1")
}

/// The decoder's LeakyReLU slope.
const SLOPE: f32 = 0.2;

pub fn run(iters: usize, only: Option<&str>) -> Result<()> {
    if let Some(layer) = only.filter(|l| !LAYERS.iter().any(|(name, ..)| name == l)) {
        let names: Vec<&str> = LAYERS.iter().map(|(name, ..)| *name).collect();
        anyhow::bail!("bench conv3x3: unknown --layer {layer}; one of {}", names.join(", "));
    }
    println!("| layer | input | median | min | GFLOP/s (direct-equivalent) |");
    println!("|---|---|---|---|---|");
    let mut rng = SplitMix64::new(7);
    let mut random = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.next_f64() as f32 - 0.5).collect() };
    for (name, split, c_out, h, w) in LAYERS {
        if only.is_some_and(|o| o != name) {
            continue;
        }
        let c_in: usize = split.iter().sum();
        let (weight, bias) = (random(c_out * c_in * 9), random(c_out));
        let data: Vec<Vec<f32>> = split.iter().map(|&c| random(c * h * w)).collect();
        let planes: Vec<Planes> = data.iter().zip(split).map(|(d, &c)| Planes { data: d, channels: c }).collect();
        let act = Activation::LeakyRelu(SLOPE);
        let gflop = 2.0 * (c_in * c_out * 9 * h * w) as f64 / 1e9;
        let report = |input: &str, (median, min): (f64, f64)| {
            println!("| {name} | {input} | {median:.2} ms | {min:.2} ms | {:.0} |", gflop / median * 1e3);
        };
        // The first error of a timed run, reported after the timing.
        let mut failed = None;
        let mut keep = |result: Result<Vec<f32>, KernelError>| {
            if let Err(e) = result {
                failed.get_or_insert(e);
            }
        };
        if is_deep(name) {
            let conv = Winograd2x2Conv3x3::new(c_in, c_out, &weight, &bias)?;
            report("full size, F(2x2)", time_ms(2, iters, || keep(conv.forward(&planes, 1, h, w, act))));
            if let Some(e) = failed {
                return Err(e.into());
            }
            continue;
        }
        let conv = WinogradConv3x3::new(c_in, c_out, &weight, &bias)?;
        report("full size", time_ms(2, iters, || keep(conv.forward(&planes, 1, h, w, act))));
        if split.len() > 1 {
            let (hx, wx) = (h / 2, w / 2);
            let small = random(split[0] * hx * wx);
            report(
                "x resized first",
                time_ms(2, iters, || {
                    keep(resize_bilinear_aligned(&small, split[0], (hx, wx), (h, w)).and_then(|x| {
                        let mut p = planes.clone();
                        p[0] = Planes { data: &x, channels: split[0] };
                        conv.forward(&p, 1, h, w, act)
                    }))
                }),
            );
            let mut inputs: Vec<Input> = planes.iter().map(|&p| Input::Full(p)).collect();
            inputs[0] = Input::Resized { planes: Planes { data: &small, channels: split[0] }, height: hx, width: wx };
            report("x resized as read", time_ms(2, iters, || keep(conv.forward_inputs(&inputs, 1, h, w, act))));
            let conv6 = WinogradConv3x3::with_tile(WinogradTile::F6x6, c_in, c_out, &weight, &bias)?;
            let run = || keep(conv6.forward_inputs(&inputs, 1, h, w, act));
            report("x resized as read, F(6x6)", time_ms(2, iters, run));
        } else {
            let conv6 = WinogradConv3x3::with_tile(WinogradTile::F6x6, c_in, c_out, &weight, &bias)?;
            report("full size, F(6x6)", time_ms(2, iters, || keep(conv6.forward(&planes, 1, h, w, act))));
        }
        if let Some(e) = failed {
            return Err(e.into());
        }
    }
    Ok(())
}
