//! Named points where a test can stop the process as a kill would, to prove crash safety at every phase of a write
//! instead of at a random moment. `UWDEPTH_KILL_AT=<point>:<n>` aborts the process (no destructors, no buffered
//! data flushed, like SIGKILL) the `n`-th time it reaches `<point>` (`n` defaults to 1). Without the variable a
//! point costs one read of the parsed variable. The points: [`ATOMIC_BEGIN`], [`ATOMIC_WRITTEN`],
//! [`ATOMIC_FSYNCED`] and [`ATOMIC_RENAMED`] in every atomic write, and the trainer's own.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The environment variable that names the point.
pub const ENV: &str = "UWDEPTH_KILL_AT";
/// An atomic write is about to create its temporary file.
pub const ATOMIC_BEGIN: &str = "atomic-begin";
/// The data has been handed to the temporary file (partly still buffered), not yet flushed or fsynced.
pub const ATOMIC_WRITTEN: &str = "atomic-written";
/// The temporary file is complete and fsynced, not yet renamed over the target.
pub const ATOMIC_FSYNCED: &str = "atomic-fsynced";
/// The temporary file has been renamed over the target.
pub const ATOMIC_RENAMED: &str = "atomic-renamed";

static TARGET: OnceLock<Option<(String, usize)>> = OnceLock::new();
static REACHED: AtomicUsize = AtomicUsize::new(0);

/// Stops the process here if `UWDEPTH_KILL_AT` names `point` and this is its `n`-th visit.
pub fn reached(point: &str) {
    let Some((name, n)) = TARGET.get_or_init(target).as_ref() else {
        return;
    };
    if name == point && REACHED.fetch_add(1, Ordering::SeqCst) + 1 == *n {
        eprintln!("{ENV}: stopping at {point} (visit {n})");
        std::process::abort();
    }
}

fn target() -> Option<(String, usize)> {
    let value = std::env::var(ENV).ok()?;
    match value.rsplit_once(':') {
        Some((name, n)) => Some((name.to_string(), n.parse().ok()?)),
        None => Some((value, 1)),
    }
}
