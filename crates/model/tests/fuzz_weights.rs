//! Fuzzing the weight readers: mutated safetensors files and random bytes, read as a state dict and as a whole
//! UDFNet checkpoint, give `Ok` or a typed error, never a panic, a hang or an unbounded allocation
//! (uwdepth_testkit::fuzz). The `.pth` reader is fuzzed with random bytes and mutated ZIP headers of a safetensors
//! seed only: the one real `.pth` (`uw_1.pth`, 63 MB) is too large to mutate thousands of times.
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;

use uwdepth_model::state_dict::StateDict;
use uwdepth_model::{UdfNet, default_device};
use uwdepth_testkit::fuzz::fuzz_file_parser;

/// Inputs per reader (the README's reliability table quotes these counts).
const INPUTS: usize = 3000;

fn small_safetensors() -> Vec<u8> {
    let weight: Vec<u8> = (0..12).flat_map(|i| (i as f32 * 0.25).to_le_bytes()).collect();
    let bias: Vec<u8> = (0..3).flat_map(|i| (i as f64).to_le_bytes()).collect();
    let counter = 7i64.to_le_bytes();
    let views = vec![
        (
            "decoder.conv1x1.weight",
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![3, 4], &weight).unwrap(),
        ),
        (
            "decoder.conv1x1.bias",
            safetensors::tensor::TensorView::new(safetensors::Dtype::F64, vec![3], &bias).unwrap(),
        ),
        (
            "num_batches_tracked",
            safetensors::tensor::TensorView::new(safetensors::Dtype::I64, vec![], &counter).unwrap(),
        ),
    ];
    safetensors::tensor::serialize(views, Some(HashMap::from([("format".to_string(), "pt".to_string())]))).unwrap()
}

#[test]
fn safetensors_state_dicts() {
    let report = fuzz_file_parser("safetensors", &[small_safetensors()], "safetensors", INPUTS, 7, StateDict::load);
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
}

#[test]
fn whole_checkpoints_and_pth_bytes() {
    let device = default_device();
    let report = fuzz_file_parser("udfnet-safetensors", &[small_safetensors()], "safetensors", INPUTS / 3, 8, |p| {
        UdfNet::load(p, &device)
    });
    assert_eq!(report.accepted, 0, "a 2-tensor file is no UDFNet: {report:?}");
    let report = fuzz_file_parser("pth", &[small_safetensors()], "pth", INPUTS / 3, 9, StateDict::load);
    assert_eq!(report.accepted, 0, "{report:?}");
}
