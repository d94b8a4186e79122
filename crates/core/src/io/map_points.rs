//! 3-D map points of a SLAM map (world frame, metres), from CSV or PLY, and written as CSV.
//!
//! * CSV: `x,y,z` or `x,y,z,uncertainty` per line; a header line naming the columns is optional (columns are
//!   then found by name: `x`, `y`, `z`, and `uncertainty` or `sigma`); `#` lines are comments.
//! * PLY: a `vertex` element with `x`, `y`, `z` (float or double) and optionally `sigma` or `uncertainty`, in
//!   `ascii` or `binary_little_endian` format (as ORB-SLAM3 map exports, Open3D and CloudCompare write them);
//!   other scalar properties are skipped.
//!
//! Every value must be finite; an uncertainty must be ≥ 0. Errors name the file and the line or vertex.

use std::path::Path;

use crate::error::{CoreError, Result};
use crate::geometry::Vec3;
use crate::io::{extension, read_nonempty};

/// A map point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapPoint {
    /// Position in the world frame (metres).
    pub position_m: Vec3,
    /// One-sigma position uncertainty (metres), if the file gives one.
    pub uncertainty_m: Option<f64>,
}

/// Reads map points from a `.ply` or a CSV file (any other extension).
pub fn read_map_points(path: &Path) -> Result<Vec<MapPoint>> {
    let bytes = read_nonempty(path)?;
    if extension(path) == "ply" { read_ply(path, &bytes) } else { read_csv(path, &bytes) }
}

/// Writes map points as CSV (`x,y,z` or, when every point has one, `x,y,z,uncertainty`), atomically.
pub fn write_map_points_csv(path: &Path, points: &[MapPoint]) -> Result<()> {
    let with_sigma = !points.is_empty() && points.iter().all(|p| p.uncertainty_m.is_some());
    let mut text = String::from(if with_sigma { "x,y,z,uncertainty\n" } else { "x,y,z\n" });
    for p in points {
        let v = p.position_m;
        text.push_str(&format!("{},{},{}", v.x, v.y, v.z));
        if let (true, Some(s)) = (with_sigma, p.uncertainty_m) {
            text.push_str(&format!(",{s}"));
        }
        text.push('\n');
    }
    crate::io::atomic::write_bytes_atomic(path, text.as_bytes())
}

fn check_point(position_m: Vec3, uncertainty_m: Option<f64>) -> std::result::Result<MapPoint, String> {
    if ![position_m.x, position_m.y, position_m.z].iter().all(|v| v.is_finite()) {
        return Err(format!("position ({}, {}, {}) is not finite", position_m.x, position_m.y, position_m.z));
    }
    if let Some(s) = uncertainty_m.filter(|s| !(s.is_finite() && *s >= 0.0)) {
        return Err(format!("uncertainty {s} is not a finite value ≥ 0"));
    }
    Ok(MapPoint { position_m, uncertainty_m })
}

fn read_csv(path: &Path, bytes: &[u8]) -> Result<Vec<MapPoint>> {
    let csv_err = |line: usize, reason: String| CoreError::Csv { path: path.to_path_buf(), line, reason };
    let text = std::str::from_utf8(bytes).map_err(|e| csv_err(0, format!("not UTF-8 text: {e}")))?;
    // Column positions of x, y, z and the optional uncertainty.
    let mut columns: Option<([usize; 3], Option<usize>, usize)> = None;
    let mut points = Vec::new();
    for (line_no, line) in crate::io::text::numbered_lines(text) {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if columns.is_none() {
            if fields.iter().any(|f| f.parse::<f64>().is_err()) {
                let find =
                    |names: &[&str]| fields.iter().position(|f| names.contains(&f.to_ascii_lowercase().as_str()));
                let (Some(x), Some(y), Some(z)) = (find(&["x"]), find(&["y"]), find(&["z"])) else {
                    return Err(csv_err(line_no, format!("header {line:?} does not name columns x, y and z")));
                };
                columns = Some(([x, y, z], find(&["uncertainty", "sigma"]), fields.len()));
                continue;
            }
            if !(3..=4).contains(&fields.len()) {
                return Err(csv_err(line_no, format!("{} fields, expected x,y,z or x,y,z,uncertainty", fields.len())));
            }
            columns = Some(([0, 1, 2], (fields.len() == 4).then_some(3), fields.len()));
        }
        let Some((xyz, sigma, count)) = columns else { continue };
        if fields.len() != count {
            return Err(csv_err(line_no, format!("{} fields, expected {count}", fields.len())));
        }
        let number = |i: usize| {
            fields[i].parse::<f64>().map_err(|_| csv_err(line_no, format!("{:?} is not a number", fields[i])))
        };
        let position = Vec3::new(number(xyz[0])?, number(xyz[1])?, number(xyz[2])?);
        let uncertainty = sigma.map(number).transpose()?;
        points.push(check_point(position, uncertainty).map_err(|r| csv_err(line_no, r))?);
    }
    Ok(points)
}

