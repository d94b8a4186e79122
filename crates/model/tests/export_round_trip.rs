//! Export → import round trip: our safetensors has exactly the keys, shapes and dtypes of the authors'
//! `state_dict` (so their strict `load_state_dict` accepts it), a config JSON beside it, and reloads to the same
//! predictions.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use burn::tensor::Tensor;
use common::{input, values};
use uwdepth_model::export::Storage;
use uwdepth_model::state_dict::StateDict;
use uwdepth_model::{UdfNet, UdfNetConfig, default_device};
use uwdepth_testkit::{Fixture, reference_path};

#[test]
fn export_has_the_reference_layout_and_reloads_identically() {
    uwdepth_testkit::require_shared!("export_has_the_reference_layout_and_reloads_identically");
    let device = default_device();
    let (model, _) = UdfNet::load_for_export(&reference_path("uw_1.pth"), &device).unwrap();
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

/// A model loaded for inference on the CPU keeps its convolution weights only in the kernels' form: saving it is a
/// clear error that names the loader to use, and writes nothing.
#[test]
fn an_inference_model_refuses_to_save_and_names_the_export_loader() {
    uwdepth_testkit::require_shared!("an_inference_model_refuses_to_save_and_names_the_export_loader");
    let (model, _) = UdfNet::load(&reference_path("uw_1.pth"), &default_device()).unwrap();
    let dir = uwdepth_testkit::ScratchDir::new("export-refused");
    let path = dir.join("udfnet.safetensors");
    let err = model.save(&path).unwrap_err();
    assert!(matches!(err, uwdepth_model::ModelError::NotExportable(_)), "{err}");
    assert!(err.to_string().contains("UdfNet::load_for_export"), "{err}");
    assert!(model.exporter().is_err());
    assert!(!path.exists() && !dir.join("udfnet.json").exists());
}

/// Without `../shared`: a seeded random UDFNet in both inference forms. The export form keeps every weight and
/// saves; the plain inference form frees the decoder's 10.9 M plain weights (its kernels keep their own), gives
/// bit-identical depth, and refuses to export.
#[test]
fn the_inference_form_frees_the_decoder_weights_and_predicts_the_same() {
    let device = default_device();
    let sd = || {
        let mut sd = StateDict::from_tensors("random", BTreeMap::new()).with_default_init(5);
        sd.ensure("conv_out.0.weight", &[80, 48, 1, 1]);
        sd
    };
    let (lean, _) = UdfNet::from_state_dict(sd(), &device).unwrap();
    let (full, _) = UdfNet::from_state_dict_for_export(sd(), &device).unwrap();
    let floats = full.exporter().unwrap().floats().clone();
    let decoder: usize = floats
        .iter()
        .filter(|(k, _)| k.starts_with("decoder.") && k.ends_with(".weight"))
        .map(|(_, v)| v.data.len())
        .sum();
    assert_eq!(decoder, 10_933_440, "the decoder's convolution weights");
    assert!(matches!(lean.exporter(), Err(uwdepth_model::ModelError::NotExportable(_))));
    let rgb = Tensor::<4>::ones([1, 3, 256, 320], &device).mul_scalar(0.5);
    let prior = Tensor::<4>::ones([1, 2, 128, 160], &device);
    let depth = |m: &UdfNet| values(m.forward(rgb.clone(), prior.clone()).unwrap().depth_m);
    let (a, b) = (depth(&lean), depth(&full));
    assert!(a.iter().all(|v| v.is_finite()));
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "the two forms differ");
}

/// The f16 checkpoint: weight tensors (2-D and more) as F16, vectors as F32, the keys of the f32 file, under 52 %
/// of its size, and depth within 1 mm of the f32 model's on the fixture's example frame.
#[test]
fn f16_storage_halves_the_file_and_keeps_depth_within_a_millimetre() {
    uwdepth_testkit::require_shared!("f16_storage_halves_the_file_and_keeps_depth_within_a_millimetre");
    let device = default_device();
    let (model, _) = UdfNet::load_for_export(&reference_path("uw_1.pth"), &device).unwrap();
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
