//! Where the weights come from when none are named: the default model's documented places, searched in order
//! ([`default_model_candidates`]), and a clear error naming each when none has it.
//!
//! 1. `$UWDEPTH_MODEL`, a weights file (`.pth` or `.safetensors`). When set it must exist: a missing file is an
//!    error, not a reason to look elsewhere.
//! 2. [`DEFAULT_MODEL_FILE`] beside the executable, then in `../share/uwdepth/` from it (a packaged install).
//! 3. `$XDG_DATA_HOME/uwdepth/` (`~/.local/share/uwdepth/` without it).
//! 4. `models/` of the source tree the crate was built from, so that `cargo run` in a clone and a
//!    `cargo install --path crates/cli` from it find the model committed there.

use std::path::{Path, PathBuf};

use crate::error::{PipelineError, Result};

/// The default model's file name.
pub const DEFAULT_MODEL_FILE: &str = "uwdepth-default.safetensors";
/// The environment variable that names the weights to use when none are given.
pub const MODEL_VAR: &str = "UWDEPTH_MODEL";
/// What the committed model reaches, said whenever a command falls back to it: trained on synthetic dives only, the
/// network alone does not beat its own input S1 on the real example frames in every measure, fused with its priors
/// it does (README, "The bundled model").
pub const COMMITTED_MODEL_CAVEAT: &str = "the bundled model is trained on synthetic dives only; on the real example \
     frames the network alone does not beat the priors alone (S1) in every measure, fused with its priors \
     (--fuse-priors) it does: a demonstration and a starting point for fine-tuning, not a depth sensor (README, \
     \"The bundled model\"); pass --weights for a model trained on real water";
/// The source tree's model folder, fixed at build time.
const SOURCE_MODELS_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models");

/// The places searched for the default model, in order (see the module docs), without `$UWDEPTH_MODEL`.
pub fn default_model_candidates() -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(dir) = std::env::current_exe().ok().and_then(|exe| exe.parent().map(Path::to_path_buf)) {
        out.push(dir.join(DEFAULT_MODEL_FILE));
        out.push(dir.join("../share/uwdepth").join(DEFAULT_MODEL_FILE));
    }
    let data_home = std::env::var_os("XDG_DATA_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|home| PathBuf::from(home).join(".local/share")));
    if let Some(dir) = data_home {
        out.push(dir.join("uwdepth").join(DEFAULT_MODEL_FILE));
    }
    out.push(Path::new(SOURCE_MODELS_DIR).join(DEFAULT_MODEL_FILE));
    out
}

/// Whether `path` is the model committed in the source tree the crate was built from (the last of
/// [`default_model_candidates`]), the one [`COMMITTED_MODEL_CAVEAT`] describes.
pub fn is_committed_model(path: &Path) -> bool {
    let committed = Path::new(SOURCE_MODELS_DIR).join(DEFAULT_MODEL_FILE);
    match (std::fs::canonicalize(path), std::fs::canonicalize(committed)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// `weights` when given, else `$UWDEPTH_MODEL`, else the first of [`default_model_candidates`] that exists.
pub fn resolve_weights(weights: Option<&Path>) -> Result<PathBuf> {
    if let Some(path) = weights {
        return Ok(path.to_path_buf());
    }
    if let Some(path) = std::env::var_os(MODEL_VAR).filter(|v| !v.is_empty()) {
        let path = PathBuf::from(path);
        return if path.is_file() {
            Ok(path)
        } else {
            Err(PipelineError::Input(format!("{MODEL_VAR}={}: no such file", path.display())))
        };
    }
    find_in(&default_model_candidates())
}

/// The first of `candidates` that is a file, or an error listing them.
fn find_in(candidates: &[PathBuf]) -> Result<PathBuf> {
    if let Some(found) = candidates.iter().find(|p| p.is_file()) {
        return Ok(found.clone());
    }
    let searched: Vec<String> = candidates.iter().map(|p| format!("  {}", p.display())).collect();
    Err(PipelineError::Input(format!(
        "no weights given (--weights) and no default model found; set {MODEL_VAR} or put {DEFAULT_MODEL_FILE} in \
         one of:\n{}",
        searched.join("\n")
    )))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn only_the_source_trees_model_is_the_committed_one() {
        let committed = Path::new(SOURCE_MODELS_DIR).join(DEFAULT_MODEL_FILE);
        assert_eq!(is_committed_model(&committed), committed.is_file());
        let dir = std::env::temp_dir().join(format!("uwdepth-committed-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let other = dir.join(DEFAULT_MODEL_FILE);
        std::fs::write(&other, b"not the committed model").unwrap();
        assert!(!is_committed_model(&other));
        assert!(!is_committed_model(&dir.join("missing.safetensors")));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn given_weights_win_and_a_missing_default_names_every_place_searched() {
        assert_eq!(resolve_weights(Some(Path::new("a.pth"))).unwrap(), PathBuf::from("a.pth"));
        let dir = std::env::temp_dir().join(format!("uwdepth-default-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (missing, present) = (dir.join("none").join(DEFAULT_MODEL_FILE), dir.join(DEFAULT_MODEL_FILE));
        let err = find_in(std::slice::from_ref(&missing)).unwrap_err().to_string();
        assert!(err.contains(MODEL_VAR) && err.contains(&missing.display().to_string()), "{err}");
        std::fs::write(&present, b"x").unwrap();
        assert_eq!(find_in(&[missing, present.clone()]).unwrap(), present);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_search_ends_in_the_source_trees_models_folder() {
        let candidates = default_model_candidates();
        let last = candidates.last().unwrap();
        assert!(last.ends_with(Path::new("crates/pipeline/../../models").join(DEFAULT_MODEL_FILE)), "{last:?}");
    }
}
