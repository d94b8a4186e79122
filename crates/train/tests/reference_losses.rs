//! The losses against `losses.safetensors` (spec §12.2): every loss value bit-identical (as docs/fidelity.md says), the
//! MARE metric within 2.5e-7 relative (measured 1.2e-7), and the gradients of the train and validation objectives
//! with respect to the prediction and the bin centres within 2e-7 of each tensor's largest magnitude (measured
//! 9.7e-8 and 8.7e-8).
#![allow(clippy::unwrap_used)]

use burn::tensor::{Tensor, TensorData};
use uwdepth_model::{Device, default_device};
use uwdepth_testkit::Fixture;
use uwdepth_train::loss::{self, PixelMask, objective};

/// Loss values are bit-identical to the fixture.
const LOSS_REL_TOL: f64 = 0.0;
/// MARE, a metric computed in another order than the reference's, differs in the last bit (1.2e-7 measured).
const MARE_REL_TOL: f64 = 2.5e-7;
const GRAD_TOL_OF_MAX: f32 = 2e-7;

fn scalar(t: Tensor<1>) -> f64 {
    f64::from(t.into_scalar::<f32>())
}

fn close_within(got: f64, want: f64, what: &str, tol: f64) {
    let rel = (got - want).abs() / want.abs();
    println!("{what}: {got} vs {want} (rel {rel:e})");
    assert!(rel <= tol, "{what}: got {got}, want {want} (rel {rel:e})");
}

fn close(got: f64, want: f64, what: &str) {
    close_within(got, want, what, LOSS_REL_TOL);
}

fn tensor<const D: usize>(fx: &Fixture, key: &str, device: &Device) -> Tensor<D> {
    let t = fx.tensor(key);
    let shape: [usize; D] = t.shape.clone().try_into().unwrap();
    Tensor::from_data(TensorData::new(t.f32(), shape), device)
}

fn mask(fx: &Fixture, device: &Device) -> PixelMask {
    let m: Vec<bool> = fx.tensor("mask").bytes.iter().map(|&v| v != 0).collect();
    PixelMask::from_bools(&m, [2, 1, 24, 32], device).unwrap()
}

fn check_grad<const D: usize>(got: Tensor<D>, want: &[f32], what: &str) {
    let got = got.into_data().try_into_vec::<f32>().unwrap();
    let max = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let diff = uwdepth_testkit::max_abs_diff(&got, want);
    println!("{what}: max |diff| {diff:e} of max {max:e}");
    assert!(diff <= GRAD_TOL_OF_MAX * max, "{what}: max |diff| {diff:e}, tensor max {max:e}");
}

#[test]
fn loss_values_match_the_reference() {
    uwdepth_testkit::require_shared!("loss_values_match_the_reference");
    let fx = Fixture::load("losses.safetensors");
    let device = default_device();
    let pred: Tensor<4> = tensor(&fx, "pred", &device);
    let target: Tensor<4> = tensor(&fx, "target", &device);
    let centers: Tensor<2> = tensor(&fx, "bin_centers", &device);
    let m = mask(&fx, &device);
    let want = |k: &str| fx.tensor(k).scalar();
    let silog = |l, s, mask: &PixelMask| scalar(loss::silog(&pred, &target, mask, l, s).unwrap());
    close(silog(0.85, 10.0, &m), want("loss_silog"), "silog");
    close(silog(0.0, 1.0, &m), want("silog_c0_s1"), "silog λ=0 β=1");
    close(silog(1.0, 1.0, &m), want("silog_c1_s1"), "silog λ=1 β=1");
    close(scalar(loss::rmse(&pred, &target, &m).unwrap()), want("loss_l2"), "l2");
    close_within(scalar(loss::mare(&pred, &target, &m).unwrap()), want("mare"), "mare", MARE_REL_TOL);
    close(scalar(loss::chamfer(&target, &centers, &m).unwrap()), want("loss_chamfer"), "chamfer");
    let val = objective(&pred, &target, &centers, &m, false).unwrap();
    close(scalar(val.total), want("loss_objective_val"), "objective val");
    let train = objective(&pred, &target, &centers, &m, true).unwrap();
    close(scalar(train.silog), want("loss_silog_with_infguidance"), "silog with infguidance");
    close(scalar(train.l2), want("loss_l2_with_infguidance"), "l2 with infguidance");
    close(scalar(train.total), want("loss_objective_train"), "objective train");
}

#[test]
fn objective_gradients_match_the_reference() {
    uwdepth_testkit::require_shared!("objective_gradients_match_the_reference");
    let fx = Fixture::load("losses.safetensors");
    let device = default_device().autodiff();
    for (inf_guidance, name) in [(true, "train"), (false, "val")] {
        let pred: Tensor<4> = tensor::<4>(&fx, "pred", &device).require_grad();
        let centers: Tensor<2> = tensor::<2>(&fx, "bin_centers", &device).require_grad();
        let target: Tensor<4> = tensor(&fx, "target", &device);
        let m = mask(&fx, &device);
        let obj = objective(&pred, &target, &centers, &m, inf_guidance).unwrap();
        let grads = obj.total.backward();
        let want_pred = fx.tensor(&format!("grad_pred_objective_{name}")).f32();
        let want_centers = fx.tensor(&format!("grad_bin_centers_objective_{name}")).f32();
        check_grad(pred.grad(&grads).unwrap(), &want_pred, &format!("d {name} / d pred"));
        check_grad(centers.grad(&grads).unwrap(), &want_centers, &format!("d {name} / d centers"));
    }
}

#[test]
fn a_batch_without_invalid_pixels_skips_the_infguidance_terms() {
    let device = default_device();
    let pred = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [1, 1, 2, 2]), &device);
    let target = Tensor::<4>::from_data(TensorData::new(vec![1.5f32, 2.0, 2.5, 4.5], [1, 1, 2, 2]), &device);
    let centers = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 3.0], [1, 2]), &device);
    let all_valid = PixelMask::from_bools(&[true; 4], [1, 1, 2, 2], &device).unwrap();
    let train = scalar(objective(&pred, &target, &centers, &all_valid, true).unwrap().total);
    let val = scalar(objective(&pred, &target, &centers, &all_valid, false).unwrap().total);
    assert!(train.is_finite());
    assert_eq!(train, val);
    let none_valid = PixelMask::from_bools(&[false; 4], [1, 1, 2, 2], &device).unwrap();
    assert!(objective(&pred, &target, &centers, &none_valid, true).is_err());
}
