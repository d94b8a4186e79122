//! # uwdepth-data
//!
//! Where samples come from and how one is turned into network inputs, exactly as the authors' `Dataset` does
//! (spec §2):
//!
//! * [`index`]: the index CSV (`rgb,depth,features` per line, no header) and [`flsea`]: the FLSea folder
//!   layout with the paper's split; both produce a [`DatasetIndex`] whose files can be checked all at once.
//! * [`naming`]: where a frame's prior file goes and which file of a folder is its depth map.
//! * [`augment`]: the reference's training augmentations; [`photometric`]: a stronger colour augmentation of
//!   our own, for training on synthetic water; [`prior_holes`]: priors removed in random rectangles, so that
//!   their absence says nothing about range.
//! * [`sample`]: loading one sample: RGB → 640x480 Pillow bicubic, depth → 320x240 Pillow nearest with
//!   `ReplaceInvalid("max")`, priors → seeded subset of 200 → S1/S2 maps. A frame whose depth has no valid pixel
//!   is an error for that sample ([`DataError`]); callers report and skip it.

pub mod augment;
pub mod flsea;
pub mod index;
pub mod naming;
pub mod photometric;
pub mod prior_holes;
pub mod sample;

use std::path::PathBuf;

pub use index::{DatasetIndex, SampleFiles};
pub use sample::{
    FullSample, LoadOptions, Sample, SelectedPriors, Skipped, check_depth_fits_image, load_all, load_priors,
    load_sample, load_sample_full, network_input, sample_seed,
};

/// An error of the data crate.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Reading or decoding a file failed (the inner error names the file).
    #[error(transparent)]
    Core(#[from] uwdepth_core::CoreError),
    /// A line of an index CSV is malformed.
    #[error("{}: line {line}: {reason}", path.display())]
    Index {
        /// The index file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Files named by a dataset do not exist (all of them are listed).
    #[error("{source_name}: {} file(s) missing:\n  {}", missing.len(), list_with_reasons(missing))]
    MissingFiles {
        /// The index file or dataset root.
        source_name: String,
        /// Every missing file.
        missing: Vec<PathBuf>,
    },
    /// Two inputs would write outputs of the same name (outputs are named by the input's file stem).
    #[error(
        "{source_name}: {} output name(s) shared by two inputs, so one frame's outputs would overwrite \
         another's (outputs are named by the image's file stem; rename the files, or process each sequence into \
         its own --out folder):\n  {}",
        clashes.len(),
        clashes.iter().map(|(name, a, b)| format!("{name}: {} and {}", a.display(), b.display())).collect::<Vec<_>>().join("\n  ")
    )]
    NameClash {
        /// The index file, dataset root or folder.
        source_name: String,
        /// Each clash: the name, the first input with it and the later one.
        clashes: Vec<(String, PathBuf, PathBuf)>,
    },
    /// A ground-truth depth map does not have its image's shape.
    #[error(
        "{}: the depth map is {}x{}, its image {} is {}x{}: another shape, it would be stretched (depth must have the \
         image's aspect ratio)",
        depth.display(), depth_size.0, depth_size.1, rgb.display(), rgb_size.0, rgb_size.1
    )]
    DepthSize {
        /// The depth file.
        depth: PathBuf,
        /// Its width and height.
        depth_size: (usize, usize),
        /// The image.
        rgb: PathBuf,
        /// Its width and height.
        rgb_size: (usize, usize),
    },
    /// The dataset has no sample at all.
    #[error("{source_name}: no samples found ({reason})")]
    Empty {
        /// The index file or dataset root.
        source_name: String,
        /// Why nothing was found.
        reason: String,
    },
}

/// Each path with why it is not a readable file: a folder or a symlink loop used to be reported as plainly missing.
fn list_with_reasons(paths: &[PathBuf]) -> String {
    let why = |p: &PathBuf| match std::fs::metadata(p) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => "no such file".to_string(),
        Err(e) => format!("cannot be read: {e}"),
        Ok(m) if m.is_dir() => "a folder, not a file".to_string(),
        Ok(m) if !m.is_file() => "not a regular file".to_string(),
        Ok(_) => "a file now".to_string(),
    };
    paths.iter().map(|p| format!("{} ({})", p.display(), why(p))).collect::<Vec<_>>().join("\n  ")
}