/// A scalar PLY property: its name and size in bytes.
struct Property {
    name: String,
    kind: String,
}

fn scalar_size(kind: &str) -> Option<usize> {
    Some(match kind {
        "char" | "uchar" | "int8" | "uint8" => 1,
        "short" | "ushort" | "int16" | "uint16" => 2,
        "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
        "double" | "float64" => 8,
        _ => return None,
    })
}

fn read_ply(path: &Path, bytes: &[u8]) -> Result<Vec<MapPoint>> {
    let bad = |reason: String| CoreError::decode(path, "PLY", reason);
    const END: &[u8] = b"end_header";
    let end = bytes.windows(END.len()).position(|w| w == END).ok_or_else(|| bad("no end_header".into()))?;
    let body_start = bytes[end..].iter().position(|&b| b == b'\n').map(|i| end + i + 1).unwrap_or(bytes.len());
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| bad("the header is not text".into()))?;
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(bad("the file does not start with `ply`".into()));
    }
    let (mut format, mut count, mut props) = (None, None, Vec::new());
    let mut in_vertex = false;
    let mut before_vertex_elements = 0usize;
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", f, _] => format = Some(f.to_string()),
            ["element", name, n] => {
                in_vertex = *name == "vertex";
                if in_vertex {
                    count = Some(n.parse::<usize>().map_err(|_| bad(format!("vertex count {n:?}")))?);
                } else if count.is_none() && *n != "0" {
                    before_vertex_elements += 1;
                }
            }
            ["property", "list", ..] if in_vertex => return Err(bad("list properties in vertex".into())),
            ["property", kind, name] if in_vertex => {
                scalar_size(kind).ok_or_else(|| bad(format!("property type {kind:?}")))?;
                props.push(Property { name: name.to_string(), kind: kind.to_string() });
            }
            _ => {}
        }
    }
    if before_vertex_elements > 0 {
        return Err(bad("elements before `vertex` are not supported".into()));
    }
    let count = count.ok_or_else(|| bad("no vertex element".into()))?;
    let find = |names: &[&str]| props.iter().position(|p| names.contains(&p.name.as_str()));
    let (Some(ix), Some(iy), Some(iz)) = (find(&["x"]), find(&["y"]), find(&["z"])) else {
        return Err(bad("the vertex element has no x, y and z".into()));
    };
    let i_sigma = find(&["sigma", "uncertainty"]);
    let body = &bytes[body_start..];
    let values_of = |values: &[f64], k: usize| -> Result<MapPoint> {
        let position = Vec3::new(values[ix], values[iy], values[iz]);
        check_point(position, i_sigma.map(|i| values[i])).map_err(|r| bad(format!("vertex {k}: {r}")))
    };
    match format.as_deref() {
        Some("binary_little_endian") => {
            let record: usize = props.iter().filter_map(|p| scalar_size(&p.kind)).sum();
            // The declared count must fit the file before anything is allocated for it.
            if count.checked_mul(record).is_none_or(|n| n > body.len()) {
                return Err(bad(format!("{count} vertices of {record} bytes do not fit in {} bytes", body.len())));
            }
            let mut points = Vec::with_capacity(count);
            let mut values = vec![0.0; props.len()];
            for (k, rec) in body.chunks_exact(record).take(count).enumerate() {
                let mut at = 0;
                for (v, p) in values.iter_mut().zip(&props) {
                    let n = scalar_size(&p.kind).unwrap_or(0);
                    *v = le_value(&p.kind, &rec[at..at + n]);
                    at += n;
                }
                points.push(values_of(&values, k)?);
            }
            Ok(points)
        }
        Some("ascii") => {
            let text = std::str::from_utf8(body).map_err(|_| bad("the ascii body is not text".into()))?;
            let mut points = Vec::new();
            for (k, line) in text.lines().filter(|l| !l.trim().is_empty()).take(count).enumerate() {
                let values: Vec<f64> = line
                    .split_whitespace()
                    .map(|t| t.parse::<f64>().map_err(|_| bad(format!("vertex {k}: {t:?} is not a number"))))
                    .collect::<Result<_>>()?;
                if values.len() != props.len() {
                    return Err(bad(format!("vertex {k}: {} values, {} properties", values.len(), props.len())));
                }
                points.push(values_of(&values, k)?);
            }
            if points.len() != count {
                return Err(bad(format!("{} vertices, the header declares {count}", points.len())));
            }
            Ok(points)
        }
        other => Err(bad(format!("format {other:?}: expected ascii or binary_little_endian"))),
    }
}

