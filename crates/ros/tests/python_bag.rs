//! The bag that Python's `mcap` + `mcap-ros2-support` wrote (`tools/golden_ros2_bag.py write`) decodes exactly:
//! stamps, images (raw bgr8 and PNG), camera info, clouds in the optical and the map frame, and poses.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use uwdepth_core::io::rgb::read_rgb;
use uwdepth_ros::bag::BagReader;
use uwdepth_ros::camera::intrinsics_from_camera_info;
use uwdepth_ros::image::{decode_compressed, decode_image};
use uwdepth_ros::msg::{CameraInfo, CompressedImage, Image, PointCloud2, PoseStamped};
use uwdepth_ros::points::read_xyz;

fn golden() -> PathBuf {
    uwdepth_testkit::project_root().join("testdata/ros2bag")
}

/// Points as float32 (what the clouds hold; serde_json's parsing is not correctly rounded in the last digit of
/// an f64, but is far inside an f32's).
fn points(value: &serde_json::Value) -> Vec<[f32; 3]> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let p = p.as_array().unwrap();
            [0, 1, 2].map(|i| p[i].as_f64().unwrap() as f32)
        })
        .collect()
}

#[test]
fn every_message_of_the_python_bag_decodes_to_what_python_wrote() {
    let bag = golden().join("dive.mcap");
    let expected: serde_json::Value =
        serde_json::from_slice(&std::fs::read(golden().join("dive.json")).unwrap()).unwrap();
    let frames = expected["frames"].as_array().unwrap();
    let stamp_of = |i: usize| frames[i]["stamp_ns"].as_i64().unwrap();
    let frame_of = |stamp: i64| (0..frames.len()).find(|&i| stamp_of(i) == stamp).expect("a frame's stamp");
    let mut seen = std::collections::BTreeMap::<String, usize>::new();
    for message in BagReader::open(&bag).unwrap() {
        let message = message.unwrap();
        let name = message.name(&bag);
        *seen.entry(message.topic.clone()).or_default() += 1;
        match message.topic.as_str() {
            "/camera/image_raw" => {
                let image: Image = message.decode(&bag).unwrap();
                assert_eq!((image.encoding.as_str(), image.header.frame_id.as_str()), ("bgr8", "camera_optical"));
                let i = frame_of(image.header.stamp.as_nanos());
                let stem = frames[i]["stem"].as_str().unwrap();
                let png = read_rgb(&golden().join(format!("frames/{stem}.png"))).unwrap();
                assert_eq!(decode_image(&image, &name).unwrap(), png, "{name}");
            }
            "/camera/image_raw/compressed" => {
                let image: CompressedImage = message.decode(&bag).unwrap();
                let i = frame_of(image.header.stamp.as_nanos());
                let stem = frames[i]["stem"].as_str().unwrap();
                let png = read_rgb(&golden().join(format!("frames/{stem}.png"))).unwrap();
                assert_eq!(decode_compressed(&image, &name).unwrap(), png);
            }
            "/camera/camera_info" => {
                let info: CameraInfo = message.decode(&bag).unwrap();
                let (k, d) = intrinsics_from_camera_info(&info, &name).unwrap();
                let f = |key: &str| expected[key].as_f64().unwrap();
                assert_eq!((k.width, k.height), (242, 152));
                assert_eq!((k.fx, k.fy, k.cx, k.cy), (f("fx"), f("fy"), f("cx"), f("cy")));
                assert_eq!(d, None);
            }
            "/slam/points" | "/slam/map_points" => {
                let cloud: PointCloud2 = message.decode(&bag).unwrap();
                let i = frame_of(cloud.header.stamp.as_nanos());
                let key = if message.topic == "/slam/points" { "points" } else { "map_points" };
                let (xyz, invalid) = read_xyz(&cloud, &name).unwrap();
                assert_eq!(invalid, 0);
                let xyz: Vec<[f32; 3]> = xyz.iter().map(|p| p.map(|v| v as f32)).collect();
                let want = points(&frames[i][key]);
                assert_eq!(xyz.len(), want.len(), "{name}");
                let differ = xyz.iter().zip(&want).filter(|(a, b)| a != b).count();
                assert_eq!(differ, 0, "{name}: {differ} points differ");
                assert_eq!(cloud.header.frame_id, if key == "points" { "camera_optical" } else { "map" });
            }
            "/slam/camera_pose" => {
                let pose: PoseStamped = message.decode(&bag).unwrap();
                assert_eq!(pose.header.frame_id, "map");
                assert_eq!((pose.pose.position.x, pose.pose.position.y, pose.pose.position.z), (1.0, -2.0, 0.5));
                let half_yaw = 30f64.to_radians() / 2.0;
                assert_eq!((pose.pose.orientation.z, pose.pose.orientation.w), (half_yaw.sin(), half_yaw.cos()));
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!(seen.len(), 6);
    assert!(seen.values().all(|&n| n == 2), "{seen:?}");
}
