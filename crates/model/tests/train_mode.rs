//! Train-mode forward pass against the reference's one-step fixture (`train_step.safetensors`, spec §12.1b):
//! BatchNorm with batch statistics (dropout p = 0) gives `train_prediction` / `train_bin_edges`, and the running
//! statistics of `features.0.1` after the pass (momentum 0.1, unbiased variance) match the fixture. An unfolded
//! model in eval mode gives the same prediction as the folded inference model.
#![allow(clippy::unwrap_used)]

mod common;

use burn::tensor::Tensor;
use common::input;
use uwdepth_model::{UdfNet, default_device};
use uwdepth_testkit::{Fixture, reference_path};

fn max_diff<const D: usize>(t: Tensor<D>, want: &[f32]) -> f32 {
    uwdepth_testkit::max_abs_diff(&common::values(t), want)
}

#[test]
fn train_mode_batch_norm_matches_the_reference_step() {
    uwdepth_testkit::require_shared!("train_mode_batch_norm_matches_the_reference_step");
    let fx = Fixture::load("train_step.safetensors");
    let device = default_device();
    let (mut model, _) = UdfNet::load_for_training(&reference_path("uw_1.pth"), &device).unwrap();
    let (out, stats) = model.forward_train(input(&fx, "rgb"), input(&fx, "prior"), 0.0).unwrap();
    assert_eq!(stats.len(), 52);
    let pred = max_diff(out.depth_m, &fx.tensor("train_prediction").f32());
    let edges = max_diff(out.bin_edges_m, &fx.tensor("train_bin_edges").f32());
    println!("train prediction max |diff| {pred:e}, edges {edges:e}");
    assert!(pred <= 1e-4 && edges <= 1e-5, "prediction {pred:e}, edges {edges:e}");

    model.update_running_stats(&stats, 0.1);
    let key = "encoder.original_model.features.0.1";
    let ex = model.exporter().unwrap();
    let floats = ex.floats();
    for stat in ["running_mean", "running_var"] {
        let got = &floats[&format!("{key}.{stat}")].data;
        let want = fx.tensor(&format!("after_step.{key}.{stat}")).f32();
        let max = uwdepth_testkit::max_abs_diff(got, &want);
        assert!(max <= 1e-5, "{stat}: {max:e}");
    }
}

#[test]
fn unfolded_eval_equals_folded_inference() {
    uwdepth_testkit::require_shared!("unfolded_eval_equals_folded_inference");
    let fx = Fixture::load("uw_1.safetensors");
    let device = default_device();
    let (folded, _) = UdfNet::load(&reference_path("uw_1.pth"), &device).unwrap();
    let (unfolded, _) = UdfNet::load_for_training(&reference_path("uw_1.pth"), &device).unwrap();
    let want = fx.tensor("prediction").f32();
    let a = max_diff(folded.forward(input(&fx, "rgb"), input(&fx, "prior")).unwrap().depth_m, &want);
    let b = max_diff(unfolded.forward(input(&fx, "rgb"), input(&fx, "prior")).unwrap().depth_m, &want);
    assert!(a <= 1e-5 && b <= 1e-5, "folded {a:e}, unfolded {b:e}");
    assert!(folded.forward_train(input(&fx, "rgb"), input(&fx, "prior"), 0.0).is_err());
    // Train-mode dropout changes the output but keeps it finite; an invalid probability is an error.
    let (with_dropout, _) = unfolded.forward_train(input(&fx, "rgb"), input(&fx, "prior"), 0.5).unwrap();
    let (without, _) = unfolded.forward_train(input(&fx, "rgb"), input(&fx, "prior"), 0.0).unwrap();
    let a = with_dropout.depth_m.into_data().try_into_vec::<f32>().unwrap();
    let b = without.depth_m.into_data().try_into_vec::<f32>().unwrap();
    assert!(a.iter().all(|v| v.is_finite()) && a != b);
    assert!(unfolded.forward_train(input(&fx, "rgb"), input(&fx, "prior"), 1.0).is_err());
}