/// A little-endian scalar of PLY type `kind` as f64.
fn le_value(kind: &str, b: &[u8]) -> f64 {
    let arr = |n: usize| -> [u8; 8] {
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(&b[..n]);
        a
    };
    let a = arr(b.len().min(8));
    match kind {
        "char" | "int8" => f64::from(b[0] as i8),
        "uchar" | "uint8" => f64::from(b[0]),
        "short" | "int16" => f64::from(i16::from_le_bytes([a[0], a[1]])),
        "ushort" | "uint16" => f64::from(u16::from_le_bytes([a[0], a[1]])),
        "int" | "int32" => f64::from(i32::from_le_bytes([a[0], a[1], a[2], a[3]])),
        "uint" | "uint32" => f64::from(u32::from_le_bytes([a[0], a[1], a[2], a[3]])),
        "float" | "float32" => f64::from(f32::from_le_bytes([a[0], a[1], a[2], a[3]])),
        _ => f64::from_le_bytes(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ply::{CloudPoint, write_ply};

    fn scratch() -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("uwdepth-map-points-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn csv_with_and_without_header_and_our_ply_are_read() {
        let dir = scratch();
        let a = dir.join("a.csv");
        std::fs::write(&a, "# ORB-SLAM3 map\n1.5,-2,3\n4,5,6.25\n").unwrap();
        let pts = read_map_points(&a).unwrap();
        assert_eq!(pts.len(), 2);
        assert_eq!((pts[1].position_m, pts[1].uncertainty_m), (Vec3::new(4.0, 5.0, 6.25), None));
        let b = dir.join("b.csv");
        std::fs::write(&b, "id,z,y,x,sigma\r\n7,3,2,1,0.05\r\n").unwrap();
        let pts = read_map_points(&b).unwrap();
        assert_eq!((pts[0].position_m, pts[0].uncertainty_m), (Vec3::new(1.0, 2.0, 3.0), Some(0.05)));
        write_map_points_csv(&b, &pts).unwrap();
        assert_eq!(read_map_points(&b).unwrap(), pts);
        let ply = dir.join("c.ply");
        let cloud = [CloudPoint { xyz_m: [1.0, 2.0, -3.5], rgb: [1, 2, 3], sigma_m: 0.25 }];
        write_ply(&ply, &cloud, true, "map").unwrap();
        let pts = read_map_points(&ply).unwrap();
        assert_eq!((pts[0].position_m, pts[0].uncertainty_m), (Vec3::new(1.0, 2.0, -3.5), Some(0.25)));
        let ascii = dir.join("d.ply");
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\nproperty double y\n\
                    property double z\nproperty uchar red\nend_header\n1 2 3 200\n4 5 6 0\n";
        std::fs::write(&ascii, text).unwrap();
        assert_eq!(read_map_points(&ascii).unwrap()[1].position_m, Vec3::new(4.0, 5.0, 6.0));
    }

    #[test]
    fn bad_files_name_the_line_or_vertex() {
        let dir = scratch();
        let cases: [(&str, &[u8], &str); 7] = [
            ("nan.csv", b"1,2,3\n1,nan,3\n", "line 2: position"),
            ("neg.csv", b"x,y,z,uncertainty\n1,2,3,-1\n", "line 2: uncertainty -1"),
            ("short.csv", b"1,2,3\n1,2\n", "line 2: 2 fields"),
            ("hdr.csv", b"a,b,c\n1,2,3\n", "does not name columns x, y and z"),
            ("big.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0", "do not fit"),
            ("fmt.ply", b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n", "expected ascii or binary_little_endian"),
            ("few.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n", "1 vertices, the header declares 3"),
        ];
        for (name, bytes, want) in cases {
            let path = dir.join(name);
            std::fs::write(&path, bytes).unwrap();
            let err = read_map_points(&path).unwrap_err().to_string();
            assert!(err.contains(name) && err.contains(want), "{name}: {err}");
        }
    }
}
