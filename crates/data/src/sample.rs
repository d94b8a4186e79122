//! Loading one sample exactly as the reference `Dataset.__getitem__` does without augmentation (spec §2).

use std::path::Path;

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_core::resize::pillow;
use uwdepth_core::rng::SplitMix64;
use uwdepth_core::validity::{Target, replace_invalid_with_max};
use uwdepth_core::{DepthMap, RgbImage, SparsePoint};
use uwdepth_dense_priors::{
    DEFAULT_MAX_PRIORS, PriorMapConfig, PriorMaps, REFERENCE_HEIGHT, REFERENCE_WIDTH, prior_maps, select_priors,
};

use crate::DataError;
use crate::index::SampleFiles;

/// Network input width (spec §2.2).
pub const INPUT_WIDTH: usize = 640;
/// Network input height.
pub const INPUT_HEIGHT: usize = 480;

/// How samples are loaded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadOptions {
    /// RGB size fed to the network `(width, height)`.
    pub input_size: (usize, usize),
    /// Prior grid (its size is also the target's size).
    pub prior: PriorMapConfig,
    /// At most this many priors per frame (random subset, [`select_priors`]).
    pub max_priors: usize,
    /// Seed of the prior subsets; sample `i` uses a seed derived from `(seed, i)`.
    pub seed: u64,
}

impl Default for LoadOptions {
    /// The reference: 640x480 input, 240x320 priors and target, σ = 10 px, 200 priors; seed 0.
    fn default() -> Self {
        Self {
            input_size: (INPUT_WIDTH, INPUT_HEIGHT),
            prior: PriorMapConfig::default(),
            max_priors: DEFAULT_MAX_PRIORS,
            seed: 0,
        }
    }
}

/// A loaded sample.
#[derive(Clone, Debug)]
pub struct Sample {
    /// The name (RGB file stem).
    pub stem: String,
    /// RGB at the input size (Pillow bicubic).
    pub rgb: RgbImage,
    /// The size of the original RGB image `(width, height)`.
    pub original_size: (usize, usize),
    /// Ground truth at the prior grid size (Pillow nearest, invalid pixels replaced by the max), if a depth file
    /// was given.
    pub target: Option<Target>,
    /// The priors used (after dropping unusable rows and subsetting), in the order given to the maps.
    pub priors: Vec<SparsePoint>,
    /// Prior CSV rows dropped for a depth ≤ 0 or non-finite.
    pub dropped_priors: usize,
    /// The S1/S2 maps; the null prior when there were no usable priors or no prior file.
    pub prior_maps: PriorMaps,
}

/// The prior-subset seed of sample `index`: independent streams per sample, reproducible for a given `seed`.
pub fn sample_seed(seed: u64, index: usize) -> u64 {
    let mut rng = SplitMix64::new(seed);
    let base = rng.next_u64();
    SplitMix64::new(base ^ (index as u64)).next_u64()
}

/// The priors of one sample as the network gets them.
#[derive(Clone, Debug, PartialEq)]
pub struct SelectedPriors {
    /// The selected points, in the order given to the maps.
    pub points: Vec<SparsePoint>,
    /// Usable rows in the file (before subsetting).
    pub available: usize,
    /// Rows dropped for a depth ≤ 0 or non-finite.
    pub dropped: usize,
}

/// Reads the prior CSV of sample `index` (none: no priors), maps it into `options.prior`'s grid ([`to_grid`]) and
/// takes its seeded subset of at most `options.max_priors` points. Every command that builds prior maps goes through this, so they agree on the subset.
pub fn load_priors(files: &SampleFiles, index: usize, options: &LoadOptions) -> Result<SelectedPriors, DataError> {
    let (all, dropped) = read_all_priors(files)?;
    let all = to_grid(all, &options.prior);
    Ok(SelectedPriors { points: subset(&all, index, options), available: all.len(), dropped })
}

/// Every usable prior of the sample's CSV in file order, and the number of rows dropped (none without a file).
fn read_all_priors(files: &SampleFiles) -> Result<(Vec<SparsePoint>, usize), DataError> {
    match &files.features {
        Some(path) => {
            let read = read_sparse_priors(path)?;
            Ok((read.points, read.dropped))
        }
        None => Ok((Vec::new(), 0)),
    }
}

