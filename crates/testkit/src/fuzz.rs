//! A small, seeded mutation fuzzer for the parsers of user files, run as ordinary tests on stable Rust: each input
//! is a valid seed file with a few mutations (bytes flipped or set to 0x00/0xFF, little-endian integers in headers
//! set to extremes, truncation, insertion, deletion, duplicated chunks) or plain random bytes. The property: every
//! input gives `Ok` or a typed error, never a panic, within a time bound per input and a bound on the process's
//! peak memory. Deterministic: the same seed gives the same inputs, so a failure names an input that reproduces.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::time::Instant;

/// The slowest a parser may be on one input.
pub const MAX_SECONDS_PER_INPUT: f64 = 5.0;
/// The largest peak resident memory of the test process (`VmHWM`, Linux) after a fuzz run: the readers refuse
/// images over 100 megapixels (300 MB as RGB) before allocating, so a few GB means an unbounded allocation.
pub const MAX_PEAK_RSS_MB: u64 = 2048;

/// What a fuzz run saw.
#[derive(Debug, Default)]
pub struct FuzzReport {
    /// Inputs tried.
    pub inputs: usize,
    /// Inputs the parser accepted.
    pub accepted: usize,
    /// Inputs it refused with an error.
    pub refused: usize,
    /// The slowest input, seconds.
    pub slowest_s: f64,
}

/// SplitMix64: the fuzzer's own generator (the testkit depends on no workspace crate).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Mutates `data` in place with 1 to 4 random edits.
fn mutate(data: &mut Vec<u8>, rng: &mut Rng) {
    for _ in 0..1 + rng.below(4) {
        let len = data.len();
        match rng.below(8) {
            0 if len > 0 => {
                let i = rng.below(len);
                data[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                data[i] = if rng.below(2) == 0 { 0x00 } else { 0xFF };
            }
            2 if len >= 4 => {
                // A header field: 2 or 4 bytes, mostly near the start, set to an extreme.
                let width = if rng.below(2) == 0 { 2 } else { 4 };
                let i = rng.below(len.min(512).saturating_sub(width) + 1);
                let value: u32 = [0, 1, 0x7FFF_FFFF, 0xFFFF_FFFF, 65_000, 100_000][rng.below(6)];
                let bytes = value.to_le_bytes();
                let end = (i + width).min(len);
                data[i..end].copy_from_slice(&bytes[..end - i]);
            }
            3 => data.truncate(rng.below(len + 1)),
            4 => {
                let i = rng.below(len + 1);
                let extra: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.next() as u8).collect();
                data.splice(i..i, extra);
            }
            5 if len > 0 => {
                let i = rng.below(len);
                let n = rng.below((len - i).min(64)) + 1;
                data.drain(i..i + n);
            }
            6 if len > 0 => {
                let i = rng.below(len);
                let n = rng.below((len - i).min(64)) + 1;
                let chunk = data[i..i + n].to_vec();
                let at = rng.below(len + 1);
                data.splice(at..at, chunk);
            }
            _ => {
                // Text parsers: a separator, a number that overflows, a NaN or a stray character.
                let tokens: [&[u8]; 8] = [b",", b"\n", b"\r", b"1e308", b"nan", b"-", b"\"", b"99999999999999999999"];
                let token = tokens[rng.below(tokens.len())];
                let i = rng.below(len + 1);
                data.splice(i..i, token.iter().copied());
            }
        }
    }
}

/// Runs `parse` on `count` inputs derived from `seeds` (one in 16 is plain random bytes), each written to a file
/// named `input.<extension>` in a scratch folder. Panics (failing the test) on a panic of the parser, an input
/// slower than [`MAX_SECONDS_PER_INPUT`], or a peak memory above [`MAX_PEAK_RSS_MB`]; the message names the input
/// number and the seed that reproduce it.
pub fn fuzz_file_parser<T, E>(
    name: &str,
    seeds: &[Vec<u8>],
    extension: &str,
    count: usize,
    seed: u64,
    parse: impl Fn(&Path) -> Result<T, E>,
) -> FuzzReport {
    assert!(!seeds.is_empty(), "{name}: no seed inputs");
    let dir = crate::ScratchDir::new(&format!("fuzz-{name}"));
    let path = dir.join(format!("input.{extension}"));
    let mut rng = Rng(seed);
    let mut report = FuzzReport::default();
    for i in 0..count {
        let data = if rng.below(16) == 0 {
            (0..rng.below(256)).map(|_| rng.next() as u8).collect()
        } else {
            let mut data = seeds[rng.below(seeds.len())].clone();
            mutate(&mut data, &mut rng);
            data
        };
        std::fs::write(&path, &data).unwrap();
        let start = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| parse(&path).is_ok()));
        let seconds = start.elapsed().as_secs_f64();
        let Ok(accepted) = outcome else {
            panic!("{name}: input {i} (fuzz seed {seed}, {} bytes) made the parser panic", data.len());
        };
        assert!(
            seconds <= MAX_SECONDS_PER_INPUT,
            "{name}: input {i} (fuzz seed {seed}) took {seconds:.1} s: a hang or an unbounded loop"
        );
        report.inputs += 1;
        report.slowest_s = report.slowest_s.max(seconds);
        if accepted {
            report.accepted += 1;
        } else {
            report.refused += 1;
        }
    }
    if let Some(peak_mb) = peak_rss_mb() {
        assert!(peak_mb <= MAX_PEAK_RSS_MB, "{name}: peak memory {peak_mb} MB after fuzzing: an unbounded allocation");
    }
    eprintln!(
        "fuzz {name}: {} inputs, {} accepted, {} refused with an error, 0 panics, slowest {:.3} s, peak RSS {} MB",
        report.inputs,
        report.accepted,
        report.refused,
        report.slowest_s,
        peak_rss_mb().map_or("?".to_string(), |m| m.to_string())
    );
    report
}

/// The process's peak resident memory in MB (`VmHWM` of `/proc/self/status`), where Linux reports it.
pub fn peak_rss_mb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_inputs_and_a_panic_fails() {
        let seeds = vec![b"row,column,depth\n1,2,3\n".to_vec()];
        let collect = |seed| {
            let seen = std::cell::RefCell::new(Vec::new());
            fuzz_file_parser("determinism", &seeds, "csv", 50, seed, |p| {
                seen.borrow_mut().push(std::fs::read(p).unwrap());
                Ok::<(), ()>(())
            });
            seen.into_inner()
        };
        assert_eq!(collect(7), collect(7));
        assert_ne!(collect(7), collect(8));
        let panicked = catch_unwind(|| {
            fuzz_file_parser("panics", &seeds, "csv", 5, 1, |_| -> Result<(), ()> { panic!("parser bug") })
        });
        assert!(panicked.is_err(), "a parser panic must fail the fuzz run");
    }
}
