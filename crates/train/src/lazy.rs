//! Training samples read from disk when a step needs them, so that a run's memory does not grow with its data
//! set (a 480x640 sample is about 1.9 MB; FLSea has over 20,000 frames). [`LazySamples::scan`] reads every sample
//! once up front, keeping only which ones load, so bad files are reported before training starts and the set
//! (and so the shuffle) is the same on every resume.

use uwdepth_data::{DataError, DatasetIndex, LoadOptions, SampleFiles, load_sample_full};

use crate::TrainError;
use crate::trainer::{TrainSample, TrainSamples};

/// The samples of a data set that load with ground truth, read again each time a step needs one.
pub struct LazySamples {
    /// Each usable sample's position in the data set (it seeds the sample's prior subsets) and files.
    files: Vec<(usize, SampleFiles)>,
    options: LoadOptions,
}

/// Why [`LazySamples::scan`] left a sample out.
#[derive(Debug)]
pub enum SkipReason {
    /// It did not load.
    Load(DataError),
    /// It has no ground-truth depth to train on.
    NoGroundTruth,
}

impl std::fmt::Display for SkipReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Load(e) => e.fmt(f),
            Self::NoGroundTruth => f.write_str("no ground truth"),
        }
    }
}

impl std::error::Error for SkipReason {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Load(e) => e.source(),
            Self::NoGroundTruth => None,
        }
    }
}

impl LazySamples {
    /// Reads each sample of `index` once with `options` (and drops it) and keeps those that load with ground
    /// truth. `seen` is told about every sample: `None` when it is kept, else why not.
    pub fn scan(
        index: &DatasetIndex,
        options: LoadOptions,
        mut seen: impl FnMut(&SampleFiles, Option<&SkipReason>),
    ) -> Self {
        let mut files = Vec::new();
        for (i, f) in index.samples.iter().enumerate() {
            let outcome = match load_sample_full(f, i, &options) {
                Ok(full) if full.sample.target.is_some() => None,
                Ok(_) => Some(SkipReason::NoGroundTruth),
                Err(e) => Some(SkipReason::Load(e)),
            };
            seen(f, outcome.as_ref());
            if outcome.is_none() {
                files.push((i, f.clone()));
            }
        }
        Self { files, options }
    }

    /// A set of no samples.
    pub fn empty(options: LoadOptions) -> Self {
        Self { files: Vec::new(), options }
    }
}

impl TrainSamples for LazySamples {
    fn len(&self) -> usize {
        self.files.len()
    }

    fn sample(&self, i: usize) -> Result<TrainSample, TrainError> {
        let (index, files) = self.files.get(i).ok_or_else(|| TrainError::Input {
            what: "training",
            reason: format!("no sample {i} in a set of {}", self.files.len()),
        })?;
        let full = load_sample_full(files, *index, &self.options)
            .map_err(|e| TrainError::Input { what: "training sample", reason: format!("{}: {e}", files.stem()) })?;
        Ok(TrainSample { sample: full.sample, all_priors: full.all_priors, index: *index })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lazy_samples_are_the_samples_loaded_up_front() {
        let index = uwdepth_data::index::read_index_csv(&uwdepth_testkit::examples_dir().join("dataset.csv")).unwrap();
        let index = DatasetIndex { samples: index.samples[..3].to_vec(), ..index };
        let mut index_with_a_bad_one = index.clone();
        index_with_a_bad_one.samples.insert(1, SampleFiles { rgb: "missing.tiff".into(), depth: None, features: None });
        let options = LoadOptions { input_size: (320, 256), ..LoadOptions::default() };
        let mut skipped = Vec::new();
        let lazy = LazySamples::scan(&index_with_a_bad_one, options, |f, why| {
            if let Some(why) = why {
                skipped.push((f.stem(), why.to_string()));
            }
        });
        assert_eq!(lazy.len(), 3);
        assert_eq!(skipped.len(), 1);
        assert_eq!(skipped[0].0, "missing");
        // Positions in the data set are kept (they seed the prior subsets): the third file is position 3.
        let s = lazy.sample(2).unwrap();
        assert_eq!(s.index, 3);
        let eager = load_sample_full(&index.samples[2], 3, &options).unwrap();
        assert_eq!(s.sample.rgb, eager.sample.rgb);
        assert_eq!(s.all_priors, eager.all_priors);
        assert!(lazy.sample(3).is_err());
    }
}
