//! The FLSea folder layout (Randall et al. 2023) and the paper's split (spec §9).
//!
//! ```text
//! <root>/{canyons,red_sea}/<location>/<location>/imgs/<id>.tiff
//! <root>/{canyons,red_sea}/<location>/<location>/depth/<id>_SeaErra_abs_depth.tif
//! <root>/{canyons,red_sea}/<location>/<location>/imgs/matched_features/<id>_features.csv   (reference extractor)
//!   or                                          .../features/<id>_features.csv
//! ```
//! Sample order: locations sorted by name within each group, images sorted by name.

use std::path::{Path, PathBuf};

use crate::DataError;
use crate::index::{DatasetIndex, SampleFiles};

/// The two FLSea groups.
pub const GROUPS: [&str; 2] = ["canyons", "red_sea"];
/// The locations the paper tests on (all others are training data).
pub const TEST_LOCATIONS: [&str; 2] = ["u_canyon", "sub_pier"];
/// Suffix of FLSea's depth maps.
pub const DEPTH_SUFFIX: &str = "_SeaErra_abs_depth.tif";
/// Suffix of prior CSVs.
pub const FEATURES_SUFFIX: &str = "_features.csv";
/// Prior folders tried in order, relative to the location's inner folder.
pub const FEATURE_DIRS: [&str; 2] = ["imgs/matched_features", "features"];

/// Which locations to take.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// The 10 training locations of the paper.
    Train,
    /// u_canyon and sub_pier.
    Test,
    /// Every location found.
    All,
}

impl Split {
    fn includes(self, location: &str) -> bool {
        let is_test = TEST_LOCATIONS.contains(&location);
        match self {
            Self::Train => !is_test,
            Self::Test => is_test,
            Self::All => true,
        }
    }
}

/// Scans an FLSea root. Every image needs its depth map (or the dataset is incomplete: all missing depth maps are
/// reported at once); the prior CSV is optional per image.
pub fn read_flsea(root: &Path, split: Split) -> Result<DatasetIndex, DataError> {
    let source_name = root.display().to_string();
    let mut samples = Vec::new();
    let mut missing = Vec::new();
    let mut locations_seen = 0;
    for group in GROUPS {
        for location in sorted_dirs(&root.join(group))? {
            let name = location.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            if !split.includes(&name) {
                continue;
            }
            let inner = location.join(&name);
            let imgs = inner.join("imgs");
            if !imgs.is_dir() {
                continue;
            }
            locations_seen += 1;
            for rgb in sorted_files(&imgs, |n| n.ends_with(".tiff") || n.ends_with(".tif"))? {
                let id = rgb.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                let depth = inner.join("depth").join(format!("{id}{DEPTH_SUFFIX}"));
                if !depth.is_file() {
                    missing.push(depth.clone());
                }
                let features = FEATURE_DIRS
                    .iter()
                    .map(|d| inner.join(d).join(format!("{id}{FEATURES_SUFFIX}")))
                    .find(|p| p.is_file());
                samples.push(SampleFiles { rgb, depth: Some(depth), features });
            }
        }
    }
    if !missing.is_empty() {
        return Err(DataError::MissingFiles { source_name, missing });
    }
    if samples.is_empty() {
        let reason = if locations_seen == 0 {
            format!("no <group>/<location>/<location>/imgs folder for split {split:?} under {GROUPS:?}")
        } else {
            "no .tiff images".into()
        };
        return Err(DataError::Empty { source_name, reason });
    }
    Ok(DatasetIndex { source_name, samples })
}

fn read_dir_sorted(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let io = |e| DataError::Core(uwdepth_core::CoreError::io(dir, "list folder", e));
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir).map_err(io)?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    out.sort();
    Ok(out)
}

fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    Ok(read_dir_sorted(dir)?.into_iter().filter(|p| p.is_dir()).collect())
}

fn sorted_files(dir: &Path, keep: impl Fn(&str) -> bool) -> Result<Vec<PathBuf>, DataError> {
    Ok(read_dir_sorted(dir)?
        .into_iter()
        .filter(|p| p.is_file() && p.file_name().and_then(|n| n.to_str()).is_some_and(&keep))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    }

    fn layout(name: &str) -> uwdepth_testkit::ScratchDir {
        let root = uwdepth_testkit::ScratchDir::new(&format!("flsea-{name}"));
        for (group, loc, id) in
            [("canyons", "u_canyon", "16233"), ("red_sea", "pier_path", "1"), ("red_sea", "pier_path", "2")]
        {
            let inner = root.join(group).join(loc).join(loc);
            touch(&inner.join("imgs").join(format!("{id}.tiff")));
            touch(&inner.join("depth").join(format!("{id}{DEPTH_SUFFIX}")));
        }
        touch(&root.join("red_sea/pier_path/pier_path/features/1_features.csv"));
        root
    }

    #[test]
    fn split_selects_locations_and_features_are_optional() {
        let root = layout("split");
        let test = read_flsea(&root, Split::Test).unwrap();
        assert_eq!(test.samples.len(), 1);
        assert!(test.samples[0].rgb.ends_with("u_canyon/u_canyon/imgs/16233.tiff"));
        let train = read_flsea(&root, Split::Train).unwrap();
        assert_eq!(train.samples.len(), 2);
        assert!(train.samples[0].features.as_ref().unwrap().ends_with("features/1_features.csv"));
        assert_eq!(train.samples[1].features, None);
        assert_eq!(read_flsea(&root, Split::All).unwrap().samples.len(), 3);
    }

    #[test]
    fn missing_depth_maps_are_all_reported_and_empty_root_is_explained() {
        let root = layout("missing");
        std::fs::remove_file(root.join("red_sea/pier_path/pier_path/depth/1_SeaErra_abs_depth.tif")).unwrap();
        std::fs::remove_file(root.join("red_sea/pier_path/pier_path/depth/2_SeaErra_abs_depth.tif")).unwrap();
        let err = read_flsea(&root, Split::All).unwrap_err();
        assert!(matches!(&err, DataError::MissingFiles { missing, .. } if missing.len() == 2), "{err}");
        let empty = uwdepth_testkit::ScratchDir::new("flsea-empty-root");
        assert!(read_flsea(&empty, Split::All).unwrap_err().to_string().contains("no samples"));
    }
}
