//! Helpers shared by the CLI tests.
#![allow(clippy::unwrap_used, dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the `uwdepth` binary with `args`.
pub fn uwdepth(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uwdepth")).args(args).output().unwrap()
}

/// Runs the `uwdepth` binary with `args` and the environment variables `env` set (an empty value removes one).
pub fn uwdepth_with_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_uwdepth"));
    for &(key, value) in env {
        if value.is_empty() {
            command.env_remove(key);
        } else {
            command.env(key, value);
        }
    }
    command.args(args).output().unwrap()
}

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> uwdepth_testkit::ScratchDir {
    uwdepth_testkit::ScratchDir::new(&format!("cli-{name}"))
}

/// Writes the 200 priors the reference fed its frame-0 prediction (uw_1.safetensors `features_selected`, in
/// that order) as a CSV in `dir`; with 200 rows the CLI keeps them all, in file order.
pub fn write_reference_frame0_priors(dir: &Path) -> PathBuf {
    let fx = uwdepth_testkit::Fixture::load("uw_1.safetensors");
    let rows = fx.tensor("features_selected").values;
    let points: Vec<uwdepth_core::SparsePoint> =
        rows.chunks_exact(3).map(|r| uwdepth_core::SparsePoint { row: r[0], col: r[1], depth_m: r[2] }).collect();
    assert_eq!(points.len(), 200);
    let csv = dir.join("0000_selected.csv");
    uwdepth_core::io::prior_csv::write_sparse_priors(&csv, &points).unwrap();
    csv
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
