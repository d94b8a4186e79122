//! Named float tensors read from a PyTorch `state_dict` (`.pth`, read directly) or a safetensors file, with
//! the bookkeeping a loader needs: which keys were used, which are missing, which were left over.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use crate::error::{ModelError, Result};

/// One tensor: shape and row-major `f32` values.
#[derive(Clone, Debug, PartialEq)]
pub struct RawTensor {
    /// The shape (PyTorch order).
    pub shape: Vec<usize>,
    /// The values, converted to `f32`.
    pub data: Vec<f32>,
}

/// Keys of the reference state dict that the forward pass never uses (spec §1.2, §1.6).
fn is_expected_unused(key: &str) -> bool {
    key.ends_with("num_batches_tracked") || key.starts_with("encoder.original_model.classifier.")
}

/// A loaded state dict.
#[derive(Debug)]
pub struct StateDict {
    path: PathBuf,
    tensors: BTreeMap<String, RawTensor>,
    used: BTreeSet<String>,
    missing: Vec<String>,
}

/// What a load used and left.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LoadReport {
    /// Keys read into the model.
    pub used: usize,
    /// Keys present but not used that are expected to be unused (classifier, `num_batches_tracked`).
    pub ignored: Vec<String>,
    /// Keys present but not part of UDFNet.
    pub unexpected: Vec<String>,
}

impl StateDict {
    /// Reads `.pth`/`.pt` (PyTorch pickle/ZIP, as `torch.save(model.state_dict())` writes) or `.safetensors`,
    /// chosen by extension.
    pub fn load(path: &Path) -> Result<Self> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or_default().to_ascii_lowercase();
        let tensors = match ext.as_str() {
            "safetensors" => read_safetensors(path)?,
            _ => read_pth(path)?,
        };
        if tensors.is_empty() {
            return Err(ModelError::Architecture { path: path.to_path_buf(), reason: "no float tensors".into() });
        }
        Ok(Self { path: path.to_path_buf(), tensors, used: BTreeSet::new(), missing: Vec::new() })
    }

    /// Builds a state dict from tensors in memory (tests, conversions).
    pub fn from_tensors(name: &str, tensors: BTreeMap<String, RawTensor>) -> Self {
        Self { path: PathBuf::from(name), tensors, used: BTreeSet::new(), missing: Vec::new() }
    }

    /// The file it came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The shape of `key`, if present.
    pub fn shape(&self, key: &str) -> Option<&[usize]> {
        self.tensors.get(key).map(|t| t.shape.as_slice())
    }

    /// Takes `key` out of the dict (no copy), checking its shape. A missing key is recorded (see
    /// [`finish`](Self::finish)) and returns `None`; a wrong shape is an architecture error at once.
    pub fn take(&mut self, key: &str, shape: &[usize]) -> Result<Option<RawTensor>> {
        let Some(t) = self.tensors.get(key) else {
            self.missing.push(key.to_string());
            return Ok(None);
        };
        if t.shape != shape {
            return Err(self.architecture(format!("{key} has shape {:?}, UDFNet needs {shape:?}", t.shape)));
        }
        self.used.insert(key.to_string());
        Ok(self.tensors.remove(key))
    }

    /// Like [`take`](Self::take), but a missing key is an error immediately.
    pub fn require(&mut self, key: &str, shape: &[usize]) -> Result<RawTensor> {
        self.take(key, shape)?.ok_or_else(|| self.architecture(format!("missing {key}")))
    }

    /// An architecture error for this file.
    pub fn architecture(&self, reason: String) -> ModelError {
        ModelError::Architecture { path: self.path.clone(), reason }
    }

    /// Ends a load: an error listing every missing key, or the report of used, ignored and unexpected keys.
    pub fn finish(self) -> Result<LoadReport> {
        if !self.missing.is_empty() {
            let n = self.missing.len();
            let shown: Vec<&str> = self.missing.iter().take(8).map(String::as_str).collect();
            return Err(ModelError::Architecture {
                path: self.path,
                reason: format!("{n} UDFNet tensor(s) missing, e.g. {}", shown.join(", ")),
            });
        }
        let (mut ignored, mut unexpected) = (Vec::new(), Vec::new());
        // Used tensors were removed by `take`: what is left was not used.
        for key in self.tensors.keys() {
            if is_expected_unused(key) { ignored.push(key.clone()) } else { unexpected.push(key.clone()) }
        }
        Ok(LoadReport { used: self.used.len(), ignored, unexpected })
    }
}

fn read_pth(path: &Path) -> Result<BTreeMap<String, RawTensor>> {
    let err = |reason: String| ModelError::Read { path: path.to_path_buf(), reason };
    let reader = pytorch_reader::PytorchReader::new(path).map_err(|e| err(e.to_string()))?;
    let mut out = BTreeMap::new();
    for (name, t) in reader.tensors() {
        let bytes = t.read().map_err(|e| err(format!("{name}: {e}")))?;
        let data: Vec<f32> = match t.dtype() {
            pytorch_reader::DType::F32 => {
                bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
            }
            pytorch_reader::DType::F64 => bytes
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)
                .collect(),
            // Integer buffers (num_batches_tracked) carry no weights.
            _ => continue,
        };
        out.insert(name.clone(), RawTensor { shape: t.shape().to_vec(), data });
    }
    Ok(out)
}

fn read_safetensors(path: &Path) -> Result<BTreeMap<String, RawTensor>> {
    let err = |reason: String| ModelError::Read { path: path.to_path_buf(), reason };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| err(e.to_string()))?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let data: Vec<f32> = match view.dtype() {
            safetensors::Dtype::F32 => {
                view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
            }
            safetensors::Dtype::F64 => view
                .data()
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)
                .collect(),
            _ => continue,
        };
        out.insert(name, RawTensor { shape: view.shape().to_vec(), data });
    }
    Ok(out)
}
