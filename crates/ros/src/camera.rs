//! `sensor_msgs/CameraInfo` to and from uwdepth's [`CameraIntrinsics`] and [`PlumbBob`] distortion.

use uwdepth_core::camera::{CameraIntrinsics, PlumbBob};

use crate::error::Result;
use crate::msg::{CameraInfo, Header};

/// The intrinsics and distortion (`None` when zero) of a camera info message; binning and a region of interest
/// are refused (uwdepth takes full-resolution images). `source` names the message in errors.
pub fn intrinsics_from_camera_info(info: &CameraInfo, source: &str) -> Result<(CameraIntrinsics, Option<PlumbBob>)> {
    let binned = info.binning_x > 1 || info.binning_y > 1;
    let roi = info.roi.width != 0 || info.roi.height != 0;
    if binned || roi {
        return Err(crate::RosError::message(
            source,
            format!(
                "binning {}x{} or a region of interest {}x{}: only full-resolution camera info is supported",
                info.binning_x, info.binning_y, info.roi.width, info.roi.height
            ),
        ));
    }
    Ok(CameraIntrinsics::from_ros(
        info.width as usize,
        info.height as usize,
        &info.k,
        &info.distortion_model,
        &info.d,
        source,
    )?)
}

/// A camera info message for intrinsics `k` with distortion `d` (plumb_bob; zeros if `None`): `r` the identity,
/// `p` = `[k | 0]` (a monocular camera).
pub fn camera_info(header: &Header, k: &CameraIntrinsics, d: Option<&PlumbBob>) -> CameraInfo {
    let d = d.map_or([0.0; 5], |d| [d.k1, d.k2, d.p1, d.p2, d.k3]);
    CameraInfo {
        header: header.clone(),
        height: k.height as u32,
        width: k.width as u32,
        distortion_model: "plumb_bob".into(),
        d: d.to_vec(),
        k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_info_round_trips() {
        let k = CameraIntrinsics { width: 968, height: 608, fx: 691.2, fy: 690.0, cx: 483.5, cy: 303.5 };
        let d = PlumbBob::from_coefficients(&[-0.1, 0.01, 0.001, -0.002, 0.0]).unwrap();
        let msg = camera_info(&Header::default(), &k, Some(&d));
        assert_eq!(intrinsics_from_camera_info(&msg, "m").unwrap(), (k, Some(d)));
        let plain = camera_info(&Header::default(), &k, None);
        assert_eq!(intrinsics_from_camera_info(&plain, "m").unwrap(), (k, None));
    }

    #[test]
    fn unusable_camera_info_is_an_error_naming_the_message() {
        let k = CameraIntrinsics { width: 64, height: 48, fx: 50.0, fy: 50.0, cx: 31.5, cy: 23.5 };
        let good = camera_info(&Header::default(), &k, None);
        let mut zero_f = good.clone();
        zero_f.k[0] = 0.0;
        let mut binned = good.clone();
        binned.binning_x = 2;
        let mut fisheye = good.clone();
        fisheye.distortion_model = "equidistant".into();
        fisheye.d = vec![0.1, 0.0, 0.0, 0.0];
        for (msg, expected) in [(zero_f, "fx 0"), (binned, "binning"), (fisheye, "only plumb_bob")] {
            let err = intrinsics_from_camera_info(&msg, "bag: /info #0").unwrap_err().to_string();
            assert!(err.contains("bag: /info #0") && err.contains(expected), "{err}");
        }
    }
}
