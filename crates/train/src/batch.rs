//! Batches of loaded samples as training tensors.

use burn::tensor::{Tensor, TensorData};
use uwdepth_core::RgbPlanes;
use uwdepth_core::image::RGB_CHANNELS;
use uwdepth_core::validity::Target;
use uwdepth_data::Sample;
use uwdepth_dense_priors::PriorMaps;
use uwdepth_model::Device;

use crate::TrainError;
use crate::loss::PixelMask;
use crate::step::Batch;

/// One sample as the network gets it in training: RGB planes, target and prior maps (possibly augmented).
#[derive(Clone, Debug)]
pub struct TrainInput {
    /// RGB in [0, 1], CHW.
    pub rgb: RgbPlanes,
    /// The target.
    pub target: Target,
    /// S1/S2.
    pub prior: PriorMaps,
}

impl TrainInput {
    /// The sample without augmentation; an error when it has no ground truth.
    pub fn of(sample: &Sample) -> Result<Self, TrainError> {
        let target = sample.target.clone().ok_or_else(|| TrainError::Input {
            what: "training batch",
            reason: format!("{} has no ground truth", sample.stem),
        })?;
        Ok(Self { rgb: RgbPlanes::from_u8(&sample.rgb), target, prior: sample.prior_maps.clone() })
    }
}

/// Stacks samples (with ground truth, not augmented) into a [`Batch`] on `device`.
pub fn training_batch(samples: &[Sample], device: &Device) -> Result<Batch, TrainError> {
    let inputs = samples.iter().map(TrainInput::of).collect::<Result<Vec<_>, _>>()?;
    batch_of(&inputs, device)
}

/// Stacks training inputs into a [`Batch`] on `device`.
pub fn batch_of(inputs: &[TrainInput], device: &Device) -> Result<Batch, TrainError> {
    let first = inputs.first().ok_or(TrainError::Input { what: "training batch", reason: "no sample".into() })?;
    let (w, h) = (first.rgb.width, first.rgb.height);
    let mut rgb = Vec::with_capacity(inputs.len() * first.rgb.data.len());
    let mut prior = Vec::new();
    let mut depth = Vec::new();
    let mut mask = Vec::new();
    let mut size = None;
    for input in inputs {
        if (input.rgb.width, input.rgb.height) != (w, h) {
            return Err(TrainError::Input { what: "training batch", reason: "images differ in size".into() });
        }
        rgb.extend_from_slice(&input.rgb.data);
        prior.extend(input.prior.to_chw());
        let target = &input.target;
        let hw = (target.depth_m.height(), target.depth_m.width());
        if *size.get_or_insert(hw) != hw {
            return Err(TrainError::Input { what: "training batch", reason: "targets differ in size".into() });
        }
        depth.extend_from_slice(target.depth_m.as_slice());
        mask.extend_from_slice(target.mask.as_slice());
    }
    let (th, tw) = size.ok_or(TrainError::Input { what: "training batch", reason: "no sample".into() })?;
    let n = inputs.len();
    let shape = [n, 1, th, tw];
    let (ph, pw) = (first.prior.s1_depth_m.height(), first.prior.s1_depth_m.width());
    if prior.len() != n * 2 * ph * pw {
        return Err(TrainError::Input { what: "training batch", reason: "prior maps differ in size".into() });
    }
    Ok(Batch {
        rgb: Tensor::from_data(TensorData::new(rgb, [n, RGB_CHANNELS, h, w]), device),
        prior: Tensor::from_data(TensorData::new(prior, [n, 2, ph, pw]), device),
        target_m: Tensor::from_data(TensorData::new(depth, shape), device),
        mask: PixelMask::from_bools(&mask, shape, device)?,
    })
}
