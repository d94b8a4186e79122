//! Point clouds as binary little-endian PLY (the format of Open3D, CloudCompare, MeshLab, PCL and RViz plugins):
//! per vertex `float x, y, z` (metres), `uchar red, green, blue` and, where given, `float sigma` (metres).

use std::io::Write;
use std::path::Path;

use crate::error::{CoreError, Result};
use crate::io::atomic::write_atomic;

/// One point of a cloud.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CloudPoint {
    /// Position in metres (camera optical frame: x right, y down, z forward; or the world frame).
    pub xyz_m: [f32; 3],
    /// Colour.
    pub rgb: [u8; 3],
    /// Uncertainty in metres (written only when the cloud has σ).
    pub sigma_m: f32,
}

/// Writes `points` as binary little-endian PLY, atomically; `with_sigma` adds the `sigma` property. A `comment`
/// line (e.g. the frame the points are in) goes into the header.
pub fn write_ply(path: &Path, points: &[CloudPoint], with_sigma: bool, comment: &str) -> Result<()> {
    if comment.contains('\n') || comment.contains('\r') {
        return Err(CoreError::Encode {
            path: path.to_path_buf(),
            format: "PLY",
            reason: "a comment of one line".into(),
        });
    }
    write_atomic(path, |w| {
        let io = |e| CoreError::io(path, "write", e);
        let mut header = String::from("ply\nformat binary_little_endian 1.0\n");
        if !comment.is_empty() {
            header.push_str(&format!("comment {comment}\n"));
        }
        header.push_str(&format!("element vertex {}\n", points.len()));
        header.push_str("property float x\nproperty float y\nproperty float z\n");
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
        if with_sigma {
            header.push_str("property float sigma\n");
        }
        header.push_str("end_header\n");
        w.write_all(header.as_bytes()).map_err(io)?;
        let mut record = Vec::with_capacity(19);
        for p in points {
            record.clear();
            for v in p.xyz_m {
                record.extend_from_slice(&v.to_le_bytes());
            }
            record.extend_from_slice(&p.rgb);
            if with_sigma {
                record.extend_from_slice(&p.sigma_m.to_le_bytes());
            }
            w.write_all(&record).map_err(io)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_records_have_the_declared_layout() {
        let dir = std::env::temp_dir().join(format!("uwdepth-ply-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.ply");
        let points = [
            CloudPoint { xyz_m: [1.0, -2.0, 3.5], rgb: [10, 20, 30], sigma_m: 0.25 },
            CloudPoint { xyz_m: [0.0, 0.5, 1.0], rgb: [255, 0, 7], sigma_m: 0.0 },
        ];
        write_ply(&path, &points, true, "frame camera").unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let header = "ply\nformat binary_little_endian 1.0\ncomment frame camera\nelement vertex 2\nproperty float x\n\
                      property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n\
                      property uchar blue\nproperty float sigma\nend_header\n";
        assert_eq!(&bytes[..header.len()], header.as_bytes());
        let body = &bytes[header.len()..];
        assert_eq!(body.len(), 2 * 19);
        assert_eq!(f32::from_le_bytes(body[4..8].try_into().unwrap()), -2.0);
        assert_eq!(&body[12..15], &[10, 20, 30]);
        assert_eq!(f32::from_le_bytes(body[15..19].try_into().unwrap()), 0.25);
        write_ply(&path, &points, false, "").unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(!String::from_utf8_lossy(&bytes).contains("sigma"));
        assert!(write_ply(&path, &points, false, "two\nlines").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
