//! The ROS `camera_info` YAML of the `camera_calibration` package (as `camera_calibration_parsers` writes it):
//!
//! ```yaml
//! image_width: 968
//! image_height: 608
//! camera_name: front
//! camera_matrix:
//!   rows: 3
//!   cols: 3
//!   data: [691.2, 0, 483.5, 0, 691.2, 303.5, 0, 0, 1]
//! distortion_model: plumb_bob
//! distortion_coefficients:
//!   rows: 1
//!   cols: 5
//!   data: [0, 0, 0, 0, 0]
//! ```
//!
//! Only this flat layout is read (`#` comments, lists over several lines); other keys are ignored.

use std::collections::HashMap;

use super::{CameraIntrinsics, PlumbBob};

/// The file's values: top-level scalars by key, and the `data` list of each top-level mapping.
struct Parsed {
    scalars: HashMap<String, String>,
    lists: HashMap<String, Vec<f64>>,
}

/// The intrinsics and distortion (`None` when zero or absent) in a `camera_info` YAML text, or what is wrong
/// with it (with the line).
pub(super) fn parse(text: &str) -> Result<(CameraIntrinsics, Option<PlumbBob>), String> {
    let parsed = read(text)?;
    let side = |key: &str| -> Result<usize, String> {
        let v = parsed.scalars.get(key).ok_or_else(|| format!("no {key}"))?;
        v.parse().map_err(|_| format!("{key}: `{v}` is not a whole number of pixels"))
    };
    let (width, height) = (side("image_width")?, side("image_height")?);
    let k = parsed.lists.get("camera_matrix").ok_or("no camera_matrix data")?;
    let model = parsed.scalars.get("distortion_model").map(String::as_str).unwrap_or("");
    let coefficients = parsed.lists.get("distortion_coefficients").cloned().unwrap_or_default();
    from_ros(width, height, k, model, &coefficients)
}

/// The intrinsics and distortion of ROS's calibration fields (the YAML's or a `sensor_msgs/CameraInfo`'s):
/// `k` the 3x3 camera matrix row-major, `model` and `coefficients` the distortion. `None` when the coefficients
/// are all zero; models other than `plumb_bob` (or a `rational_polynomial` that is one) are refused.
pub(super) fn from_ros(
    width: usize,
    height: usize,
    k: &[f64],
    model: &str,
    coefficients: &[f64],
) -> Result<(CameraIntrinsics, Option<PlumbBob>), String> {
    let &[fx, skew, cx, zero_a, fy, cy, zero_b, zero_c, one] = k else {
        return Err(format!("camera_matrix has {} values, expected 9 (3x3, row-major)", k.len()));
    };
    if skew != 0.0 || zero_a != 0.0 || zero_b != 0.0 || zero_c != 0.0 || one != 1.0 {
        return Err(format!("camera_matrix {k:?} is not [fx, 0, cx, 0, fy, cy, 0, 0, 1]"));
    }
    let k = CameraIntrinsics { width, height, fx, fy, cx, cy };
    if coefficients.iter().all(|&c| c == 0.0) {
        return Ok((k, None));
    }
    if !matches!(model, "plumb_bob" | "rational_polynomial")
        || (model == "rational_polynomial" && coefficients.get(5..).unwrap_or(&[]).iter().any(|&c| c != 0.0))
    {
        return Err(format!(
            "distortion model {model:?} with coefficients {coefficients:?}: only plumb_bob (k1, k2, p1, p2, k3) is \
             supported; rectify the images first (ROS image_proc, OpenCV undistort)"
        ));
    }
    Ok((k, Some(PlumbBob::from_coefficients(&coefficients[..coefficients.len().min(5)])?)))
}

