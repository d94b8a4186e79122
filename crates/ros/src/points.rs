//! `sensor_msgs/PointCloud2`: the x, y, z of a SLAM node's tracked points (priors), and uwdepth's coloured depth
//! clouds (x, y, z, rgb and optionally σ) as RViz, Foxglove and PCL read them.

use uwdepth_core::io::ply::CloudPoint;

use crate::error::{Result, RosError};
use crate::msg::{Header, PointCloud2, PointField};

/// The most points a prior cloud may hold (a SLAM map's tracked points are hundreds to thousands).
pub const MAX_CLOUD_POINTS: u64 = 10_000_000;

/// The points of a cloud that has `x`, `y` and `z` fields (float32 or float64, one element each), in the
/// cloud's frame, in metres. Points with a non-finite coordinate (invalid points of a non-dense cloud) are
/// dropped; the second value counts them.
pub fn read_xyz(cloud: &PointCloud2, source: &str) -> Result<(Vec<[f64; 3]>, usize)> {
    let bad = |reason: String| RosError::message(source, reason);
    let field = |name: &str| -> Result<(usize, u8)> {
        let f = cloud.fields.iter().find(|f| f.name == name).ok_or_else(|| {
            let names: Vec<&str> = cloud.fields.iter().map(|f| f.name.as_str()).collect();
            bad(format!("no `{name}` field (fields: {names:?}); priors need x, y and z"))
        })?;
        if f.count > 1 || !matches!(f.datatype, PointField::DATATYPE_FLOAT32 | PointField::DATATYPE_FLOAT64) {
            return Err(bad(format!(
                "field `{name}` has datatype {} x {}: expected one float32 (7) or float64 (8)",
                f.datatype, f.count
            )));
        }
        let size = if f.datatype == PointField::DATATYPE_FLOAT32 { 4 } else { 8 };
        if f.offset as usize + size > cloud.point_step as usize {
            return Err(bad(format!("field `{name}` at offset {} overruns point_step {}", f.offset, cloud.point_step)));
        }
        Ok((f.offset as usize, f.datatype))
    };
    let fields = [field("x")?, field("y")?, field("z")?];
    let (width, height) = (u64::from(cloud.width), u64::from(cloud.height));
    if width * height > MAX_CLOUD_POINTS {
        return Err(bad(format!("{width}x{height} points (at most {MAX_CLOUD_POINTS})")));
    }
    let (step, row_step) = (cloud.point_step as usize, cloud.row_step as usize);
    if (width as usize).saturating_mul(step) > row_step || cloud.data.len() < row_step.saturating_mul(height as usize) {
        return Err(bad(format!(
            "{width}x{height} points of {step} bytes, row_step {row_step}: {} data bytes do not hold them",
            cloud.data.len()
        )));
    }
    let read = |bytes: &[u8], (offset, datatype): (usize, u8)| -> f64 {
        if datatype == PointField::DATATYPE_FLOAT32 {
            let b = [bytes[offset], bytes[offset + 1], bytes[offset + 2], bytes[offset + 3]];
            f64::from(if cloud.is_bigendian { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) })
        } else {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[offset..offset + 8]);
            if cloud.is_bigendian { f64::from_be_bytes(b) } else { f64::from_le_bytes(b) }
        }
    };
    let mut points = Vec::with_capacity((width * height) as usize);
    let mut invalid = 0;
    for r in 0..height as usize {
        for c in 0..width as usize {
            let start = r * row_step + c * step;
            let point = &cloud.data[start..start + step];
            let p = fields.map(|f| read(point, f));
            if p.iter().all(|v| v.is_finite()) {
                points.push(p);
            } else {
                invalid += 1;
            }
        }
    }
    Ok((points, invalid))
}

/// A float32 field of one element.
fn float32_field(name: &str, offset: u32) -> PointField {
    PointField { name: name.into(), offset, datatype: PointField::DATATYPE_FLOAT32, count: 1 }
}

