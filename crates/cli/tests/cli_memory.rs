//! Peak memory does not grow with the number of frames: `train` (with its validation set) and `priors --poses`
//! run on a small and an eight- to ten-times larger synthetic sequence, each process's peak resident memory read from
//! `/proc` while it runs (uwdepth_testkit::peak_rss). Linux only; elsewhere the tests say they skipped.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Command;

use common::{s, scratch, uwdepth};
use uwdepth_testkit::peak_rss::run_measuring_peak_rss;

/// The larger run may use at most this much more peak memory (the bound; docs/reliability.md quotes it)...
const MAX_GROWTH: f64 = 1.10;
/// ... plus this much, for the allocator: `priors --poses` peaks at 9-14 MB, where glibc's heap alone varied by
/// 0.9-1.4 MB between 20 and 160 frames (once 10.4 %, in CI). Keeping each 160x100 frame's image would add at
/// least 6.7 MB (8-bit RGB) over the 140 more frames, so growth with the data still fails.
const ALLOCATOR_SLACK_KB: f64 = 2048.0;

/// The larger run's peak is within the bound of the smaller one's (false on NaN).
fn within_bound(small_kb: f64, large_kb: f64) -> bool {
    large_kb <= MAX_GROWTH * small_kb + ALLOCATOR_SLACK_KB
}

fn peak_kb(args: &[&str]) -> Option<u64> {
    let (out, peak) = run_measuring_peak_rss(Command::new(env!("CARGO_BIN_EXE_uwdepth")).args(args));
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    peak
}

fn synth(out: &std::path::Path, frames: &str, size: &str, priors: &str) {
    let run =
        uwdepth(&["synth", "--frames", frames, "--size", size, "--priors", priors, "--seed", "3", "--out", s(out)]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

fn say_skipped(test: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: /proc does not report peak memory here");
}

#[test]
fn train_peak_memory_does_not_grow_with_the_data_set() {
    let dir = scratch("memory-train");
    let seq = dir.join("seq");
    synth(&seq, "80", "256x224", "100");
    // The first 8 frames as an index of their own, beside the full one (the rows are relative to the folder).
    let full = std::fs::read_to_string(seq.join("dataset.csv")).unwrap();
    let first_8: String = full.lines().take(8).map(|l| format!("{l}\n")).collect();
    std::fs::write(seq.join("first8.csv"), first_8).unwrap();
    let mut peaks = Vec::new();
    // The same number of steps (40 of batch 2) and of validation forwards (80) either way, so that only the data
    // set's size differs: 8 frames for 10 epochs, 80 frames for 1. (With 1 epoch of each, the longer run's extra
    // steps alone, through the allocator's fragmentation, gave 3-10 % more.)
    for (index, epochs) in [("first8.csv", "10"), ("dataset.csv", "1")] {
        let csv = seq.join(index);
        let out = dir.join(format!("run-{index}"));
        let args = [
            "train",
            "--dataset",
            s(&csv),
            "--val-dataset",
            s(&csv),
            "--from-scratch",
            "--epochs",
            epochs,
            "--batch-size",
            "2",
            "--input-size",
            "256x224",
            "--threads",
            "2",
            "--out",
            s(&out),
        ];
        let Some(kb) = peak_kb(&args) else { return say_skipped("train_peak_memory_does_not_grow_with_the_data_set") };
        peaks.push(kb);
    }
    let (small, large) = (peaks[0] as f64, peaks[1] as f64);
    assert!(within_bound(small, large), "8 frames: {small} kB, 80 frames: {large} kB");
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "train peak RSS: 8 frames {small} kB, 80 frames {large} kB");
}

#[test]
fn triangulation_priors_peak_memory_does_not_grow_with_the_sequence() {
    let dir = scratch("memory-priors");
    let mut peaks = Vec::new();
    for frames in ["20", "160"] {
        let seq = dir.join(format!("seq{frames}"));
        synth(&seq, frames, "160x100", "0");
        let out = dir.join(format!("priors{frames}"));
        let args = [
            "priors",
            "--images",
            &format!("{}/imgs", s(&seq)),
            "--poses",
            &format!("{}/poses.txt", s(&seq)),
            "--intrinsics",
            &format!("{}/intrinsics.json", s(&seq)),
            "--gap",
            "10",
            "--out",
            s(&out),
        ];
        let Some(kb) = peak_kb(&args) else {
            return say_skipped("triangulation_priors_peak_memory_does_not_grow_with_the_sequence");
        };
        peaks.push(kb);
    }
    let (small, large) = (peaks[0] as f64, peaks[1] as f64);
    assert!(within_bound(small, large), "20 frames: {small} kB, 160 frames: {large} kB");
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "priors --poses peak RSS: 20 frames {small} kB, 160 frames {large} kB");
}
