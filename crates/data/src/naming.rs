//! File naming rules of uwdepth's data: where a frame's prior file goes, and which file of a folder is a frame's
//! depth map.

use std::path::{Path, PathBuf};

use crate::flsea::{DEPTH_SUFFIX, FEATURES_SUFFIX};

/// Extensions of depth maps that `read_depth` reads.
pub const DEPTH_EXTENSIONS: [&str; 4] = ["tif", "tiff", "png", "npy"];

/// Where the priors of image `rgb` go: `<stem>_features.csv` in `out`, or without one in `features/` beside the
/// image's folder (as FLSea's loader reads them: `<location>/imgs/x.tiff` → `<location>/features/x_features.csv`).
pub fn prior_file_for(rgb: &Path, out: Option<&Path>) -> PathBuf {
    let stem = rgb.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = format!("{stem}{FEATURES_SUFFIX}");
    match out {
        Some(dir) => dir.join(name),
        None => {
            let image_dir = rgb.parent().unwrap_or(Path::new("."));
            image_dir.parent().unwrap_or(Path::new(".")).join("features").join(name)
        }
    }
}

/// The depth map of the image `stem` among `depths` (a folder's depth files), or why there is none. In order:
/// `<stem>.{tif,tiff,png,npy}`, `<stem>_SeaErra_abs_depth.tif` (FLSea, `uwdepth synth`),
/// `<stem>_depth.{tif,tiff,png,npy}`, else the only file named `<stem>_*`.
pub fn depth_for(stem: &str, depths: &[PathBuf]) -> Result<PathBuf, String> {
    let name_of = |p: &PathBuf| p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let find = |name: String| depths.iter().find(|p| name_of(p) == name).cloned();
    let exact = DEPTH_EXTENSIONS.iter().find_map(|ext| find(format!("{stem}.{ext}")));
    let flsea = || find(format!("{stem}{DEPTH_SUFFIX}"));
    let suffixed = || DEPTH_EXTENSIONS.iter().find_map(|ext| find(format!("{stem}_depth.{ext}")));
    let prefixed = || {
        let prefix = format!("{stem}_");
        let candidates: Vec<&PathBuf> = depths.iter().filter(|p| name_of(p).starts_with(&prefix)).collect();
        match candidates.as_slice() {
            [only] => Ok((*only).clone()),
            [] => Err(format!("no depth map {stem}.tif, {stem}_depth.tif, {stem}_*.tif (or .tiff, .png, .npy)")),
            [a, b, ..] => {
                Err(format!("{} depth maps named {stem}_* ({}, {}, ...)", candidates.len(), name_of(a), name_of(b)))
            }
        }
    };
    exact.or_else(flsea).or_else(suffixed).map_or_else(prefixed, Ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paths(names: &[&str]) -> Vec<PathBuf> {
        names.iter().map(|n| PathBuf::from("d").join(n)).collect()
    }

    #[test]
    fn depth_maps_are_found_by_the_documented_names_in_order() {
        let depths = paths(&["7.png", "7_depth.tif", "8_SeaErra_abs_depth.tif", "8_depth.tif", "9_depth.npy"]);
        assert_eq!(depth_for("7", &depths).unwrap(), PathBuf::from("d/7.png"));
        assert_eq!(depth_for("8", &depths).unwrap(), PathBuf::from("d/8_SeaErra_abs_depth.tif"));
        assert_eq!(depth_for("9", &depths).unwrap(), PathBuf::from("d/9_depth.npy"));
        let other = paths(&["3_gt.tif", "4_a.tif", "4_b.tif"]);
        assert_eq!(depth_for("3", &other).unwrap(), PathBuf::from("d/3_gt.tif"));
        assert!(depth_for("4", &other).unwrap_err().contains("2 depth maps named 4_*"));
        assert!(depth_for("5", &other).unwrap_err().contains("no depth map 5.tif"));
        // "1" is not a prefix of "10_depth.tif".
        assert!(depth_for("1", &paths(&["10_depth.tif"])).is_err());
    }

    #[test]
    fn prior_files_go_beside_the_image_folder_or_into_out() {
        let rgb = Path::new("/data/loc/imgs/0042.tiff");
        assert_eq!(prior_file_for(rgb, None), PathBuf::from("/data/loc/features/0042_features.csv"));
        assert_eq!(prior_file_for(rgb, Some(Path::new("o"))), PathBuf::from("o/0042_features.csv"));
    }
}
