//! Initialisation for training: from scratch (PyTorch's defaults, seeded) and from a torchvision MobileNetV2
//! state dict (here: uw_1's encoder with torchvision's key names) with the rest random.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use burn::tensor::Tensor;
use uwdepth_model::init::ENCODER_PREFIX;
use uwdepth_model::state_dict::StateDict;
use uwdepth_model::{UdfNet, default_device};
use uwdepth_testkit::reference_path;

#[test]
fn random_and_pretrained_encoder_initialisation() {
    uwdepth_testkit::require_shared!("random_and_pretrained_encoder_initialisation");
    let device = default_device();
    let (a, report) = UdfNet::init_for_training(None, 80, 7, &device).unwrap();
    assert!(report.unexpected.is_empty());
    let (b, _) = UdfNet::init_for_training(None, 80, 7, &device).unwrap();
    let (c, _) = UdfNet::init_for_training(None, 80, 8, &device).unwrap();
    let key = "decoder.up5.convA.weight";
    let w = |m: &UdfNet| m.exporter().unwrap().floats()[key].data.clone();
    assert!(w(&a) == w(&b), "same seed, same weights");
    assert!(w(&a) != w(&c), "another seed, other weights");
    let rgb = Tensor::<4>::ones([1, 3, 256, 320], &device).mul_scalar(0.5);
    let prior = Tensor::<4>::ones([1, 2, 128, 160], &device);
    let (out, _) = a.forward_train(rgb, prior, 0.0).unwrap();
    let depth = out.depth_m.into_data().try_into_vec::<f32>().unwrap();
    assert!(depth.iter().all(|v| v.is_finite() && *v > 0.0));

    // A torchvision-style state dict: the encoder of uw_1 without UDFNet's prefix.
    let reference = StateDict::load(&reference_path("uw_1.pth")).unwrap();
    let reference_floats = {
        let (m, _) = UdfNet::from_state_dict_for_training(reference, &device).unwrap();
        m.exporter().unwrap().floats().clone()
    };
    let torchvision: BTreeMap<_, _> = reference_floats
        .iter()
        .filter_map(|(k, v)| k.strip_prefix(ENCODER_PREFIX).map(|k| (k.to_string(), v.clone())))
        .collect();
    let dir = uwdepth_testkit::ScratchDir::new("init");
    let path = dir.join("mobilenet_v2.safetensors");
    let mut ex = uwdepth_model::export::Exporter::default();
    for (k, v) in torchvision {
        ex.put(k, v);
    }
    ex.write(&path, BTreeMap::new(), uwdepth_model::export::Storage::F32).unwrap();
    let (m, _) = UdfNet::init_for_training(Some(&path), 80, 7, &device).unwrap();
    let floats = m.exporter().unwrap().floats().clone();
    let enc = format!("{ENCODER_PREFIX}features.17.conv.1.0.weight");
    assert!(floats[&enc].data == reference_floats[&enc].data, "the encoder is the given one");
    assert!(floats[key].data == w(&a), "the rest is the seeded random init, whatever else was given");
}
