//! One training step as train.py does it: train-mode forward, objective, backward, AdamW, BatchNorm running
//! statistics.

use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;
use uwdepth_model::UdfNet;

use crate::TrainError;
use crate::loss::{PixelMask, bin_centers, objective};

/// PyTorch's BatchNorm momentum for the running statistics.
pub const BN_MOMENTUM: f64 = 0.1;

/// A batch on the model's (autodiff) device.
pub struct Batch {
    /// RGB `[N, 3, H, W]` in [0, 1].
    pub rgb: Tensor<4>,
    /// Priors `[N, 2, H/2, W/2]`.
    pub prior: Tensor<4>,
    /// Target depth `[N, 1, H/2, W/2]`, invalid pixels replaced by the max.
    pub target_m: Tensor<4>,
    /// Valid target pixels.
    pub mask: PixelMask,
}

/// The loss terms of a step, as numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepLosses {
    /// SILog (+ infguidance).
    pub silog: f64,
    /// Chamfer.
    pub chamfer: f64,
    /// RMSE (+ infguidance).
    pub l2: f64,
    /// The objective.
    pub total: f64,
    /// How long the step's phases took.
    pub times: StepTimes,
}

/// Wall time of a step's phases, in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimes {
    /// Train-mode forward pass.
    pub forward_s: f64,
    /// The objective, read back as numbers.
    pub objective_s: f64,
    /// The backward pass.
    pub backward_s: f64,
    /// AdamW and the BatchNorm running statistics.
    pub update_s: f64,
}

/// How a step is run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOptions {
    /// Learning rate of this step.
    pub lr: f64,
    /// Add the 0.02-weighted terms of the invalid pixels (train.py at HEAD).
    pub inf_guidance: bool,
    /// Transformer dropout (0.1 in the reference's training).
    pub dropout_p: f64,
}

/// One step: returns the updated model and the losses before the update.
pub fn train_step(
    model: UdfNet,
    optim: &mut ModuleOptimizer,
    batch: &Batch,
    options: StepOptions,
) -> Result<(UdfNet, StepLosses), TrainError> {
    let mut clock = std::time::Instant::now();
    let mut lap = || {
        let t = clock.elapsed().as_secs_f64();
        clock = std::time::Instant::now();
        t
    };
    let mut times = StepTimes::default();
    let (out, stats) = model.forward_train(batch.rgb.clone(), batch.prior.clone(), options.dropout_p)?;
    times.forward_s = lap();
    let centers = bin_centers(&out.bin_edges_m);
    let obj = objective(&out.depth_m, &batch.target_m, &centers, &batch.mask, options.inf_guidance)?;
    let value = |t: &Tensor<1>| f64::from(t.clone().into_scalar::<f32>());
    let mut losses = StepLosses {
        silog: value(&obj.silog),
        chamfer: value(&obj.chamfer),
        l2: value(&obj.l2),
        total: value(&obj.total),
        times,
    };
    losses.times.objective_s = lap();
    if !losses.total.is_finite() {
        return Err(TrainError::Input { what: "train step", reason: format!("objective is {}", losses.total) });
    }
    let grads = GradientsParams::from_grads(obj.total.backward(), &model);
    losses.times.backward_s = lap();
    let mut model = optim.step(options.lr, model, grads);
    model.update_running_stats(&stats, BN_MOMENTUM);
    losses.times.update_s = lap();
    Ok((model, losses))
}
