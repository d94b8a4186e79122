//! Progress bars on stderr (hidden when stderr is not a terminal).

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `len` items labelled `what`.
pub fn bar(len: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} {per_sec} ETA {eta}") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    bar
}

/// Prints a line to stdout above the bar (`ProgressBar::println` prints nothing when the bar is hidden).
pub fn info(bar: &ProgressBar, line: &str) {
    bar.suspend(|| println!("{line}"));
}

/// Prints a warning to stderr above the bar.
pub fn warn(bar: &ProgressBar, line: &str) {
    bar.suspend(|| eprintln!("warning: {line}"));
}
