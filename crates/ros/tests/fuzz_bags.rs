//! Fuzzing what uwdepth reads from ROS 2 bags: mutated bags (ours and the Python-written golden) and random bytes
//! through the MCAP reader, and mutated CDR messages through the decoders and conversions, give `Ok` or a typed
//! error, never a panic, a hang or an unbounded allocation (uwdepth_testkit::fuzz).
#![allow(clippy::unwrap_used)]

use std::path::Path;

use uwdepth_ros::bag::{BagReader, BagWriter};
use uwdepth_ros::camera::intrinsics_from_camera_info;
use uwdepth_ros::image::{decode_compressed, decode_image};
use uwdepth_ros::msg::{self, CameraInfo, CompressedImage, Header, Image, PointCloud2, PoseStamped, RosMessage};
use uwdepth_ros::points::{read_xyz, xyz_cloud};
use uwdepth_ros::{Result, RosError};
use uwdepth_testkit::fuzz::fuzz_file_parser;
use uwdepth_testkit::{ScratchDir, project_root};

/// Inputs per target (docs/reliability.md quotes these counts).
const BAG_INPUTS: usize = 3000;
const CDR_INPUTS: usize = 20_000;

/// Every message of a bag decoded and converted as `uwdepth bag` does.
fn read_everything(path: &Path) -> Result<usize> {
    let mut n = 0;
    for message in BagReader::open(path)? {
        let m = message?;
        let name = m.name(path);
        match m.type_name.as_str() {
            "sensor_msgs/msg/Image" => drop(decode_image(&m.decode::<Image>(path)?, &name)?),
            "sensor_msgs/msg/CompressedImage" => drop(decode_compressed(&m.decode::<CompressedImage>(path)?, &name)?),
            "sensor_msgs/msg/CameraInfo" => drop(intrinsics_from_camera_info(&m.decode::<CameraInfo>(path)?, &name)?),
            "sensor_msgs/msg/PointCloud2" => drop(read_xyz(&m.decode::<PointCloud2>(path)?, &name)?),
            "geometry_msgs/msg/PoseStamped" => drop(m.decode::<PoseStamped>(path)?),
            other => return Err(RosError::message(name, format!("unexpected type {other}"))),
        }
        n += 1;
    }
    Ok(n)
}

fn small_messages() -> (Image, CameraInfo, PointCloud2) {
    let header = Header { frame_id: "cam".into(), ..Default::default() };
    let image = Image {
        header: header.clone(),
        height: 6,
        width: 8,
        encoding: "rgb8".into(),
        step: 24,
        data: (0..144).map(|i| (i * 7) as u8).collect(),
        ..Default::default()
    };
    let k = uwdepth_core::camera::CameraIntrinsics { width: 8, height: 6, fx: 6.0, fy: 6.0, cx: 3.5, cy: 2.5 };
    let info = uwdepth_ros::camera::camera_info(&header, &k, None);
    let cloud = xyz_cloud(&header, &[[0.1, 0.2, 1.0], [-0.3, 0.1, 2.0]]);
    (image, info, cloud)
}

#[test]
fn bags() {
    let dir = ScratchDir::new("fuzz-bag-seeds");
    let ours = dir.join("small.mcap");
    let (image, info, cloud) = small_messages();
    let mut writer = BagWriter::create(&ours).unwrap();
    for t in 0..3 {
        writer.write("/image", t, &image).unwrap();
        writer.write("/info", t, &info).unwrap();
        writer.write("/points", t, &cloud).unwrap();
    }
    writer.finish().unwrap();
    assert_eq!(read_everything(&ours).unwrap(), 9);
    let seeds =
        vec![std::fs::read(&ours).unwrap(), std::fs::read(project_root().join("testdata/ros2bag/dive.mcap")).unwrap()];
    let report = fuzz_file_parser("bag", &seeds, "mcap", BAG_INPUTS, 3, read_everything);
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
}

/// `bytes` decoded as `M` and converted, as a file parser for the fuzzer.
fn decode_file<M: RosMessage>(path: &Path, convert: impl Fn(&M) -> Result<()>) -> Result<()> {
    let bytes = std::fs::read(path).map_err(|e| RosError::bag(path, e))?;
    convert(&msg::decode::<M>(&bytes)?)
}

/// A parser of one file.
type FileParser = dyn Fn(&Path) -> Result<()>;

#[test]
fn cdr_messages() {
    let (image, info, cloud) = small_messages();
    let runs: [(&str, Vec<u8>, Box<FileParser>); 3] = [
        (
            "cdr-image",
            msg::encode(&image).unwrap(),
            Box::new(|p| decode_file::<Image>(p, |m| decode_image(m, "m").map(drop))),
        ),
        (
            "cdr-camera-info",
            msg::encode(&info).unwrap(),
            Box::new(|p| decode_file::<CameraInfo>(p, |m| intrinsics_from_camera_info(m, "m").map(drop))),
        ),
        (
            "cdr-cloud",
            msg::encode(&cloud).unwrap(),
            Box::new(|p| decode_file::<PointCloud2>(p, |m| read_xyz(m, "m").map(drop))),
        ),
    ];
    for (i, (name, seed, parse)) in runs.into_iter().enumerate() {
        let report = fuzz_file_parser(name, &[seed], "cdr", CDR_INPUTS / 3, 10 + i as u64, parse);
        assert!(report.accepted > 0 && report.refused > 0, "{name}: {report:?}");
    }
}
