//! The weights a command runs with: `--weights`, else the default model (`uwdepth_pipeline::resolve_weights`),
//! whose path is printed on stderr so that a run says which file it used.

use std::path::{Path, PathBuf};

use anyhow::Result;

/// `weights` if given, else the default model, named on stderr.
pub fn resolve(weights: Option<&Path>) -> Result<PathBuf> {
    let path = uwdepth_pipeline::resolve_weights(weights)?;
    if weights.is_none() {
        // The source tree's candidate is `crates/pipeline/../../models/...`: shown without the detour.
        let shown = std::fs::canonicalize(&path).unwrap_or_else(|_| path.clone());
        eprintln!("weights: {} (the default model; --weights names another)", shown.display());
        if uwdepth_pipeline::default_model::is_committed_model(&path) {
            eprintln!("warning: {}", uwdepth_pipeline::default_model::COMMITTED_MODEL_CAVEAT);
        }
    }
    Ok(path)
}