fn read(text: &str) -> Result<Parsed, String> {
    let mut parsed = Parsed { scalars: HashMap::new(), lists: HashMap::new() };
    let mut section: Option<String> = None;
    // A `data: [` list still open: its section, the text so far and its first line.
    let mut open: Option<(String, String, usize)> = None;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.split('#').next().unwrap_or("").trim_end();
        if let Some((key, mut acc, start)) = open.take() {
            if line.contains(':') {
                return Err(format!("line {start}: the `{key}` data list is not closed with `]`"));
            }
            acc.push(' ');
            acc.push_str(line.trim());
            if acc.contains(']') {
                parsed.lists.insert(key, numbers(&acc, start)?);
            } else {
                open = Some((key, acc, start));
            }
            continue;
        }
        if line.trim().is_empty() || line.trim() == "---" || line.trim() == "%YAML 1.0" {
            continue;
        }
        let indented = line.starts_with(' ') || line.starts_with('\t');
        let Some((key, value)) = line.trim().split_once(':') else {
            return Err(format!("line {line_no}: expected `key: value`, found `{}`", line.trim()));
        };
        let (key, value) = (key.trim().to_string(), value.trim().to_string());
        if !indented {
            if value.is_empty() {
                section = Some(key);
            } else {
                section = None;
                parsed.scalars.insert(key, value.trim_matches('"').to_string());
            }
        } else if key == "data" {
            let Some(s) = section.clone() else {
                return Err(format!("line {line_no}: `data` outside a matrix"));
            };
            if !value.starts_with('[') {
                return Err(format!("line {line_no}: expected `data: [v, v, ...]`"));
            }
            if value.contains(']') {
                parsed.lists.insert(s, numbers(&value, line_no)?);
            } else {
                open = Some((s, value, line_no));
            }
        }
    }
    if let Some((key, _, start)) = open {
        return Err(format!("line {start}: the `{key}` data list is not closed with `]`"));
    }
    Ok(parsed)
}

/// The numbers of `[a, b, ...]`; every one must be finite.
fn numbers(list: &str, line_no: usize) -> Result<Vec<f64>, String> {
    let inner = list.trim().trim_start_matches('[');
    let inner = inner.split(']').next().unwrap_or("");
    inner
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(format!("line {line_no}: `{t}` is not a finite number")),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "image_width: 968\nimage_height: 608\ncamera_name: front  # left camera\ncamera_matrix:\n  \
                        rows: 3\n  cols: 3\n  data: [691.2, 0, 483.5,\n         0, 691.2, 303.5,\n         0, 0, 1]\n\
                        distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  \
                        data: [0, 0, 0, 0, 0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  \
                        data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n";

    #[test]
    fn a_camera_calibration_file_is_read() {
        let (k, d) = parse(GOOD).unwrap();
        assert_eq!(k, CameraIntrinsics { width: 968, height: 608, fx: 691.2, fy: 691.2, cx: 483.5, cy: 303.5 });
        assert_eq!(d, None);
        let (_, d) = parse(&GOOD.replace("data: [0, 0, 0, 0, 0]", "data: [-0.2, 0.05, 0.001, 0, 0.01]")).unwrap();
        assert_eq!(d, Some(PlumbBob { k1: -0.2, k2: 0.05, p1: 0.001, p2: 0.0, k3: 0.01 }));
    }

    #[test]
    fn unusable_files_say_what_is_wrong() {
        let cases = [
            (GOOD.replace("image_width: 968\n", ""), "no image_width"),
            (GOOD.replace("plumb_bob", "equidistant").replace("[0, 0, 0, 0, 0]", "[0.1, 0, 0, 0]"), "only plumb_bob"),
            (GOOD.replace("0, 0, 1]", "0, 0]"), "camera_matrix has 8 values"),
            (GOOD.replace("0, 0, 1]", "0, 0, 1"), "line 7: the `camera_matrix` data list is not closed"),
            (GOOD.replace("691.2, 0, 483.5", "691.2, 3, 483.5"), "is not [fx, 0, cx"),
            (GOOD.replace("0, 691.2, 303.5", "0, nan, 303.5"), "`nan` is not a finite number"),
            (GOOD.replace("image_height: 608", "image_height: six hundred"), "image_height: `six hundred`"),
            ("just text\n".to_string(), "line 1: expected `key: value`"),
        ];
        for (text, want) in cases {
            let err = parse(&text).unwrap_err();
            assert!(err.contains(want), "{want}: {err}");
        }
    }
}
