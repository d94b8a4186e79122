//! Export → import round trip: our safetensors has exactly the keys, shapes and dtypes of the authors'
//! `state_dict` (so their strict `load_state_dict` accepts it), a config JSON beside it, and reloads to the same
//! predictions.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use common::{input, values};
use uwdepth_model::export::Storage;
use uwdepth_model::{UdfNet, UdfNetConfig, default_device};
use uwdepth_testkit::{Fixture, reference_path};

#[test]
fn export_has_the_reference_layout_and_reloads_identically() {
    uwdepth_testkit::require_shared!("export_has_the_reference_layout_and_reloads_identically");
    let device = default_device();
    let (model, _) = UdfNet::load(&reference_path("uw_1.pth"), &device).unwrap();
    let dir = uwdepth_testkit::ScratchDir::new("export");
    let path = dir.join("udfnet.safetensors");
    model.save(&path).unwrap();

    // Same keys, shapes and dtypes as the authors' torch.save(state_dict).
    let reference = pytorch_reader::PytorchReader::new(reference_path("uw_1.pth")).unwrap();
    let want: BTreeMap<String, (Vec<usize>, bool)> = reference
        .tensors()
        .iter()
        .map(|(k, t)| (k.clone(), (t.shape().to_vec(), t.dtype() == pytorch_reader::DType::I64)))
        .collect();
    let bytes = std::fs::read(&path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let got: BTreeMap<String, (Vec<usize>, bool)> = st
        .tensors()
        .into_iter()
        .map(|(k, v)| (k, (v.shape().to_vec(), v.dtype() == safetensors::Dtype::I64)))
        .collect();
    assert_eq!(got.len(), 399);
    assert_eq!(got, want);

    let config: UdfNetConfig =
        serde_json::from_str(&std::fs::read_to_string(dir.join("udfnet.json")).unwrap()).unwrap();
    assert_eq!(config, UdfNetConfig { n_bins: 80 });

    let (reloaded, report) = UdfNet::load(&path, &device).unwrap();
    assert!(report.unexpected.is_empty());
    let fx = Fixture::load("uw_1.safetensors");
    let a = model.forward(input(&fx, "rgb"), input(&fx, "prior")).unwrap();
    let b = reloaded.forward(input(&fx, "rgb"), input(&fx, "prior")).unwrap();
    let (a, b) =
        (a.depth_m.into_data().try_into_vec::<f32>().unwrap(), b.depth_m.into_data().try_into_vec::<f32>().unwrap());
    let max = uwdepth_testkit::max_abs_diff(&a, &b);
    assert!(max <= 1e-6, "reloaded prediction differs by {max:e}");
    let want_pred = fx.tensor("prediction").f32();
    let max_ref = uwdepth_testkit::max_abs_diff(&b, &want_pred);
    assert!(max_ref <= 1e-5, "reloaded prediction is {max_ref:e} from the reference");
}

/// The f16 checkpoint: weight tensors (2-D and more) as F16, vectors as F32, the keys of the f32 file, under 52 %
/// of its size, and depth within 1 mm of the f32 model's on the fixture's example frame.
#[test]
fn f16_storage_halves_the_file_and_keeps_depth_within_a_millimetre() {
    uwdepth_testkit::require_shared!("f16_storage_halves_the_file_and_keeps_depth_within_a_millimetre");
    let device = default_device();
    let (model, _) = UdfNet::load(&reference_path("uw_1.pth"), &device).unwrap();
    let dir = uwdepth_testkit::ScratchDir::new("export-f16");
    let (full, half) = (dir.join("f32.safetensors"), dir.join("f16.safetensors"));
    model.save(&full).unwrap();
    model.save_as(&half, Storage::F16).unwrap();
    let (full_bytes, half_bytes) = (std::fs::read(&full).unwrap(), std::fs::read(&half).unwrap());
    let ratio = half_bytes.len() as f64 / full_bytes.len() as f64;
    assert!(ratio <= 0.52, "f16 file is {ratio} of the f32 one");
    let (a, b) = (
        safetensors::SafeTensors::deserialize(&full_bytes).unwrap(),
        safetensors::SafeTensors::deserialize(&half_bytes).unwrap(),
    );
    assert_eq!(a.names().len(), b.names().len());
    for (name, view) in b.tensors() {
        let want = match a.tensor(&name).unwrap().dtype() {
            safetensors::Dtype::F32 if view.shape().len() >= 2 => safetensors::Dtype::F16,
            other => other,
        };
        assert_eq!(view.dtype(), want, "{name}");
    }

    let (reloaded, report) = UdfNet::load(&half, &device).unwrap();
    assert!(report.unexpected.is_empty());
    let fx = Fixture::load("uw_1.safetensors");
    let depth = |m: &UdfNet| m.forward(input(&fx, "rgb"), input(&fx, "prior")).unwrap().depth_m;
    let (a, b) = (values(depth(&model)), values(depth(&reloaded)));
    let max = uwdepth_testkit::max_abs_diff(&a, &b);
    eprintln!("f16 file {} bytes ({ratio:.3} of f32), depth moved by at most {max:e} m", half_bytes.len());
    assert!(max <= 1e-3, "f16 weights move the depth by {max} m");
}
