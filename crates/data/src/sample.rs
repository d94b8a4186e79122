//! Loading one sample exactly as the reference `Dataset.__getitem__` does without augmentation (spec §2).

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_core::resize::pillow;
use uwdepth_core::rng::SplitMix64;
use uwdepth_core::validity::{Target, replace_invalid_with_max};
use uwdepth_core::{RgbImage, SparsePoint};
use uwdepth_dense_priors::{DEFAULT_MAX_PRIORS, PriorMapConfig, PriorMaps, prior_maps, select_priors};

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

/// Reads the prior CSV of sample `index` (none: no priors) and takes its seeded subset of at most
/// `options.max_priors` points. Every command that builds prior maps goes through this, so they agree on the subset.
pub fn load_priors(files: &SampleFiles, index: usize, options: &LoadOptions) -> Result<SelectedPriors, DataError> {
    let Some(path) = &files.features else {
        return Ok(SelectedPriors { points: Vec::new(), available: 0, dropped: 0 });
    };
    let read = read_sparse_priors(path)?;
    let points = select_priors(&read.points, options.max_priors, sample_seed(options.seed, index));
    Ok(SelectedPriors { points, available: read.points.len(), dropped: read.dropped })
}

/// Loads sample `index` of a dataset. Fails (for this sample only) when a file is missing or corrupt, or when the
/// ground truth has no valid pixel.
pub fn load_sample(files: &SampleFiles, index: usize, options: &LoadOptions) -> Result<Sample, DataError> {
    let original = read_rgb(&files.rgb)?;
    let (w, h) = options.input_size;
    let rgb = pillow::resize_bicubic_rgb(&original, w, h)?;
    let target = match &files.depth {
        Some(path) => {
            let depth = read_depth(path)?;
            let small = pillow::resize_nearest(&depth, options.prior.width, options.prior.height)?;
            Some(replace_invalid_with_max(&small, &path.display().to_string())?)
        }
        None => None,
    };
    let SelectedPriors { points: priors, dropped: dropped_priors, .. } = load_priors(files, index, options)?;
    let prior_maps = prior_maps(&priors, &options.prior)?;
    Ok(Sample {
        stem: files.stem(),
        rgb,
        original_size: (original.width(), original.height()),
        target,
        priors,
        dropped_priors,
        prior_maps,
    })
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