/// The seeded subset of sample `index`.
fn subset(all: &[SparsePoint], index: usize, options: &LoadOptions) -> Vec<SparsePoint> {
    select_priors(all, options.max_priors, sample_seed(options.seed, index))
}

/// Prior files give positions in the reference's 240x320 grid (the prior CSV format, whatever the network's input
/// size); a network input of another size has its own grid, half its size, into which [`load_sample_full`] maps
/// them pixel centre to pixel centre: `(row + 0.5) · height / 240 − 0.5`, likewise for columns. The reference grid leaves them as
/// they are, bit for bit.
pub fn to_grid(mut priors: Vec<SparsePoint>, grid: &PriorMapConfig) -> Vec<SparsePoint> {
    if (grid.height, grid.width) == (REFERENCE_HEIGHT, REFERENCE_WIDTH) {
        return priors;
    }
    let row_scale = grid.height as f64 / REFERENCE_HEIGHT as f64;
    let col_scale = grid.width as f64 / REFERENCE_WIDTH as f64;
    for p in &mut priors {
        p.row = (p.row + 0.5) * row_scale - 0.5;
        p.col = (p.col + 0.5) * col_scale - 0.5;
    }
    priors
}

/// Loads sample `index` of a dataset. Fails (for this sample only) when a file is missing or corrupt, or when the
/// ground truth has no valid pixel.
pub fn load_sample(files: &SampleFiles, index: usize, options: &LoadOptions) -> Result<Sample, DataError> {
    Ok(load_sample_full(files, index, options)?.sample)
}

/// A sample with what [`load_sample`] reads and then drops: the ground truth at its own resolution and every
/// usable prior of the CSV (evaluation at full resolution, training with fresh prior subsets per epoch).
#[derive(Clone, Debug)]
pub struct FullSample {
    /// The sample as [`load_sample`] returns it.
    pub sample: Sample,
    /// The depth file's map at its own resolution (0 = invalid), if a depth file was given.
    pub depth_m: Option<DepthMap>,
    /// Every usable prior of the CSV, in file order (empty without a prior file).
    pub all_priors: Vec<SparsePoint>,
}

/// How far the aspect ratio of a ground-truth depth map may be from its image's (a share of the image's): depth at
/// half or a quarter of the image's resolution is scaled, but a map of another shape would be stretched.
pub const MAX_DEPTH_ASPECT_MISMATCH: f64 = 0.01;

/// An error unless the depth map `depth_path` of `depth_size` (width, height) has the aspect ratio of the image
/// `rgb_path` of `rgb_size`, within [`MAX_DEPTH_ASPECT_MISMATCH`].
pub fn check_depth_fits_image(
    depth_path: &Path,
    depth_size: (usize, usize),
    rgb_path: &Path,
    rgb_size: (usize, usize),
) -> Result<(), DataError> {
    let aspect = |(w, h): (usize, usize)| w as f64 / h as f64;
    let mismatch = (aspect(depth_size) / aspect(rgb_size) - 1.0).abs();
    // A NaN ratio (a zero side) is refused too.
    if mismatch.is_nan() || mismatch > MAX_DEPTH_ASPECT_MISMATCH {
        return Err(DataError::DepthSize {
            depth: depth_path.to_path_buf(),
            depth_size,
            rgb: rgb_path.to_path_buf(),
            rgb_size,
        });
    }
    Ok(())
}

/// The network's inputs from a camera image and its usable priors (grid coordinates, file order): the image
/// resized (Pillow bicubic, stretched) to `options.input_size`, the seeded subset of sample `index` and its prior
/// maps. Every path from an image to the network goes through this, so files and the library agree bit for bit.
pub fn network_input(
    original: &RgbImage,
    all_priors: &[SparsePoint],
    index: usize,
    options: &LoadOptions,
) -> Result<(RgbImage, Vec<SparsePoint>, PriorMaps), DataError> {
    let (w, h) = options.input_size;
    let rgb = pillow::resize_bicubic_rgb(original, w, h)?;
    let priors = subset(all_priors, index, options);
    let prior_maps = prior_maps(&priors, &options.prior)?;
    Ok((rgb, priors, prior_maps))
}

