//! The peak resident memory of a child process, for tests that check memory does not grow with the input.

use std::io::Read;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

/// How often the child's `/proc/<pid>/status` is read.
const POLL: Duration = Duration::from_millis(5);

/// Runs `command` to its end and returns its output and its peak resident memory in kB: the last `VmHWM` (the
/// kernel's high-water mark) read from `/proc/<pid>/status` while it ran, so only a peak in its last few
/// milliseconds could be missed. `None` where `/proc` does not report it (not Linux).
pub fn run_measuring_peak_rss(command: &mut Command) -> (Output, Option<u64>) {
    let mut child = command.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let status_path = format!("/proc/{}/status", child.id());
    let drain = |mut pipe: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            pipe.read_to_end(&mut bytes).unwrap();
            bytes
        })
    };
    let stdout = drain(Box::new(child.stdout.take().unwrap()));
    let stderr = drain(Box::new(child.stderr.take().unwrap()));
    let mut peak_kb = None;
    let status = loop {
        if let Some(kb) = std::fs::read_to_string(&status_path).ok().and_then(|s| high_water_kb(&s)) {
            peak_kb = Some(peak_kb.map_or(kb, |p: u64| p.max(kb)));
        }
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        std::thread::sleep(POLL);
    };
    let output = Output { status, stdout: stdout.join().unwrap(), stderr: stderr.join().unwrap() };
    (output, peak_kb)
}

fn high_water_kb(status: &str) -> Option<u64> {
    status.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_that_holds_more_memory_has_a_higher_peak() {
        if !std::path::Path::new("/proc/self/status").exists() {
            return;
        }
        // The shell keeps a command substitution's output in its own memory (dash: about twice the bytes).
        let run = |bytes: u64| {
            let script = format!("x=$(head -c {bytes} /dev/zero | tr '\\0' a); sleep 0.1");
            let (out, peak) = run_measuring_peak_rss(Command::new("sh").args(["-c", &script]));
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            peak.unwrap()
        };
        let (small_kb, large_kb) = (run(1_000_000), run(50_000_000));
        assert!(small_kb < 20_000 && large_kb > 50_000, "{small_kb} kB, {large_kb} kB");
    }
}
