//! Option values every command refuses in its argument parser, before it reads a file or allocates: counts of 0,
//! sizes beyond what the model or memory can take. And how an I/O error reads.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth};
use uwdepth_testkit::examples_dir;

#[test]
fn zero_counts_and_huge_sizes_are_refused_by_the_parser() {
    let dir = scratch("arguments");
    let csv = examples_dir().join("dataset.csv");
    let out = dir.join("out");
    let (csv, out) = (s(&csv), s(&out));
    let at_least_one = "expected a whole number of at least 1";
    let cases: &[(&[&str], &str)] = &[
        // Each of these used to be replaced by 1 without a word.
        (&["infer", "--dataset", csv, "--out", out, "--batch-size", "0"], at_least_one),
        (&["infer", "--dataset", csv, "--out", out, "--max-priors", "0"], at_least_one),
        (&["eval", "--dataset", csv, "--out", out, "--batch-size", "0"], at_least_one),
        (&["eval", "--dataset", csv, "--out", out, "--max-priors=-3"], at_least_one),
        (&["train", "--dataset", csv, "--out", out, "--batch-size", "0"], at_least_one),
        (&["prior-maps", "--dataset", csv, "--out", out, "--max-priors", "0"], at_least_one),
        (&["priors", "--images", out, "--poses", out, "--gap", "0"], at_least_one),
        (&["bench", "model", "--iters", "0"], at_least_one),
        (&["bench", "train-step", "--batch-size", "0"], at_least_one),
        (&["bench", "priors", "--iters", "0"], at_least_one),
        (&["bench", "conv3x3", "--iters", "0"], at_least_one),
        (&["bench", "conv3x3", "--layer", "up9.convA"], "unknown --layer up9.convA; one of up5.convA"),
        // The patch count was checked only after every frame had been loaded at this size.
        (&["train", "--dataset", csv, "--out", out, "--from-scratch", "--input-size", "32000x32000"], "patches"),
        (&["train", "--dataset", csv, "--out", out, "--from-scratch", "--input-size", "100x64"], "multiples of 32"),
        // 100000 x 100000 grids asked for 40 GB per map.
        (&["prior-maps", "--dataset", csv, "--out", out, "--height", "100000", "--width", "100000"], "from 1 to 8192"),
        (&["prior-maps", "--dataset", csv, "--out", out, "--width", "0"], "from 1 to 8192"),
        (&["prior-maps", "--dataset", csv, "--out", out, "--sigma-px", "nan"], "--sigma-px NaN must be a positive"),
    ];
    for (args, message) in cases {
        let run = uwdepth(args);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{args:?} should fail");
        assert!(stderr.contains(message), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    assert!(!dir.join("out").exists(), "a refused command wrote its output folder");
}

#[test]
fn an_option_of_another_mode_is_an_error_not_ignored() {
    let dir = scratch("arguments-mode");
    let csv = examples_dir().join("dataset.csv");
    let out = dir.join("out");
    let (csv, out) = (s(&csv), s(&out));
    // clap drops `requires` when an argument conflicting with the required one is present, so each of these ran
    // and silently did without the option (eval --split test scored all 12 frames).
    let w = "weights.pth";
    let cases: &[(&[&str], &str)] = &[
        (&["eval", "--weights", w, "--dataset", csv, "--out", out, "--split", "test"], "--split selects FLSea"),
        (&["prior-maps", "--dataset", csv, "--out", out, "--split", "train"], "--split selects FLSea"),
        (&["priors", "--dataset", csv, "--out", out, "--focal-px", "5"], "--focal-px applies only with --stereo"),
        (&["priors", "--dataset", csv, "--out", out, "--doffs-px=-3"], "--doffs-px applies only with --stereo"),
        (&["priors", "--dataset", csv, "--out", out, "--gap", "3"], "--gap applies only with --images"),
        (&["priors", "--dataset", csv, "--out", out, "--depth-dir", out], "--depth-dir applies only with --images"),
        (&["priors", "--dataset", csv, "--out", out, "--depth", csv], "--depth applies only with --pair"),
        (
            &["infer", "--weights", w, "--dataset", csv, "--out", out, "--priors", csv],
            "--priors applies only with --image",
        ),
        (&["infer", "--weights", w, "--dataset", csv, "--out", out, "--priors-dir", out], "--priors-dir applies only"),
        // Frames that are not in the data set used to leave the panels empty without a word.
        (
            &["eval", "--weights", w, "--dataset", csv, "--out", out, "--panel-frames", "0003,99,nosuch"],
            "--panel-frames: 2 name(s) no frame of",
        ),
    ];
    for (args, message) in cases {
        let run = uwdepth(args);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{args:?} should fail");
        assert!(stderr.contains(message), "{args:?}: {stderr}");
    }
    assert!(!dir.join("out").exists(), "a refused command wrote its output folder");
}

#[test]
fn an_io_error_names_the_file_and_the_system_error_once() {
    let dir = scratch("io-error");
    let missing = dir.join("no-such-weights.pth");
    let csv = examples_dir().join("dataset.csv");
    let run = uwdepth(&["infer", "--weights", s(&missing), "--dataset", s(&csv), "--out", s(&dir.join("out"))]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(stderr.contains("no-such-weights.pth"), "{stderr}");
    // The chain used to print the cause a second time after the message that already quoted it.
    assert_eq!(stderr.matches("(os error 2)").count(), 1, "{stderr}");
}
