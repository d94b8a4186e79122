//! glibc's malloc, set up for uwdepth's allocation pattern: a forward pass or a training step allocates and frees
//! tens of large buffers (0.1-60 MB), the same sizes every frame.
//!
//! With glibc's defaults, each freed buffer over the mmap threshold is unmapped, and the free top of each heap is
//! handed back to the kernel (trimmed), so the next frame faults the same pages in again and the kernel zeroes
//! them: about 10 000 page faults and 30 ms of kernel time per forward pass at one thread on a 2-core VM (a tenth
//! of the pass; BENCHMARKS.md). Raising both thresholds ([`TUNABLES`]) keeps the freed memory in the process for
//! the next frame; the peak RSS stays the same, since the next frame needs the same buffers.
//!
//! The thresholds can only be set by `mallopt` (an `unsafe` C call, which the workspace forbids) or by the
//! `GLIBC_TUNABLES` environment variable, which glibc reads when a process starts. So [`restart_with_tuned_malloc`]
//! runs the program again, in the same process (`execve`: same pid, arguments, standard streams), with the
//! variable set. A program that embeds uwdepth can call it first thing in `main`, or be started with the
//! variable set ([`tunables`]).

use std::ffi::OsString;

/// The environment variable glibc reads its tunables from.
pub const TUNABLES_VAR: &str = "GLIBC_TUNABLES";
/// Blocks below this size come from malloc's heaps instead of their own mappings: glibc's maximum (half its
/// 64 MiB heap size on 64-bit systems), which the default dynamic threshold also grows to.
pub const MMAP_THRESHOLD_BYTES: usize = 32 << 20;
/// Free memory at the top of a heap is handed back to the kernel only above this size.
pub const TRIM_THRESHOLD_BYTES: usize = 1 << 30;

/// `GLIBC_TUNABLES`'s value: both thresholds. Both are needed: setting either one turns off glibc's dynamic
/// adjustment of the other, which alone made the forward pass's kernel time 3-4x worse.
pub fn tunables() -> String {
    format!("glibc.malloc.mmap_threshold={MMAP_THRESHOLD_BYTES}:glibc.malloc.trim_threshold={TRIM_THRESHOLD_BYTES}")
}

/// What [`restart_with_tuned_malloc`] did, when it returned.
#[derive(Debug)]
pub enum Restart {
    /// `GLIBC_TUNABLES` was set already (the restarted process, or the user's own settings, which are kept: set
    /// it empty to run with glibc's defaults).
    AlreadySet,
    /// Not a glibc Linux build: nothing to set.
    NotGlibc,
    /// The program could not be run again (its file is gone, for one); the process goes on with glibc's
    /// defaults.
    Failed(std::io::Error),
}

/// Runs this program again with [`tunables`] in `GLIBC_TUNABLES`, replacing the current process; returns only
/// when it does not ([`Restart`] says why). Call it before anything else, threads included.
pub fn restart_with_tuned_malloc() -> Restart {
    if std::env::var_os(TUNABLES_VAR).is_some() {
        return Restart::AlreadySet;
    }
    if !cfg!(all(target_os = "linux", target_env = "gnu")) {
        return Restart::NotGlibc;
    }
    restart_with(tunables().into())
}

#[cfg(unix)]
fn restart_with(value: OsString) -> Restart {
    use std::os::unix::process::CommandExt;
    let exe = match std::env::current_exe() {
        Ok(exe) => exe,
        Err(e) => return Restart::Failed(e),
    };
    let mut args = std::env::args_os();
    let mut command = std::process::Command::new(exe);
    if let Some(arg0) = args.next() {
        command.arg0(arg0);
    }
    // `exec` returns only on failure.
    Restart::Failed(command.args(args).env(TUNABLES_VAR, value).exec())
}

#[cfg(not(unix))]
fn restart_with(_value: OsString) -> Restart {
    Restart::NotGlibc
}

#[cfg(test)]
mod tests {
    use super::*;

    // glibc rejects an mmap threshold above half its heap size (and then keeps its defaults), so the value must
    // stay within it.
    const GLIBC_HEAP_MAX_BYTES: usize = 64 << 20;
    const _: () = assert!(MMAP_THRESHOLD_BYTES <= GLIBC_HEAP_MAX_BYTES / 2);
    const _: () = assert!(TRIM_THRESHOLD_BYTES >= MMAP_THRESHOLD_BYTES);

    #[test]
    fn the_tunables_name_both_thresholds() {
        assert_eq!(tunables(), "glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=1073741824");
    }
}
