//! The reference's optimiser and schedule (spec §5): `AdamW(lr = 1e-4, betas = (0.9, 0.999), eps = 1e-8,
//! weight_decay = 0.01)` and `lr = lr0 · 0.9^epoch`.
//!
//! burn's AdamW is PyTorch's step for step: decoupled decay `p ← p · (1 - lr · wd)`, then
//! `p ← p - lr · m̂ / (√v̂ + eps)` with bias-corrected moments (checked against `train_step.safetensors`).

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;

/// Initial learning rate.
pub const LEARNING_RATE: f64 = 1e-4;
/// Per-epoch learning-rate factor.
pub const LR_DECAY: f64 = 0.9;
/// Adam's β1.
pub const BETA_1: f32 = 0.9;
/// Adam's β2.
pub const BETA_2: f32 = 0.999;
/// Adam's ε (burn's default is 1e-5; PyTorch's, used by the reference, 1e-8).
pub const EPSILON: f32 = 1e-8;
/// Decoupled weight decay.
pub const WEIGHT_DECAY: f32 = 0.01;

/// The reference's AdamW.
pub fn reference_adamw() -> ModuleOptimizer {
    AdamWConfig::new()
        .with_beta_1(BETA_1)
        .with_beta_2(BETA_2)
        .with_epsilon(EPSILON)
        .with_weight_decay(WEIGHT_DECAY)
        .init()
}

/// `lr0 · 0.9^epoch` (epoch counted from 0).
pub fn learning_rate(lr0: f64, epoch: usize) -> f64 {
    lr0 * LR_DECAY.powi(epoch as i32)
}

/// A copy of `module` whose every float parameter holds its gradient (zeros where there is none, as for the
/// BatchNorm running statistics), so that gradients can be read with the module's own key names (e.g. through
/// `UdfNet::exporter`).
pub fn gradients_as_module<M: Module>(module: M, grads: &GradientsParams) -> M {
    struct GradsAsParams<'a> {
        grads: &'a GradientsParams,
    }
    impl ModuleMapper for GradsAsParams<'_> {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let id = param.id;
            let value = param.val();
            let grad: Tensor<D> = self.grads.get::<D>(id).unwrap_or_else(|| value.zeros_like().detach());
            Param::initialized(id, grad)
        }
    }
    module.map(&mut GradsAsParams { grads })
}

/// The ids of the module's float parameters, in traversal order. The optimizer keys its state by these ids; a
/// model reloaded from a checkpoint gets fresh ids, so a resumed run gives the saved ids back with
/// [`with_param_ids`] before loading the optimizer state.
pub fn param_ids<M: Module>(module: &M) -> Vec<u64> {
    struct Ids(Vec<u64>);
    impl ModuleVisitor for Ids {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push(param.id.val());
        }
    }
    let mut ids = Ids(Vec::new());
    module.visit(&mut ids);
    ids.0
}

/// `module` with its float parameters' ids set to `ids` (in traversal order, as [`param_ids`] lists them).
/// `None` when the count differs (another architecture).
pub fn with_param_ids<M: Module>(module: M, ids: &[u64]) -> Option<M> {
    if param_ids(&module).len() != ids.len() {
        return None;
    }
    struct SetIds<'a>(std::slice::Iter<'a, u64>);
    impl ModuleMapper for SetIds<'_> {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let Some(&id) = self.0.next() else { return param };
            let require_grad = param.val().is_require_grad();
            Param::initialized(ParamId::from(id), param.val()).set_require_grad(require_grad)
        }
    }
    Some(module.map(&mut SetIds(ids.iter())))
}

#[cfg(test)]
mod tests {
    #[test]
    fn schedule_decays_per_epoch() {
        assert_eq!(super::learning_rate(1e-4, 0), 1e-4);
        assert!((super::learning_rate(1e-4, 2) - 0.81e-4).abs() < 1e-18);
    }
}
