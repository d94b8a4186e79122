//! Between the framework-free types and tensors: batches of (RGB, prior maps) in, depth grids out.

use burn::tensor::{Device, Tensor, TensorData};
use uwdepth_core::image::RGB_CHANNELS;
use uwdepth_core::{Grid, RgbImage, RgbPlanes};
use uwdepth_dense_priors::PriorMaps;

use crate::error::{ModelError, Result};

/// Stacks samples into the network's inputs: RGB `[N, 3, H, W]` and prior `[N, 2, h, w]`. All samples must have
/// the same sizes.
pub fn batch_inputs(samples: &[(&RgbImage, &PriorMaps)], device: &Device) -> Result<(Tensor<4>, Tensor<4>)> {
    let Some(&(first_rgb, first_prior)) = samples.first() else {
        return Err(ModelError::Input("empty batch".into()));
    };
    let (w, h) = (first_rgb.width(), first_rgb.height());
    let (pw, ph) = (first_prior.s1_depth_m.width(), first_prior.s1_depth_m.height());
    let mut rgb = Vec::with_capacity(samples.len() * RGB_CHANNELS * w * h);
    let mut prior = Vec::with_capacity(samples.len() * 2 * pw * ph);
    for (img, maps) in samples {
        if (img.width(), img.height()) != (w, h) || (maps.s1_depth_m.width(), maps.s1_depth_m.height()) != (pw, ph) {
            return Err(ModelError::Input("samples of one batch must have the same sizes".into()));
        }
        rgb.extend(RgbPlanes::from_u8(img).data);
        prior.extend(maps.to_chw());
    }
    let n = samples.len();
    Ok((
        Tensor::from_data(TensorData::new(rgb, [n, RGB_CHANNELS, h, w]), device),
        Tensor::from_data(TensorData::new(prior, [n, 2, ph, pw]), device),
    ))
}

/// The all-zero null prior `[N, 2, h, w]` (RGB-only model, spec §2.5).
pub fn null_prior(n: usize, height: usize, width: usize, device: &Device) -> Tensor<4> {
    Tensor::zeros([n, 2, height, width], device)
}

/// Splits a depth output `[N, 1, h, w]` into grids.
pub fn depth_grids(depth: Tensor<4>) -> Result<Vec<Grid<f32>>> {
    let [n, _, h, w] = depth.dims();
    let values = depth
        .into_data()
        .try_into_vec::<f32>()
        .map_err(|e| ModelError::Input(format!("depth tensor is not float32: {e:?}")))?;
    values
        .chunks_exact(h * w)
        .take(n)
        .map(|c| Grid::new(w, h, c.to_vec()).map_err(|e| ModelError::Input(e.to_string())))
        .collect()
}
