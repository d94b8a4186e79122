//! The bundled example frames load end to end, and a frame whose ground truth is all invalid is an error for that
//! sample only.
#![allow(clippy::unwrap_used)]

use uwdepth_core::io::depth::{DepthFormat, write_depth};
use uwdepth_core::{CoreError, DepthMap};
use uwdepth_data::index::read_index_csv;
use uwdepth_data::{DataError, DatasetIndex, LoadOptions, SampleFiles, load_all, load_sample};
use uwdepth_testkit::{Fixture, examples_dir};

#[test]
fn every_example_frame_loads_with_reference_shapes() {
    let index = read_index_csv(&examples_dir().join("dataset.csv")).unwrap();
    index.check_files_exist().unwrap();
    assert_eq!(index.samples.len(), 12);
    for (i, files) in index.samples.iter().enumerate() {
        let s = load_sample(files, i, &LoadOptions::default()).unwrap();
        assert_eq!((s.rgb.width(), s.rgb.height()), (640, 480));
        assert_eq!(s.original_size, (968, 608));
        let t = s.target.unwrap();
        assert_eq!((t.depth_m.width(), t.depth_m.height()), (320, 240));
        assert!(!s.prior_maps.is_null());
        assert!(s.priors.len() <= 200 && !s.priors.is_empty());
    }
}

#[test]
fn frame0_target_matches_reference() {
    uwdepth_testkit::require_shared!("frame0_target_matches_reference");
    let index = read_index_csv(&examples_dir().join("dataset.csv")).unwrap();
    let s = load_sample(&index.samples[0], 0, &LoadOptions::default()).unwrap();
    let fx = Fixture::load("uw_1.safetensors");
    assert_eq!(s.target.unwrap().depth_m.as_slice(), &fx.tensor("target").f32()[..]);
    assert_eq!(s.rgb.as_raw(), &fx.tensor("rgb_u8_hwc").bytes[..]);
}

#[test]
fn all_invalid_ground_truth_is_a_per_sample_error() {
    let dir = uwdepth_testkit::ScratchDir::new("allinvalid");
    let depth = dir.join("zero_depth.tif");
    write_depth(&depth, &DepthMap::filled(968, 608, 0.0).unwrap(), DepthFormat::Tiff).unwrap();
    let files = SampleFiles { rgb: examples_dir().join("rgb/0000.tiff"), depth: Some(depth), features: None };
    let err = load_sample(&files, 0, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err, DataError::Core(CoreError::NoValidDepth { .. })), "{err}");
    assert!(err.to_string().contains("zero_depth.tif"));
    // In a dataset, the bad frame is reported and skipped; the others load.
    let good = read_index_csv(&examples_dir().join("dataset.csv")).unwrap().samples[1].clone();
    let index = DatasetIndex { source_name: "test".into(), samples: vec![good.clone(), files, good] };
    let (loaded, skipped) = load_all(&index, &LoadOptions::default());
    assert_eq!(loaded.len(), 2);
    assert_eq!((skipped.len(), skipped[0].index), (1, 1));
}

#[test]
fn prior_subsets_are_seeded() {
    let index = read_index_csv(&examples_dir().join("dataset.csv")).unwrap();
    let opts = |seed| LoadOptions { seed, ..LoadOptions::default() };
    // Frame 0 has 410 rows, so a subset of 200 is drawn.
    let a = load_sample(&index.samples[0], 0, &opts(1)).unwrap();
    let b = load_sample(&index.samples[0], 0, &opts(1)).unwrap();
    let c = load_sample(&index.samples[0], 0, &opts(2)).unwrap();
    assert_eq!(a.priors, b.priors);
    assert_ne!(a.priors, c.priors);
    assert_eq!(a.priors.len(), 200);
}
