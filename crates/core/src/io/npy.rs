//! A minimal reader and writer of NumPy `.npy` files holding little-endian `f32`/`f64` 2-D arrays
//! (format versions 1.0, 2.0 and 3.0, C order).

use std::io::Write;
use std::path::Path;

use crate::error::{CoreError, Result};
use crate::io::atomic::write_atomic;
use crate::io::read_nonempty;

const MAGIC: &[u8] = b"\x93NUMPY";
/// Header block alignment required by the format.
const HEADER_ALIGN: usize = 64;

/// A 2-D array read from a `.npy` file, converted to `f64`.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Row-major values.
    pub data: Vec<f64>,
}

fn bad(path: &Path, reason: impl ToString) -> CoreError {
    CoreError::decode(path, "NPY", reason)
}

/// Reads a 2-D `f32` or `f64` array; a 3-D array with a singleton leading or trailing axis (`1xHxW`, `HxWx1`)
/// is accepted as `HxW`.
pub fn read_npy_2d(path: &Path) -> Result<NpyArray> {
    parse_npy_2d(path, &read_nonempty(path)?)
}

/// ZIP local file header signature.
const ZIP_LOCAL_HEADER: u32 = 0x0403_4b50;
/// Fixed part of a ZIP local file header.
const ZIP_HEADER_LEN: usize = 30;
/// ZIP compression methods NumPy writes: `np.savez` stores, `np.savez_compressed` deflates.
const ZIP_STORED: u16 = 0;
const ZIP_DEFLATED: u16 = 8;

/// Reads a 2-D array from a NumPy `.npz` archive (`np.savez` or `np.savez_compressed`): the member `name`
/// (e.g. `arr_0`), or the first member when `name` is `None`.
pub fn read_npz_2d(path: &Path, name: Option<&str>) -> Result<NpyArray> {
    let bytes = read_nonempty(path)?;
    let le16 = |at: usize| bytes.get(at..at + 2).map(|b| u16::from_le_bytes([b[0], b[1]]));
    let le32 = |at: usize| bytes.get(at..at + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
    let bad_zip = |reason: String| CoreError::decode(path, "NPZ", reason);
    let mut at = 0;
    let mut members = Vec::new();
    while le32(at) == Some(ZIP_LOCAL_HEADER) {
        let field = |off: usize| le16(at + off).ok_or_else(|| bad_zip("truncated member header".into()));
        let (flags, method) = (field(6)?, field(8)?);
        let size = le32(at + 18).ok_or_else(|| bad_zip("truncated member header".into()))? as usize;
        let (name_len, extra_len) = (usize::from(field(26)?), usize::from(field(28)?));
        let name_start = at + ZIP_HEADER_LEN;
        let member = bytes
            .get(name_start..name_start + name_len)
            .map(|n| String::from_utf8_lossy(n).into_owned())
            .ok_or_else(|| bad_zip("truncated member name".into()))?;
        let data_start = name_start + name_len + extra_len;
        if flags & 0x8 != 0 || size == u32::MAX as usize {
            return Err(bad_zip(format!("member {member} uses a data descriptor or ZIP64, which is not supported")));
        }
        let data =
            bytes.get(data_start..data_start + size).ok_or_else(|| bad_zip(format!("member {member} is truncated")))?;
        let wanted = name.is_none_or(|n| member == format!("{n}.npy") || member == n);
        if wanted {
            let raw = match method {
                ZIP_STORED => data.to_vec(),
                ZIP_DEFLATED => miniz_oxide::inflate::decompress_to_vec(data)
                    .map_err(|e| bad_zip(format!("member {member}: corrupt deflate data ({e:?})")))?,
                other => return Err(bad_zip(format!("member {member}: compression method {other} is not supported"))),
            };
            return parse_npy_2d(path, &raw);
        }
        members.push(member);
        at = data_start + size;
    }
    Err(bad_zip(match name {
        Some(n) => format!("no member {n}.npy (members: {})", members.join(", ")),
        None => "no array in the archive".into(),
    }))
}

fn parse_npy_2d(path: &Path, bytes: &[u8]) -> Result<NpyArray> {
    if !bytes.starts_with(MAGIC) || bytes.len() < 10 {
        return Err(bad(path, "missing the \\x93NUMPY magic"));
    }
    let (header_len, header_start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(bad(path, format!("unsupported format version {v}"))),
    };
    let data_start = header_start + header_len;
    let header = bytes
        .get(header_start..data_start)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| bad(path, "truncated or non-text header"))?;
    let descr = dict_value(header, "descr").ok_or_else(|| bad(path, "header has no 'descr'"))?;
    let fortran = dict_value(header, "fortran_order").ok_or_else(|| bad(path, "header has no 'fortran_order'"))?;
    let shape = dict_value(header, "shape").ok_or_else(|| bad(path, "header has no 'shape'"))?;
    if fortran.trim() != "False" {
        return Err(unsupported(path, "array order", "Fortran order", "C order"));
    }
    let width = match descr.trim().trim_matches(|c| c == '\'' || c == '"') {
        "<f4" => 4,
        "<f8" => 8,
        other => {
            return Err(unsupported(path, "dtype", other, "<f4 or <f8 (little-endian float32/float64)"));
        }
    };
    let dims: Vec<usize> = shape
        .trim()
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| bad(path, format!("bad shape entry {s:?}"))))
        .collect::<Result<_>>()?;
    let (rows, cols) = match dims[..] {
        [r, c] | [1, r, c] | [r, c, 1] => (r, c),
        _ => {
            return Err(unsupported(path, "shape", &format!("{dims:?}"), "2-D (HxW, 1xHxW or HxWx1)"));
        }
    };
    let payload = &bytes[data_start.min(bytes.len())..];
    // Checked: a header may declare any shape, and a product that wraps could match a short payload.
    let expected = rows
        .checked_mul(cols)
        .and_then(|n| n.checked_mul(width))
        .ok_or_else(|| bad(path, format!("shape {rows}x{cols} is too large")))?;
    if payload.len() != expected {
        return Err(bad(path, format!("data has {} bytes, shape {rows}x{cols} needs {expected}", payload.len())));
    }
    let data = if width == 4 {
        payload.chunks_exact(4).map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))).collect()
    } else {
        payload.chunks_exact(8).map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])).collect()
    };
    Ok(NpyArray { rows, cols, data })
}

