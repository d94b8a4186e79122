//! Helpers shared by the model tests.
#![allow(clippy::unwrap_used, dead_code)]

use burn::tensor::{Tensor, TensorData};
use uwdepth_model::default_device;
use uwdepth_testkit::Fixture;

/// A float fixture tensor as a 4-D tensor on the default device.
pub fn input(fx: &Fixture, key: &str) -> Tensor<4> {
    let t = fx.tensor(key);
    Tensor::from_data(TensorData::new(t.f32(), t.shape.clone()), &default_device())
}

/// A tensor's values.
pub fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}
