//! Fuzzing the weight readers: mutated safetensors files and random bytes, read as a state dict and as a whole
//! UDFNet checkpoint, give `Ok` or a typed error, never a panic, a hang or an unbounded allocation
//! (uwdepth_testkit::fuzz). The `.pth` reader is fuzzed with random bytes, mutated ZIP headers of a safetensors seed,
//! and the authors' own pickle (`uw_1.pth`'s `data.pkl`, mutated) inside the checkpoint's ZIP layout with its
//! storages emptied (the 63 MB file itself is too large to mutate thousands of times).
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;

use uwdepth_model::state_dict::StateDict;
use uwdepth_model::{UdfNet, default_device};
use uwdepth_testkit::fuzz::fuzz_file_parser;
use uwdepth_testkit::{ScratchDir, reference_path, require_shared};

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

/// ZIP entries: name and bytes.
type Entries = Vec<(String, Vec<u8>)>;

/// `uw_1.pth`'s entries, storages emptied: the pickle's name and bytes, and every other entry.
fn pth_layout() -> (String, Vec<u8>, Entries) {
    let file = std::fs::File::open(reference_path("uw_1.pth")).unwrap();
    let mut archive = zip::ZipArchive::new(file).unwrap();
    let (mut pickle, mut others) = (None, Vec::new());
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).unwrap();
        let name = entry.name().unwrap().to_string();
        let mut bytes = Vec::new();
        if name.ends_with("data.pkl") || !name.contains("/data/") {
            std::io::Read::read_to_end(&mut entry, &mut bytes).unwrap();
        }
        if name.ends_with("data.pkl") {
            pickle = Some((name, bytes));
        } else {
            others.push((name, bytes));
        }
    }
    let (name, bytes) = pickle.unwrap();
    (name, bytes, others)
}

/// A `.pth` with `pickle` as its `data.pkl` and the other entries of `layout` (stored, as torch.save writes them).
fn write_pth(path: &std::path::Path, pickle_name: &str, pickle: &[u8], others: &[(String, Vec<u8>)]) {
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    zip.start_file(pickle_name, options).unwrap();
    std::io::Write::write_all(&mut zip, pickle).unwrap();
    for (name, bytes) in others {
        zip.start_file(name, options).unwrap();
        std::io::Write::write_all(&mut zip, bytes).unwrap();
    }
    zip.finish().unwrap();
}

#[test]
fn the_authors_pickle_mutated_inside_a_pth() {
    require_shared!("the_authors_pickle_mutated_inside_a_pth");
    let (pickle_name, pickle, others) = pth_layout();
    let dir = ScratchDir::new("fuzz-pth-pickle");
    let pth = dir.join("input.pth");
    // Unmutated, the layout is read up to the empty storages, which are refused.
    write_pth(&pth, &pickle_name, &pickle, &others);
    let err = StateDict::load(&pth).unwrap_err().to_string();
    assert!(err.contains("input.pth") && err.contains("only 0 are available"), "{err}");
    let report = fuzz_file_parser("pth-pickle", &[pickle], "pkl", INPUTS / 3, 11, |p| {
        write_pth(&pth, &pickle_name, &std::fs::read(p).unwrap(), &others);
        StateDict::load(&pth)
    });
    assert_eq!(report.accepted, 0, "no storage holds data: {report:?}");
}
