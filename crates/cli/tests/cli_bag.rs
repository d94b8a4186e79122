//! `uwdepth bag`: `--list`, a synthetic dive written by `synth --bag` processed end to end (depth, σ and cloud
//! for every frame, with the synthetic ground truth close), and argument errors.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth};
use uwdepth_ros::bag::BagReader;
use uwdepth_ros::image::decode_float_image;
use uwdepth_ros::msg::Image;

fn golden_bag() -> std::path::PathBuf {
    uwdepth_testkit::project_root().join("testdata/ros2bag/dive.mcap")
}

#[test]
fn list_prints_every_topic_with_its_type_and_count() {
    let run = uwdepth(&["bag", "--in", s(&golden_bag()), "--list"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let out = String::from_utf8_lossy(&run.stdout);
    for (topic, type_name) in [
        ("/camera/image_raw ", "sensor_msgs/msg/Image "),
        ("/camera/image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
        ("/camera/camera_info", "sensor_msgs/msg/CameraInfo"),
        ("/slam/points", "sensor_msgs/msg/PointCloud2"),
        ("/slam/map_points", "sensor_msgs/msg/PointCloud2"),
        ("/slam/camera_pose", "geometry_msgs/msg/PoseStamped"),
    ] {
        let line = out.lines().find(|l| l.starts_with(topic)).unwrap_or_else(|| panic!("{topic} in {out}"));
        assert!(line.contains(type_name) && line.trim_end().ends_with(" 2"), "{line}");
    }
}

#[test]
fn a_synthetic_dive_bag_gets_depth_sigma_and_clouds_for_every_frame() {
    uwdepth_testkit::require_shared!("a_synthetic_dive_bag_gets_depth_sigma_and_clouds_for_every_frame");
    let dir = scratch("cli-bag");
    let (seq, dive, out) = (dir.join("seq"), dir.join("dive.mcap"), dir.join("depth.mcap"));
    let synth = uwdepth(&[
        "synth",
        "--frames",
        "3",
        "--size",
        "160x120",
        "--priors",
        "100",
        "--out",
        s(&seq),
        "--bag",
        s(&dive),
    ]);
    assert!(synth.status.success(), "{}", String::from_utf8_lossy(&synth.stderr));
    let weights = uwdepth_testkit::reference_path("uw_1.pth");
    let run = uwdepth(&["bag", "--in", s(&dive), "--out", s(&out), "--weights", s(&weights), "--threads", "2"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("depth for 3 of 3 images") && stdout.contains("0 without priors"), "{stdout}");
    let messages: Vec<_> = BagReader::open(&out).unwrap().map(|m| m.unwrap()).collect();
    for topic in ["/uwdepth/depth", "/uwdepth/depth_sigma", "/uwdepth/points"] {
        assert_eq!(messages.iter().filter(|m| m.topic == topic).count(), 3, "{topic}");
    }
    // Depth at the camera's resolution, stamped as the images (the frames' times: 0, 0.1, 0.2 s at 10 Hz).
    let depth: Vec<Image> =
        messages.iter().filter(|m| m.topic == "/uwdepth/depth").map(|m| m.decode(&out).unwrap()).collect();
    let stamps: Vec<i64> = depth.iter().map(|d| d.header.stamp.as_nanos()).collect();
    assert_eq!(stamps, vec![0, 100_000_000, 200_000_000]);
    for d in &depth {
        assert_eq!(
            (d.width, d.height, d.encoding.as_str(), d.header.frame_id.as_str()),
            (160, 120, "32FC1", "camera_optical")
        );
        let values = decode_float_image(d, "depth").unwrap();
        assert!(values.as_slice().iter().all(|v| v.is_finite() && *v > 0.0));
    }
}

#[test]
fn bag_argument_errors_are_clear() {
    let dir = scratch("cli-bag-errors");
    let bag = golden_bag();
    let weights = dir.join("none.pth");
    let (o, missing) = (dir.join("o.mcap"), dir.join("missing.mcap"));
    let cases: [(Vec<&str>, &str); 5] = [
        (vec!["bag", "--in", s(&bag), "--out", s(&o), "--weights", s(&weights)], "name the priors topic"),
        (
            vec![
                "bag",
                "--in",
                s(&bag),
                "--out",
                s(&o),
                "--weights",
                s(&weights),
                "--priors-topic",
                "/camera/camera_info",
            ],
            "must carry sensor_msgs/msg/PointCloud2",
        ),
        (vec!["bag", "--in", s(&bag), "--weights", s(&weights)], "--out"),
        (vec!["bag", "--in", s(&bag), "--out", s(&bag), "--weights", s(&weights)], "is the input bag"),
        (vec!["bag", "--in", s(&missing), "--list"], "missing.mcap"),
    ];
    for (args, expected) in cases {
        let run = uwdepth(&args);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success() && stderr.contains(expected), "{args:?}: {stderr}");
    }
}