fn unsupported(path: &Path, what: &'static str, found: &str, expected: &str) -> CoreError {
    CoreError::Unsupported { path: path.to_path_buf(), what, found: found.into(), expected: expected.into() }
}

/// The text of `'key': value` in a NumPy header dict: a parenthesised tuple, or up to the next `,` or `}`.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let start = header.find(&format!("'{key}'")).or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = header[start + key.len() + 2..].trim_start().strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') { rest.find(')')? + 1 } else { rest.find([',', '}'])? };
    Some(&rest[..end])
}

/// Writes a 2-D `f32` array (`<f4`, C order, format 1.0) atomically.
pub fn write_npy_f32(path: &Path, rows: usize, cols: usize, data: &[f32]) -> Result<()> {
    if data.len() != rows * cols {
        return Err(CoreError::SizeMismatch { what: "npy data", found: data.len(), expected: rows * cols });
    }
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Pad with spaces so that magic + version + length + header + '\n' is a multiple of 64.
    let unpadded = MAGIC.len() + 2 + 2 + header.len() + 1;
    header.push_str(&" ".repeat((HEADER_ALIGN - unpadded % HEADER_ALIGN) % HEADER_ALIGN));
    header.push('\n');
    let header_len = u16::try_from(header.len()).map_err(|_| bad(path, "header too long"))?;
    write_atomic(path, |w| {
        let io = |e| CoreError::io(path, "write", e);
        w.write_all(MAGIC).map_err(io)?;
        w.write_all(&[1, 0]).map_err(io)?;
        w.write_all(&header_len.to_le_bytes()).map_err(io)?;
        w.write_all(header.as_bytes()).map_err(io)?;
        for v in data {
            w.write_all(&v.to_le_bytes()).map_err(io)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {

    #[test]
    fn npz_members_are_read_stored_or_deflated() {
        uwdepth_testkit::require_shared!("npz_members_are_read_stored_or_deflated");
        // The shipped Middlebury disparity: np.savez_compressed, one member arr_0, float32 500x741, inf = unknown.
        let path = uwdepth_testkit::shared_dir().join("data/middlebury-motorcycle/motorcycle_disp.npz");
        let a = read_npz_2d(&path, Some("arr_0")).unwrap();
        assert_eq!((a.rows, a.cols), (500, 741));
        let finite: Vec<f64> = a.data.iter().copied().filter(|v| v.is_finite()).collect();
        assert!(finite.len() > 300_000 && finite.iter().all(|&d| (7.0..60.0).contains(&d)), "{}", finite.len());
        assert_eq!(read_npz_2d(&path, None).unwrap(), a);
        let err = read_npz_2d(&path, Some("disparity")).unwrap_err().to_string();
        assert!(err.contains("no member disparity.npy (members: arr_0.npy)"), "{err}");
    }
    use super::*;

    #[test]
    fn header_values_are_parsed() {
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (240, 320), }";
        assert_eq!(dict_value(h, "descr"), Some("'<f4'"));
        assert_eq!(dict_value(h, "fortran_order"), Some("False"));
        assert_eq!(dict_value(h, "shape"), Some("(240, 320)"));
    }

    #[test]
    fn round_trip_and_alignment() {
        let dir = uwdepth_testkit::ScratchDir::new("npy");
        let path = dir.join("a.npy");
        write_npy_f32(&path, 2, 3, &[0.0, 1.5, -2.0, 3.25, 4.0, 5.0]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!((bytes.len() - 24) % HEADER_ALIGN, 0);
        let arr = read_npy_2d(&path).unwrap();
        assert_eq!((arr.rows, arr.cols), (2, 3));
        assert_eq!(arr.data, vec![0.0, 1.5, -2.0, 3.25, 4.0, 5.0]);
    }

    #[test]
    fn truncated_and_wrong_dtype_are_errors() {
        let dir = uwdepth_testkit::ScratchDir::new("npy-bad");
        let path = dir.join("a.npy");
        write_npy_f32(&path, 2, 2, &[1.0; 4]).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.truncate(bytes.len() - 3);
        std::fs::write(&path, &bytes).unwrap();
        assert!(read_npy_2d(&path).unwrap_err().to_string().contains("needs 16"));
        let at = bytes.windows(3).position(|w| w == b"<f4").unwrap();
        bytes[at + 1] = b'i';
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(read_npy_2d(&path), Err(CoreError::Unsupported { what: "dtype", .. })));
    }
}
