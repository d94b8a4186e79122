//! One reference training step (`train_step.safetensors`, spec §12.1b): from `uw_1.pth`, example frames 0 and 1,
//! train-mode BatchNorm, dropout off, the train objective with infguidance, one AdamW step. Checked: the loss
//! terms (1e-5 relative), the gradients of the 14 recorded parameters (1e-3 of each tensor's largest magnitude),
//! the AdamW update of those parameters, and the BatchNorm running statistics after the step.
//!
//! Two parameters sit on the deepest path (encoder block 17 → features 18/19 → the decoder's 1x1 conv), where the
//! gradient is 10⁴–10⁶ times smaller than elsewhere (max 1.1e-5 and 6.5e-7): there the f32 forward differences
//! (encoder features differ from the reference by ~1e-4 at the ReLU6 cap) dominate, and they are checked by the
//! relative L2 error of the whole tensor instead (measured 8.3e-3 and 2.3e-3) and a looser update agreement.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData};
use uwdepth_model::{Device, UdfNet, default_device};
use uwdepth_testkit::{Fixture, reference_path};
use uwdepth_train::loss::{PixelMask, bin_centers, objective};
use uwdepth_train::optim::{LEARNING_RATE, gradients_as_module, reference_adamw};

const LOSS_REL_TOL: f64 = 1e-5;
const GRAD_TOL_OF_MAX: f32 = 1e-3;
/// An AdamW first step moves every weight by about ±lr; ours must agree to 1 % of lr on nearly every element
/// (elements whose gradient is at the level of float noise may flip sign).
const UPDATE_TOL: f32 = 0.01 * LEARNING_RATE as f32;
const UPDATE_AGREEMENT: f64 = 0.999;
/// The deep-path parameters (see the module docs), their relative L2 gradient error bound and update agreement.
const DEEP_PATH: [&str; 2] = ["encoder.original_model.features.17.conv.1.0.weight", "decoder.conv1x1.weight"];
const DEEP_PATH_GRAD_REL_L2: f64 = 1e-2;
const DEEP_PATH_UPDATE_AGREEMENT: f64 = 0.97;

fn input(fx: &Fixture, key: &str, device: &Device) -> Tensor<4> {
    let t = fx.tensor(key);
    Tensor::from_data(TensorData::new(t.f32(), t.shape.clone()), device)
}

fn floats(model: &UdfNet) -> BTreeMap<String, Vec<f32>> {
    model.exporter().unwrap().floats().iter().map(|(k, v)| (k.clone(), v.data.clone())).collect()
}

#[test]
fn one_training_step_matches_the_reference() {
    uwdepth_testkit::require_shared!("one_training_step_matches_the_reference");
    let fx = Fixture::load("train_step.safetensors");
    let device = default_device().autodiff();
    let (model, _) = UdfNet::load_for_training(&reference_path("uw_1.pth"), &device).unwrap();
    let before = floats(&model);
    let target = input(&fx, "target", &device);
    let mask_values: Vec<bool> = fx.tensor("mask").bytes.iter().map(|&v| v != 0).collect();
    let mask = PixelMask::from_bools(&mask_values, target.dims(), &device).unwrap();

    let (out, stats) = model.forward_train(input(&fx, "rgb", &device), input(&fx, "prior", &device), 0.0).unwrap();
    let centers = bin_centers(&out.bin_edges_m);
    let obj = objective(&out.depth_m, &target, &centers, &mask, true).unwrap();
    for (term, key) in [
        (&obj.silog, "loss_silog_inf"),
        (&obj.chamfer, "loss_chamfer"),
        (&obj.l2, "loss_l2_inf"),
        (&obj.total, "loss_objective_train"),
    ] {
        let got = f64::from(term.clone().into_scalar::<f32>());
        let want = fx.tensor(key).scalar();
        let rel = (got - want).abs() / want.abs();
        println!("{key}: {got} vs {want} (rel {rel:e})");
        assert!(rel <= LOSS_REL_TOL, "{key}: {got} vs {want} (rel {rel:e})");
    }

    let grads = GradientsParams::from_grads(obj.total.backward(), &model);
    let grad_floats = floats(&gradients_as_module(model.clone(), &grads));
    let mut optim = reference_adamw();
    let mut model = optim.step(LEARNING_RATE, model, grads);
    model.update_running_stats(&stats, 0.1);
    let after = floats(&model);

    let keys: Vec<String> = fx.keys().iter().filter_map(|k| k.strip_prefix("grad.").map(str::to_string)).collect();
    assert_eq!(keys.len(), 14);
    let mut failures = Vec::new();
    for key in &keys {
        let want = fx.tensor(&format!("grad.{key}")).f32();
        let got = &grad_floats[key];
        let max = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let diff = uwdepth_testkit::max_abs_diff(got, &want);
        let norm = |v: &[f32]| v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
        let err: Vec<f32> = got.iter().zip(&want).map(|(a, b)| a - b).collect();
        let rel_l2 = norm(&err) / norm(&want);
        println!("grad {key}: max |diff| {diff:e} of max {max:e}; relative L2 error {rel_l2:e}");
        let deep = DEEP_PATH.contains(&key.as_str());
        if (!deep && diff > GRAD_TOL_OF_MAX * max) || (deep && rel_l2 > DEEP_PATH_GRAD_REL_L2) {
            failures.push(format!("grad {key}: max |diff| {diff:e}, tensor max {max:e}, relative L2 {rel_l2:e}"));
        }

        let want_after = fx.tensor(&format!("after_step.{key}")).f32();
        let (b, a) = (&before[key], &after[key]);
        let agree = (0..b.len()).filter(|&i| ((a[i] - b[i]) - (want_after[i] - b[i])).abs() <= UPDATE_TOL).count();
        let frac = agree as f64 / b.len() as f64;
        let worst = uwdepth_testkit::max_abs_diff(a, &want_after);
        println!("step {key}: {:.4} % of updates within 1 % of lr, max |diff| {worst:e}", 100.0 * frac);
        let needed = if deep { DEEP_PATH_UPDATE_AGREEMENT } else { UPDATE_AGREEMENT };
        if frac < needed {
            failures.push(format!("step {key}: only {frac} of the updates agree"));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    for stat in ["running_mean", "running_var"] {
        let key = format!("encoder.original_model.features.0.1.{stat}");
        let want = fx.tensor(&format!("after_step.{key}")).f32();
        let diff = uwdepth_testkit::max_abs_diff(&after[&key], &want);
        assert!(diff <= 1e-5, "{stat}: {diff:e}");
    }
}