/// Bytes of a cloud point: x, y, z and the packed rgb as float32.
const XYZRGB_STEP: u32 = 16;

/// A dense unordered cloud of `points` with fields x, y, z (float32, metres), rgb (PCL's packed colour: a float32
/// whose bits are `0x00RRGGBB`) and, if `with_sigma`, `sigma` (float32, metres).
pub fn xyz_rgb_cloud(header: &Header, points: &[CloudPoint], with_sigma: bool) -> PointCloud2 {
    let mut fields =
        vec![float32_field("x", 0), float32_field("y", 4), float32_field("z", 8), float32_field("rgb", 12)];
    let mut step = XYZRGB_STEP;
    if with_sigma {
        fields.push(float32_field("sigma", step));
        step += 4;
    }
    let mut data = Vec::with_capacity(points.len() * step as usize);
    for p in points {
        for v in p.xyz_m {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let [r, g, b] = p.rgb;
        data.extend_from_slice(&[b, g, r, 0]);
        if with_sigma {
            data.extend_from_slice(&p.sigma_m.to_le_bytes());
        }
    }
    PointCloud2 {
        header: header.clone(),
        height: 1,
        width: points.len() as u32,
        fields,
        is_bigendian: false,
        point_step: step,
        row_step: step * points.len() as u32,
        data,
        is_dense: true,
    }
}

/// A cloud of x, y, z (float32) points: how a SLAM node publishes its tracked points (for tests and synthetic
/// bags).
pub fn xyz_cloud(header: &Header, points: &[[f32; 3]]) -> PointCloud2 {
    let data = points.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect();
    PointCloud2 {
        header: header.clone(),
        height: 1,
        width: points.len() as u32,
        fields: vec![float32_field("x", 0), float32_field("y", 4), float32_field("z", 8)],
        is_bigendian: false,
        point_step: 12,
        row_step: 12 * points.len() as u32,
        data,
        is_dense: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xyz_round_trips_and_invalid_points_are_counted() {
        let cloud = xyz_cloud(&Header::default(), &[[1.0, 2.0, 3.0], [f32::NAN, 0.0, 1.0], [-1.0, 0.5, 4.0]]);
        let (points, invalid) = read_xyz(&cloud, "m").unwrap();
        assert_eq!(points, vec![[1.0, 2.0, 3.0], [-1.0, 0.5, 4.0]]);
        assert_eq!(invalid, 1);
    }

    #[test]
    fn a_coloured_cloud_reads_back_its_coordinates() {
        let p = CloudPoint { xyz_m: [0.5, -0.25, 2.0], rgb: [10, 20, 30], sigma_m: 0.1 };
        let cloud = xyz_rgb_cloud(&Header::default(), &[p, p], true);
        assert_eq!((cloud.point_step, cloud.row_step, cloud.data.len()), (20, 40, 40));
        assert_eq!(&cloud.data[12..16], &[30, 20, 10, 0]);
        assert_eq!(read_xyz(&cloud, "m").unwrap().0, vec![[0.5, -0.25, 2.0]; 2]);
    }

    #[test]
    fn clouds_without_xyz_or_with_short_data_are_errors() {
        let mut no_z = xyz_cloud(&Header::default(), &[[1.0, 2.0, 3.0]]);
        no_z.fields.truncate(2);
        let mut short = xyz_cloud(&Header::default(), &[[1.0, 2.0, 3.0]]);
        short.data.pop();
        let mut int_x = xyz_cloud(&Header::default(), &[[1.0, 2.0, 3.0]]);
        int_x.fields[0].datatype = PointField::DATATYPE_INT32;
        for (cloud, expected) in [(no_z, "no `z` field"), (short, "11 data bytes"), (int_x, "datatype 5")] {
            let err = read_xyz(&cloud, "bag: /points #1").unwrap_err().to_string();
            assert!(err.contains("bag: /points #1") && err.contains(expected), "{err}");
        }
    }
}
