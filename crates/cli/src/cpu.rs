//! The CPU check at start: x86-64 builds target x86-64-v3 (`.cargo/config.toml`), and a CPU without one of
//! its features would die of an illegal instruction somewhere in the work. Say so up front instead.
//!
//! The check itself is compiled for x86-64-v3 too, and the compiler may use the new instructions anywhere: AVX
//! moves for a 16-byte copy, SSE/AVX for a few bit tests it combines, BMI2's `shrx` for a shift by a variable.
//! So the check is kept to the plainest scalar code: CPUID registers tested against constant masks, every value
//! passed through `black_box` so nothing is combined, static byte strings written to stderr one by one, then
//! `exit`. `is_x86_feature_detected!` cannot be used: it answers `true` without asking the CPU for every feature
//! the code was compiled with. Tested under `qemu-x86_64 -cpu Westmere` (a CPU without AVX): the debug build in
//! `cli_priors`, the release build in `.ci/run`.

use std::hint::black_box;
use std::io::Write;

/// A CPUID register that holds feature flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Register {
    /// Leaf 1, ECX.
    Leaf1Ecx,
    /// Leaf 7 sub-leaf 0, EBX.
    Leaf7Ebx,
    /// Extended leaf 0x8000_0001, ECX.
    Ext1Ecx,
}

/// One feature of x86-64-v3: its name, whether this binary was compiled to use it, and where CPUID reports it.
#[derive(Clone, Copy, Debug)]
pub struct Requirement {
    /// The name as `-C target-feature` spells it.
    pub name: &'static str,
    /// Compiled in (`cfg!(target_feature)`).
    pub compiled: bool,
    /// The CPUID register of its flag.
    pub register: Register,
    /// The flag's bit, as a mask.
    pub mask: u32,
}

macro_rules! requirement {
    ($name:tt, $register:ident, $bit:literal) => {
        Requirement {
            name: $name,
            compiled: cfg!(target_feature = $name),
            register: Register::$register,
            mask: 1 << $bit,
        }
    };
}

/// The x86-64-v3 features the compiler may use.
pub const FEATURES: [Requirement; 8] = [
    requirement!("avx", Leaf1Ecx, 28),
    requirement!("avx2", Leaf7Ebx, 5),
    requirement!("fma", Leaf1Ecx, 12),
    requirement!("bmi1", Leaf7Ebx, 3),
    requirement!("bmi2", Leaf7Ebx, 8),
    requirement!("f16c", Leaf1Ecx, 29),
    requirement!("lzcnt", Ext1Ecx, 5),
    requirement!("movbe", Leaf1Ecx, 22),
];

/// The three flag registers of this CPU (0 for a leaf it does not have). The operating system's support for
/// the AVX register state (XGETBV) is not read; every current kernel enables it.
#[cfg(target_arch = "x86_64")]
#[inline(never)]
fn flag_registers() -> [u32; 3] {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    const EXTENDED: u32 = 0x8000_0000;
    let leaf1 = black_box(__cpuid(1).ecx);
    let leaf7 = if black_box(__cpuid(0).eax) >= 7 { black_box(__cpuid_count(7, 0).ebx) } else { 0 };
    let ext1 = if black_box(__cpuid(EXTENDED).eax) > EXTENDED { black_box(__cpuid(EXTENDED + 1).ecx) } else { 0 };
    [leaf1, leaf7, ext1]
}

/// Other architectures: no flag is read (aarch64 always has FMA, and nothing is compiled in).
#[cfg(not(target_arch = "x86_64"))]
fn flag_registers() -> [u32; 3] {
    [0; 3]
}

/// Whether the CPU with these flag registers has `feature`.
fn has(registers: &[u32; 3], feature: &Requirement) -> bool {
    let value = match feature.register {
        Register::Leaf1Ecx => black_box(registers[0]),
        Register::Leaf7Ebx => black_box(registers[1]),
        Register::Ext1Ecx => black_box(registers[2]),
    };
    black_box(value & feature.mask) != 0
}

