//! `uwdepth prior-maps` end to end on the bundled example frames, and its handling of bad input.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth};

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_dense_priors::{PriorMapConfig, prior_maps};
use uwdepth_testkit::examples_dir;

#[test]
fn writes_maps_heatmaps_and_used_priors_for_every_example_frame() {
    let out = scratch("examples");
    let csv = examples_dir().join("dataset.csv");
    let run = uwdepth(&["prior-maps", "--dataset", s(&csv), "--out", s(&out)]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("12 frame(s) written"), "{stdout}");
    for i in 0..12 {
        for suffix in ["_s1.tif", "_s2.tif", "_s1.png", "_s2.png", "_priors_used.csv"] {
            assert!(out.join(format!("{i:04}{suffix}")).is_file(), "{i:04}{suffix} missing");
        }
    }
    // Frame 8 has 59 priors (fewer than 200), so all are used in file order: the written S1 equals the maps of
    // the CSV itself.
    let points = read_sparse_priors(&examples_dir().join("features/0008_features.csv")).unwrap().points;
    let want = prior_maps(&points, &PriorMapConfig::default()).unwrap();
    let s1 = read_depth(&out.join("0008_s1.tif")).unwrap();
    assert_eq!(s1.as_slice(), want.s1_depth_m.as_slice());
    let s2 = read_depth(&out.join("0008_s2.tif")).unwrap();
    assert_eq!(s2.as_slice(), want.s2_proximity.as_slice());
    let used = read_sparse_priors(&out.join("0008_priors_used.csv")).unwrap().points;
    assert_eq!(used, points);
    let heat = read_rgb(&out.join("0000_s1.png")).unwrap();
    assert_eq!((heat.width(), heat.height()), (320, 240));
    // Frame 0 has 410 priors: 200 are used.
    assert_eq!(read_sparse_priors(&out.join("0000_priors_used.csv")).unwrap().points.len(), 200);
}

#[test]
fn formats_and_fixed_range() {
    let out = scratch("formats");
    let csv = examples_dir().join("dataset.csv");
    let run = uwdepth(&["prior-maps", "--dataset", s(&csv), "--out", s(&out), "--format", "npy", "--range", "0.5:10"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert_eq!(read_depth(&out.join("0003_s1.npy")).unwrap().width(), 320);
    assert!(out.join("0003_s2.npy").is_file());
    let bad = uwdepth(&["prior-maps", "--dataset", s(&csv), "--out", s(&out), "--range", "10:1"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("NEAR < FAR"));
}

#[test]
fn missing_files_are_all_listed_and_a_corrupt_csv_skips_only_its_frame() {
    let dir = scratch("bad");
    let ex = examples_dir();
    std::fs::write(dir.join("broken.csv"), "row,column,depth\n1,2,x\n").unwrap();
    std::fs::write(dir.join("empty.csv"), "row,column,depth\n").unwrap();
    // One image under three names: outputs are named by stem, and one name three times would be refused.
    for name in ["good", "broken", "empty"] {
        std::fs::copy(ex.join("rgb/0000.tiff"), dir.join(format!("{name}.tiff"))).unwrap();
    }
    let index = format!(
        "good.tiff,{depth},{good}\nbroken.tiff,{depth},{broken}\nempty.tiff,{depth},{empty}\n",
        depth = s(&ex.join("depth/0000_depth.tif")),
        good = s(&ex.join("features/0000_features.csv")),
        broken = s(&dir.join("broken.csv")),
        empty = s(&dir.join("empty.csv")),
    );
    std::fs::write(dir.join("index.csv"), index).unwrap();
    let run = uwdepth(&["prior-maps", "--dataset", s(&dir.join("index.csv")), "--out", s(&dir.join("out"))]);
    let (stdout, stderr) = (String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("broken.csv: line 2"), "{stderr}");
    assert!(stderr.contains("all-zero null prior"), "{stderr}");
    assert!(stdout.contains("2 frame(s) written") && stdout.contains("1 skipped"), "{stdout}");

    std::fs::write(dir.join("missing.csv"), "a.tiff,a.tif,a.csv\nb.tiff,,\n").unwrap();
    let run = uwdepth(&["prior-maps", "--dataset", s(&dir.join("missing.csv")), "--out", s(&dir.join("out2"))]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(stderr.contains("4 file(s) missing") && stderr.contains("b.tiff"), "{stderr}");
}
