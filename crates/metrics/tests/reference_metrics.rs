//! The test.py protocol against `metrics.safetensors` (spec §12.3): per-batch values and their nan-mean and
//! nan-median, for every metric and range, within 1e-6 relative.
#![allow(clippy::unwrap_used)]

use uwdepth_metrics::pooled::{PooledEvaluation, PooledMetrics};

type Getter = fn(&PooledMetrics) -> f64;
use uwdepth_testkit::Fixture;

const REL_TOL: f64 = 1e-6;

fn close(got: f64, want: f64, what: &str) {
    let rel = (got - want).abs() / want.abs().max(f64::MIN_POSITIVE);
    assert!(rel <= REL_TOL, "{what}: got {got}, want {want} (rel {rel:e})");
}

#[test]
fn pooled_batches_match_test_py() {
    uwdepth_testkit::require_shared!("pooled_batches_match_test_py");
    let fx = Fixture::load("metrics.safetensors");
    let mut eval = PooledEvaluation::default();
    for b in 0..3 {
        let pred = fx.tensor(&format!("batch{b}_pred")).f32();
        let target = fx.tensor(&format!("batch{b}_target")).f32();
        let mask: Vec<bool> = fx.tensor(&format!("batch{b}_mask")).bytes.iter().map(|&m| m != 0).collect();
        eval.add_batch(&pred, &target, &mask).unwrap();
    }
    let mut checked = 0;
    for ((range, result), name) in eval.results().zip(["full", "lt5", "lt1"]) {
        let metrics: [(&str, Getter); 4] = [
            ("rmse_lin", |m| m.rmse_lin),
            ("rmse_log", |m| m.rmse_log),
            ("rmse_silog", |m| m.rmse_silog),
            ("mare", |m| m.mare),
        ];
        for (metric, get) in metrics {
            let want = fx.tensor(&format!("per_batch_{metric}_{name}")).values;
            let got: Vec<f64> = result.per_batch.iter().map(get).collect();
            assert_eq!(got.len(), want.len(), "{metric} {name} ({range:?}): batch count");
            for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
                close(g, w, &format!("{metric} {name} batch {i}"));
            }
            let s = result.summary(get);
            close(s.mean, fx.tensor(&format!("mean_{metric}_{name}")).scalar(), &format!("mean {metric} {name}"));
            close(s.median, fx.tensor(&format!("median_{metric}_{name}")).scalar(), &format!("median {metric} {name}"));
            checked += 1;
        }
    }
    assert_eq!(checked, 12);
}

#[test]
fn frame0_losses_of_the_reference_prediction() {
    uwdepth_testkit::require_shared!("frame0_losses_of_the_reference_prediction");
    // uw_1.safetensors holds the reference's loss terms of its own prediction on frame 0 (spec §12.1):
    // L2 = RMSE over valid pixels, "L2 close" = the same below 5 m, "L2 log" = RMSE of the logs.
    let fx = Fixture::load("uw_1.safetensors");
    let pred = fx.tensor("prediction").f32();
    let target = fx.tensor("target").f32();
    let mask: Vec<bool> = fx.tensor("mask").bytes.iter().map(|&m| m != 0).collect();
    let full = uwdepth_metrics::pooled::pooled_metrics(&pred, &target, &mask, None).unwrap().unwrap();
    let below_5m = uwdepth_metrics::pooled::pooled_metrics(&pred, &target, &mask, Some(5.0)).unwrap().unwrap();
    close(full.rmse_lin, fx.tensor("loss_l2").scalar(), "loss_l2");
    close(full.rmse_log, fx.tensor("loss_l2_log").scalar(), "loss_l2_log");
    close(below_5m.rmse_lin, fx.tensor("loss_l2_close").scalar(), "loss_l2_close");
    close(full.mae, fx.tensor("loss_l1").scalar(), "loss_l1");
}