/// Whether `feature` is compiled in and absent.
fn lacks(registers: &[u32; 3], feature: &Requirement) -> bool {
    feature.compiled && !has(registers, feature)
}

/// Writes the error for the features the CPU with `registers` lacks (scalar code only; see the module docs).
fn write_unsupported(out: &mut impl Write, registers: &[u32; 3]) -> std::io::Result<()> {
    out.write_all(
        b"error: this uwdepth binary was built for x86-64-v3 CPUs (AVX2 and FMA: Intel Core since 2013, AMD since \
          2015, not every Atom, Celeron or Pentium), and this CPU lacks",
    )?;
    let mut first = true;
    for i in 0..FEATURES.len() {
        let feature = &FEATURES[black_box(i)];
        if lacks(registers, feature) {
            out.write_all(if first { b" " } else { b", " })?;
            out.write_all(feature.name.as_bytes())?;
            first = false;
        }
    }
    out.write_all(
        b". Build the portable binary instead: RUSTFLAGS=\"-C target-cpu=x86-64\" cargo build --release -p uwdepth \
          (the same results; sparse-prior detection about 2.5x slower)\n",
    )
}

/// Exits with status 1 and the error when this CPU lacks a feature the binary was compiled for. Call it first.
#[inline(never)]
pub fn exit_if_unsupported() {
    let registers = flag_registers();
    let mut any = false;
    for i in 0..FEATURES.len() {
        any = black_box(any || lacks(&registers, &FEATURES[black_box(i)]));
    }
    if any {
        let _ = write_unsupported(&mut std::io::stderr().lock(), &registers);
        std::process::exit(1);
    }
}

/// What this binary was built for, for benchmark reports: `x86-64-v3`, `portable x86-64`, or the architecture.
pub fn build_target() -> &'static str {
    let compiled = FEATURES.iter().filter(|f| f.compiled).count();
    if cfg!(not(target_arch = "x86_64")) {
        std::env::consts::ARCH
    } else if compiled == FEATURES.len() {
        "x86-64-v3"
    } else if compiled > 0 {
        "x86-64 with some v3 features"
    } else {
        "portable x86-64"
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_error_lists_the_missing_compiled_features() {
        // A CPU with only AVX, F16C and FMA, as a binary compiled for all of x86-64-v3 would see it.
        let registers = [(1 << 28) | (1 << 29) | (1 << 12), 0, 0];
        let all: Vec<Requirement> = FEATURES.iter().map(|f| Requirement { compiled: true, ..*f }).collect();
        let lacking: Vec<&str> = all.iter().filter(|f| lacks(&registers, f)).map(|f| f.name).collect();
        assert_eq!(lacking, ["avx2", "bmi1", "bmi2", "lzcnt", "movbe"]);
        let mut out = Vec::new();
        write_unsupported(&mut out, &[0, 0, 0]).unwrap();
        let text = String::from_utf8(out).unwrap();
        let compiled: Vec<&str> = FEATURES.iter().filter(|f| f.compiled).map(|f| f.name).collect();
        if !compiled.is_empty() {
            assert!(text.contains(&format!("this CPU lacks {}. Build the portable", compiled.join(", "))), "{text}");
        }
    }

    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    #[test]
    fn cpuid_agrees_with_the_kernels_cpu_flags() {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap();
        let flags: Vec<&str> =
            cpuinfo.lines().find(|l| l.starts_with("flags")).unwrap().split_whitespace().skip(2).collect();
        let registers = flag_registers();
        for feature in &FEATURES {
            // The kernel calls LZCNT "abm" (advanced bit manipulation, AMD's name).
            let flag = if feature.name == "lzcnt" { "abm" } else { feature.name };
            assert_eq!(
                has(&registers, feature),
                flags.contains(&flag),
                "{}: CPUID and /proc/cpuinfo differ",
                feature.name
            );
        }
    }
}
