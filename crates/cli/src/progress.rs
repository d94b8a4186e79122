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

/// A counter of items of unknown number labelled `what`.
pub fn spinner(what: &str) -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    if let Ok(style) = ProgressStyle::with_template("{msg} {spinner} {pos} {per_sec}") {
        bar.set_style(style);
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

/// Warns that `what` (a frame, a file) was skipped because of `error`, with its causes.
pub fn warn_skipped(bar: &ProgressBar, what: impl std::fmt::Display, error: &(dyn std::error::Error + 'static)) {
    warn(bar, &format!("{what}: skipped: {}", error_text(error)));
}

/// An error and its causes joined by ": ", leaving out a cause that an earlier message already quotes (the library
/// errors name the operating system's error and also expose it as their source, which `{:#}` printed twice).
pub fn error_text(e: &(dyn std::error::Error + 'static)) -> String {
    let mut message = String::new();
    let mut next = Some(e);
    while let Some(cause) = next {
        let text = cause.to_string();
        if !message.contains(&text) {
            if !message.is_empty() {
                message.push_str(": ");
            }
            message.push_str(&text);
        }
        next = cause.source();
    }
    message
}
