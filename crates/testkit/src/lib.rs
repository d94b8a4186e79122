//! Test helpers shared by the crates' fixture tests: where `../shared` is, typed access to the reference
//! fixtures (`../shared/fixtures/reference/*.safetensors`, spec §12), scratch folders that remove themselves,
//! the committed golden CSVs read by column name, a NaN-aware [`max_abs_diff`] for tolerance checks, and a seeded
//! mutation fuzzer for file parsers ([`fuzz`]), and the peak memory of a child process ([`peak_rss`]).
//!
//! Only used from tests, so failing to find or parse a fixture panics with a message naming the file.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod compare;
pub mod fuzz;
mod golden;
pub mod peak_rss;
mod scratch;

use std::io::Write as _;
use std::path::PathBuf;

pub use compare::{max_abs_diff, max_or_nan};
pub use golden::{csv_record, median};
use safetensors::{Dtype, SafeTensors};
pub use scratch::{ScratchDir, ScratchFile};

/// The project root (the workspace folder).
pub fn project_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `../shared` beside the project root (override with `UWDEPTH_SHARED`).
pub fn shared_dir() -> PathBuf {
    std::env::var_os("UWDEPTH_SHARED").map_or_else(|| project_root().join("../shared"), PathBuf::from)
}

/// Whether the reference fixtures (`../shared/fixtures/reference`) are here. Without them a test that needs them
/// says by name that it is skipped and why, and returns (so `cargo test` passes on a plain clone); with `CI=true` a
/// missing folder fails the test instead, so CI never skips one. Use [`require_shared!`].
pub fn shared_available(test: &str) -> bool {
    let fixtures = shared_dir().join("fixtures/reference");
    if fixtures.is_dir() {
        return true;
    }
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "{test}: CI=true, but the reference fixtures are missing: {}",
        fixtures.display()
    );
    // Written to the process's stderr, not through `eprintln!`, which the test harness captures (and hides for a
    // passing test): a skip must be visible in the `cargo test` output.
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {test}: needs the reference fixtures in {} (../shared beside the repository)",
        fixtures.display()
    );
    false
}

/// Returns from the test (after saying so by name) when the reference fixtures are missing; see
/// [`shared_available`].
#[macro_export]
macro_rules! require_shared {
    ($test:expr) => {
        if !$crate::shared_available(concat!(module_path!(), "::", $test)) {
            return;
        }
    };
}

/// A file under `../shared/fixtures/reference/`.
pub fn reference_path(name: &str) -> PathBuf {
    shared_dir().join("fixtures/reference").join(name)
}

/// The bundled example frames (`examples/flsea`).
pub fn examples_dir() -> PathBuf {
    project_root().join("examples/flsea")
}

/// A tensor read from a fixture: shape and values converted to `f64` (or raw bytes for `u8`).
#[derive(Clone, Debug)]
pub struct Tensor {
    /// The shape.
    pub shape: Vec<usize>,
    /// The values as f64.
    pub values: Vec<f64>,
    /// The original dtype.
    pub dtype: Dtype,
    /// The raw little-endian bytes.
    pub bytes: Vec<u8>,
}

impl Tensor {
    /// The values as f32 (exact for f32 tensors).
    pub fn f32(&self) -> Vec<f32> {
        assert_eq!(self.dtype, Dtype::F32, "tensor is {:?}", self.dtype);
        self.bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect()
    }

    /// The single value of a scalar or 1-element tensor.
    pub fn scalar(&self) -> f64 {
        assert_eq!(self.values.len(), 1, "tensor has shape {:?}", self.shape);
        self.values[0]
    }
}

/// A loaded fixture file.
pub struct Fixture {
    name: String,
    bytes: Vec<u8>,
}

impl Fixture {
    /// Loads `../shared/fixtures/reference/<name>`.
    pub fn load(name: &str) -> Self {
        let path = reference_path(name);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Self { name: name.to_string(), bytes }
    }

    /// The tensor `key`.
    pub fn tensor(&self, key: &str) -> Tensor {
        let st = SafeTensors::deserialize(&self.bytes).unwrap_or_else(|e| panic!("{}: {e}", self.name));
        let view = st.tensor(key).unwrap_or_else(|e| panic!("{}: {key}: {e}", self.name));
        let data = view.data();
        let values = match view.dtype() {
            Dtype::F32 => data.chunks_exact(4).map(|b| f64::from(f32::from_le_bytes(b.try_into().unwrap()))).collect(),
            Dtype::F64 => data.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap())).collect(),
            Dtype::I64 => data.chunks_exact(8).map(|b| i64::from_le_bytes(b.try_into().unwrap()) as f64).collect(),
            Dtype::U8 | Dtype::BOOL => data.iter().map(|&b| f64::from(b)).collect(),
            other => panic!("{}: {key}: unsupported dtype {other:?}", self.name),
        };
        Tensor { shape: view.shape().to_vec(), values, dtype: view.dtype(), bytes: data.to_vec() }
    }

    /// The keys of the fixture.
    pub fn keys(&self) -> Vec<String> {
        let st = SafeTensors::deserialize(&self.bytes).unwrap_or_else(|e| panic!("{}: {e}", self.name));
        st.names().into_iter().map(str::to_string).collect()
    }
}
