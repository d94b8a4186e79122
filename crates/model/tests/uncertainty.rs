//! Per-pixel uncertainty σ (the spread of each pixel's bin distribution) on the reference checkpoint: the CPU
//! head kernel (folded model) and burn's tensor operations (unfolded model, no CPU head) agree, the depth is
//! unchanged by asking for σ, and σ is finite, non-negative and below the range of the bins. The kernel's formula
//! is checked against a closed form in `uwdepth-kernels` (`head::tests`).
#![allow(clippy::unwrap_used)]

mod common;

use common::{input, values};
use uwdepth_model::{UdfNet, default_device};
use uwdepth_testkit::{Fixture, reference_path};

#[test]
fn sigma_agrees_between_the_cpu_kernel_and_burn_and_leaves_depth_unchanged() {
    uwdepth_testkit::require_shared!("sigma_agrees_between_the_cpu_kernel_and_burn_and_leaves_depth_unchanged");
    let fx = Fixture::load("uw_1.safetensors");
    let device = default_device();
    let (folded, _) = UdfNet::load(&reference_path("uw_1.pth"), &device).unwrap();
    let (unfolded, _) = UdfNet::load_for_training(&reference_path("uw_1.pth"), &device).unwrap();
    let (rgb, prior) = (input(&fx, "rgb"), input(&fx, "prior"));

    let plain = values(folded.forward(rgb.clone(), prior.clone()).unwrap().depth_m);
    let kernel = folded.forward_with_uncertainty(rgb.clone(), prior.clone()).unwrap();
    assert_eq!(values(kernel.depth_m), plain, "asking for sigma changed the depth");
    assert!(folded.forward(rgb.clone(), prior.clone()).unwrap().sigma_m.is_none());
    let edges = values(kernel.bin_edges_m);
    let range_m = edges.last().unwrap() - edges[0];
    let sigma_kernel = values(kernel.sigma_m.unwrap());

    let burn = unfolded.forward_with_uncertainty(rgb, prior).unwrap();
    let sigma_burn = values(burn.sigma_m.unwrap());
    assert_eq!(sigma_kernel.len(), plain.len());
    assert!(sigma_kernel.iter().all(|s| s.is_finite() && *s >= 0.0 && *s <= range_m), "sigma out of range");
    let diff = uwdepth_testkit::max_abs_diff(&sigma_kernel, &sigma_burn);
    let mean = sigma_kernel.iter().sum::<f32>() / sigma_kernel.len() as f32;
    // Measured: 3.3e-7 m at a mean sigma of 0.21 m (the f32 softmax in two orders).
    assert!(diff <= 7e-7, "sigma: kernel and burn differ by {diff:e} m (mean {mean} m)");
    assert!(mean > 0.0, "a random-weight network is not certain of one bin");
}
