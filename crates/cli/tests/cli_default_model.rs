//! The committed default model: `uwdepth eval` without `--weights` finds it, and its evaluation on the 12 example
//! frames is the table the README shows (section "The bundled model"), number for number. Needs nothing from
//! `../shared`: the model and the frames are in the repository.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::{s, scratch, uwdepth_with_env};
use serde_json::Value;
use uwdepth_testkit::{examples_dir, project_root};

/// The README's rows and the `eval.json` method each one reports.
const ROWS: [(&str, &str); 4] = [
    ("UDFNet (bundled model), 200 priors", "udfnet_priors"),
    ("UDFNet (bundled model) fused with its priors", "udfnet_priors_fused"),
    ("UDFNet (bundled model), null prior", "udfnet_null_prior"),
    ("S1, the priors alone", "prior_only"),
];

/// The README rounds each figure to the decimals it prints: a figure agrees when it is within 0.6 units of its
/// last digit (0.5 for the rounding, 0.1 for another CPU's float rounding).
fn agrees(readme: &str, value: f64) -> bool {
    let decimals = readme.split('.').nth(1).map_or(0, str::len) as i32;
    let shown: f64 = readme.parse().unwrap();
    (shown - value).abs() <= 0.6 * 10f64.powi(-decimals)
}

/// The table's cells of the row labelled `label` in the README's "The bundled model" section.
fn readme_row(readme: &str, label: &str) -> Vec<String> {
    let section = readme.split("## The bundled model").nth(1).unwrap().split("\n## ").next().unwrap();
    let line = section
        .lines()
        .find(|l| l.starts_with(&format!("| {label} |")))
        .unwrap_or_else(|| panic!("README: no row `{label}` in the bundled model's table"));
    line.trim_matches('|').split('|').skip(1).map(|c| c.trim().to_string()).collect()
}

#[test]
fn the_readme_table_is_what_eval_gives_with_the_committed_model() {
    let committed = project_root().join("models/uwdepth-default.safetensors");
    assert!(committed.is_file(), "{} is missing", committed.display());
    let dir = scratch("default-model-eval");
    let out = dir.join("eval");
    let dataset = examples_dir().join("dataset.csv");
    let args =
        ["eval", "--dataset", s(&dataset), "--out", s(&out), "--prior-counts", "none", "--no-panels", "--no-plots"];
    // No --weights and no variable: the default model is looked up (the source tree's, unless the data folder has one).
    let home = dir.join("home");
    let run = uwdepth_with_env(&args, &[("UWDEPTH_MODEL", ""), ("HOME", s(&home)), ("XDG_DATA_HOME", "")]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("the default model") && stderr.contains("uwdepth-default.safetensors"), "{stderr}");
    // It says what the committed model reaches: the network alone does not beat S1, fused it does (the table below).
    assert!(stderr.contains(uwdepth_pipeline::default_model::COMMITTED_MODEL_CAVEAT), "{stderr}");
    let report: Value = serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!(report["frames"]["evaluated"], 12);

    let readme = std::fs::read_to_string(project_root().join("README.md")).unwrap();
    for (label, method) in ROWS {
        let m = report["methods"].as_array().unwrap().iter().find(|m| m["name"] == method).unwrap();
        let paper = &m["test_py"]["ranges"][0]["mean"];
        let window = &m["per_image"]["windows"][0];
        assert_eq!(window["max_depth_m"].as_f64(), Some(10.0));
        let image = &window["mean"];
        let values = [
            paper["rmse_lin"].as_f64(),
            paper["rmse_log"].as_f64(),
            paper["mare"].as_f64(),
            image["rmse"].as_f64(),
            image["abs_rel"].as_f64(),
            image["delta"][0].as_f64(),
        ];
        let cells = readme_row(&readme, label);
        assert_eq!(cells.len(), values.len(), "{label}: {cells:?}");
        for (cell, value) in cells.iter().zip(values) {
            let value = value.unwrap_or(f64::NAN);
            println!("{label}: README {cell}, eval {value:.4}");
            assert!(agrees(cell, value), "{label}: the README says {cell}, eval gives {value}");
        }
    }
}

#[test]
fn agreement_is_to_the_printed_digits_and_fails_on_nan() {
    assert!(agrees("0.56", 0.5649) && agrees("0.56", 0.5551) && !agrees("0.56", 0.5675));
    assert!(agrees("0.081", 0.0814) && !agrees("0.081", 0.0818));
    assert!(!agrees("0.56", f64::NAN));
}
