//! Batches of loaded samples as training tensors.

use burn::tensor::{Tensor, TensorData};
use uwdepth_data::Sample;
use uwdepth_model::Device;
use uwdepth_model::io::batch_inputs;

use crate::TrainError;
use crate::loss::PixelMask;
use crate::step::Batch;

/// Stacks samples (with ground truth) into a [`Batch`] on `device`.
pub fn training_batch(samples: &[Sample], device: &Device) -> Result<Batch, TrainError> {
    let pairs: Vec<_> = samples.iter().map(|s| (&s.rgb, &s.prior_maps)).collect();
    let (rgb, prior) = batch_inputs(&pairs, device)?;
    let mut depth = Vec::new();
    let mut mask = Vec::new();
    let mut size = None;
    for s in samples {
        let target = s.target.as_ref().ok_or_else(|| TrainError::Input {
            what: "training batch",
            reason: format!("{} has no ground truth", s.stem),
        })?;
        let hw = (target.depth_m.height(), target.depth_m.width());
        if *size.get_or_insert(hw) != hw {
            return Err(TrainError::Input { what: "training batch", reason: "targets differ in size".into() });
        }
        depth.extend_from_slice(target.depth_m.as_slice());
        mask.extend_from_slice(target.mask.as_slice());
    }
    let (h, w) = size.ok_or(TrainError::Input { what: "training batch", reason: "no sample".into() })?;
    let shape = [samples.len(), 1, h, w];
    let target_m = Tensor::from_data(TensorData::new(depth, shape), device);
    Ok(Batch { rgb, prior, target_m, mask: PixelMask::from_bools(&mask, shape, device)? })
}