/// [`load_sample`], keeping the full-resolution depth and all priors; each file is read once.
pub fn load_sample_full(files: &SampleFiles, index: usize, options: &LoadOptions) -> Result<FullSample, DataError> {
    let original = read_rgb(&files.rgb)?;
    let (target, depth_m) = match &files.depth {
        Some(path) => {
            let depth = read_depth(path)?;
            check_depth_fits_image(
                path,
                (depth.width(), depth.height()),
                &files.rgb,
                (original.width(), original.height()),
            )?;
            let small = pillow::resize_nearest(&depth, options.prior.width, options.prior.height)?;
            (Some(replace_invalid_with_max(&small, &path.display().to_string())?), Some(depth))
        }
        None => (None, None),
    };
    let (all_priors, dropped_priors) = read_all_priors(files)?;
    let all_priors = to_grid(all_priors, &options.prior);
    let (rgb, priors, prior_maps) = network_input(&original, &all_priors, index, options)?;
    let sample = Sample {
        stem: files.stem(),
        rgb,
        original_size: (original.width(), original.height()),
        target,
        priors,
        dropped_priors,
        prior_maps,
    };
    Ok(FullSample { sample, depth_m, all_priors })
}

/// A sample that could not be loaded.
#[derive(Debug)]
pub struct Skipped {
    /// Its position in the dataset.
    pub index: usize,
    /// Its name (RGB stem).
    pub stem: String,
    /// Why.
    pub error: DataError,
}

/// Loads every sample of `index` in order. Samples that fail (missing or corrupt file, ground truth without any
/// valid pixel, ...) are returned in the second list instead of stopping the run.
pub fn load_all(index: &crate::DatasetIndex, options: &LoadOptions) -> (Vec<Sample>, Vec<Skipped>) {
    let mut loaded = Vec::new();
    let mut skipped = Vec::new();
    for (i, files) in index.samples.iter().enumerate() {
        match load_sample(files, i, options) {
            Ok(s) => loaded.push(s),
            Err(error) => skipped.push(Skipped { index: i, stem: files.stem(), error }),
        }
    }
    (loaded, skipped)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priors_are_mapped_to_a_smaller_grid_pixel_centre_to_pixel_centre() {
        let p = |row, col| SparsePoint { row, col, depth_m: 2.0 };
        let file = vec![p(0.0, 0.0), p(239.0, 319.0), p(119.5, 159.5), p(10.25, -3.0)];
        assert_eq!(to_grid(file.clone(), &PriorMapConfig::default()), file);
        let half = to_grid(file, &PriorMapConfig::scaled(160, 120));
        let want = [(-0.25, -0.25), (119.25, 159.25), (59.5, 79.5), (4.875, -1.75)];
        for (got, (row, col)) in half.iter().zip(want) {
            assert!((got.row - row).abs() < 1e-12 && (got.col - col).abs() < 1e-12, "{got:?} vs {row}, {col}");
            assert_eq!(got.depth_m, 2.0);
        }
        assert_eq!(PriorMapConfig::scaled(320, 240), PriorMapConfig::default());
        assert_eq!(PriorMapConfig::scaled(160, 120).sigma_px, 5.0);
    }

    #[test]
    fn depth_of_another_shape_is_refused_a_scaled_one_accepted() {
        let (d, r) = (Path::new("d.tif"), Path::new("r.png"));
        check_depth_fits_image(d, (968, 608), r, (968, 608)).unwrap();
        check_depth_fits_image(d, (484, 304), r, (968, 608)).unwrap();
        for bad in [(1, 1), (608, 968), (320, 240), (0, 0)] {
            let err = check_depth_fits_image(d, bad, r, (968, 608)).unwrap_err().to_string();
            assert!(err.contains(&format!("is {}x{}, its image r.png is 968x608", bad.0, bad.1)), "{err}");
        }
    }
}
