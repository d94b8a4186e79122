//! `process_bag` on the bag Python wrote (`testdata/ros2bag/dive.mcap`): its output is what Python's
//! `mcap-ros2-support` read from uwdepth's output when the golden was made (`dive-depth_read_by_python.json`,
//! where Python also found the depth equal to `uwdepth infer`'s on the same frames); priors in the map frame
//! through the pose, compressed images, and bad bags.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use uwdepth_core::DepthMap;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_pipeline::bag::{BagOptions, BagReport, InputTopics, process_bag};
use uwdepth_pipeline::ros_frame::FrameOptions;
use uwdepth_pipeline::{DepthEstimator, EstimatorOptions, Priors, default_device};
use uwdepth_ros::bag::{BagMessage, BagReader, BagWriter};
use uwdepth_ros::image::decode_float_image;
use uwdepth_ros::msg::{self, CameraInfo, CompressedImage, Image, PointCloud2, PoseStamped, RosMessage};
use uwdepth_ros::points::read_xyz;
use uwdepth_sparse::map_projection::ZBufferOptions;
use uwdepth_testkit::{ScratchDir, require_shared};

fn golden(name: &str) -> PathBuf {
    uwdepth_testkit::project_root().join("testdata/ros2bag").join(name)
}

fn estimator() -> &'static DepthEstimator {
    static ESTIMATOR: OnceLock<DepthEstimator> = OnceLock::new();
    ESTIMATOR.get_or_init(|| {
        let weights = uwdepth_testkit::reference_path("uw_1.pth");
        DepthEstimator::load(&weights, &default_device(), EstimatorOptions::default()).unwrap().0
    })
}

fn options(priors: &str) -> BagOptions {
    BagOptions { inputs: InputTopics { priors: Some(priors.into()), ..Default::default() }, ..Default::default() }
}

fn run(input: &Path, output: &Path, options: &BagOptions) -> BagReport {
    process_bag(estimator(), input, output, options, |_| {}).unwrap().1
}

fn messages(bag: &Path) -> Vec<BagMessage> {
    BagReader::open(bag).unwrap().map(|m| m.unwrap()).collect()
}

fn depth_images(bag: &Path, topic: &str) -> Vec<DepthMap> {
    messages(bag)
        .iter()
        .filter(|m| m.topic == topic)
        .map(|m| decode_float_image(&m.decode::<Image>(bag).unwrap(), "out").unwrap())
        .collect()
}

fn max_diff(a: &[DepthMap], b: &[DepthMap]) -> f32 {
    assert_eq!(a.len(), b.len());
    let per_frame = a.iter().zip(b).map(|(a, b)| uwdepth_testkit::max_abs_diff(a.as_slice(), b.as_slice()));
    uwdepth_testkit::max_or_nan(per_frame.map(f64::from)) as f32
}

/// Relative difference, failing on NaN.
fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1.0)
}

#[test]
fn the_output_bag_is_what_python_read_from_it() {
    require_shared!("the_output_bag_is_what_python_read_from_it");
    let dir = ScratchDir::new("bag-golden");
    let out = dir.join("dive-depth.mcap");
    let report = run(&golden("dive.mcap"), &out, &options("/slam/points"));
    assert_eq!(
        (report.images, report.counts.written, report.counts.without_priors, report.counts.bad_messages),
        (2, 2, 0, 0)
    );
    let python: serde_json::Value =
        serde_json::from_slice(&std::fs::read(golden("dive-depth_read_by_python.json")).unwrap()).unwrap();
    let read_by_python = python["messages"].as_array().unwrap();
    let ours = messages(&out);
    assert_eq!(ours.len(), read_by_python.len());
    for (m, p) in ours.iter().zip(read_by_python) {
        let name = m.name(&out);
        assert_eq!(m.topic, p["topic"].as_str().unwrap(), "{name}");
        assert_eq!(m.type_name, p["type"].as_str().unwrap(), "{name}");
        assert_eq!(m.log_time_ns, p["log_time_ns"].as_u64().unwrap(), "{name}");
        if m.type_name == Image::TYPE_NAME {
            let image: Image = m.decode(&out).unwrap();
            assert_eq!(image.header.stamp.as_nanos(), p["stamp_ns"].as_i64().unwrap());
            assert_eq!(image.header.frame_id, p["frame_id"].as_str().unwrap());
            assert_eq!(image.encoding, p["encoding"].as_str().unwrap());
            assert_eq!((image.width, image.height, image.step), (242, 152, 968));
            let values = decode_float_image(&image, &name).unwrap();
            let nan = values.as_slice().iter().filter(|v| v.is_nan()).count();
            let sum: f64 = values.as_slice().iter().filter(|v| v.is_finite()).map(|&v| f64::from(v)).sum();
            assert_eq!(nan as u64, p["nan"].as_u64().unwrap(), "{name}");
            // The forward is within 1e-5 m of the reference: sums of 36784 values within 1e-5 relative.
            assert!(close(sum, p["sum"].as_f64().unwrap(), 1e-5), "{name}: sum {sum} against {}", p["sum"]);
        } else {
            let cloud: PointCloud2 = m.decode(&out).unwrap();
            let names: Vec<&str> = cloud.fields.iter().map(|f| f.name.as_str()).collect();
            let python_names: Vec<&str> = p["fields"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
            assert_eq!(names, python_names);
            assert_eq!(u64::from(cloud.width * cloud.height), p["points"].as_u64().unwrap(), "{name}");
            let (xyz, invalid) = read_xyz(&cloud, &name).unwrap();
            assert_eq!(invalid, 0);
            // Each coordinate is depth-proportional, so within 1e-5 relative when the depth is; x and y cancel
            // in their sums (0.75 m of y from thousands of points on both sides), so the bound is relative to the
            // sum of |coordinate|, not to the sum.
            for (axis, key) in ["sum_x", "sum_y", "sum_z"].iter().enumerate() {
                let sum: f64 = xyz.iter().map(|p| p[axis]).sum();
                let magnitude: f64 = xyz.iter().map(|p| p[axis].abs()).sum();
                let want = p[key].as_f64().unwrap();
                assert!((sum - want).abs() <= 1e-5 * magnitude.max(1.0), "{name} {key}: {sum} against {want}");
            }
        }
    }
}

#[test]
fn bag_depth_equals_the_depth_of_the_same_frames_from_files() {
    require_shared!("bag_depth_equals_the_depth_of_the_same_frames_from_files");
    // What `uwdepth infer --images testdata/ros2bag/frames --full-res` computes: the PNG frames with their prior
    // CSVs (grid coordinates), frame i with the prior subset of index i.
    let dir = ScratchDir::new("bag-vs-files");
    let out = dir.join("out.mcap");
    run(&golden("dive.mcap"), &out, &options("/slam/points"));
    let from_bag = depth_images(&out, "/uwdepth/depth");
    let from_files: Vec<DepthMap> = ["0000", "0001"]
        .iter()
        .enumerate()
        .map(|(i, stem)| {
            let image = read_rgb(&golden(&format!("frames/{stem}.png"))).unwrap();
            let priors =
                Priors::Grid(read_sparse_priors(&golden(&format!("frames/{stem}_features.csv"))).unwrap().points);
            let estimate = estimator().estimate_batch(&[(&image, &priors)], i).unwrap().pop().unwrap();
            estimate.depth_at_camera_m().unwrap()
        })
        .collect();
    // The priors went through float32 x, y, z in the bag and back to pixels: 0.0 m apart when measured.
    let diff = max_diff(&from_bag, &from_files);
    assert!(diff <= 1e-5, "{diff}");
}

#[test]
fn map_frame_priors_through_the_pose_give_the_optical_frame_priors_depth() {
    require_shared!("map_frame_priors_through_the_pose_give_the_optical_frame_priors_depth");
    let dir = ScratchDir::new("bag-map");
    let (optical, map) = (dir.join("optical.mcap"), dir.join("map.mcap"));
    run(&golden("dive.mcap"), &optical, &options("/slam/points"));
    // Without the hidden-point test, the map points seen through the pose are the tracked points again (float32
    // positions moved by 2 m, so within 1e-6 m), and the depth agrees.
    let no_hiding = ZBufferOptions { splat_radius_px: 0, relative_tolerance: f64::INFINITY, ..Default::default() };
    let report = run(
        &golden("dive.mcap"),
        &map,
        &BagOptions {
            frame: FrameOptions { zbuffer: no_hiding, ..FrameOptions::default() },
            ..options("/slam/map_points")
        },
    );
    assert_eq!((report.counts.written, report.counts.without_pose), (2, 0));
    let diff = max_diff(&depth_images(&optical, "/uwdepth/depth"), &depth_images(&map, "/uwdepth/depth"));
    assert!(diff < 1e-4, "{diff}");
    // With it (the default for map points), near-duplicate points behind others are dropped: the depth moves.
    let hidden = dir.join("hidden.mcap");
    run(&golden("dive.mcap"), &hidden, &options("/slam/map_points"));
    let diff = max_diff(&depth_images(&optical, "/uwdepth/depth"), &depth_images(&hidden, "/uwdepth/depth"));
    assert!(diff > 1e-3, "{diff}");
}

#[test]
fn compressed_png_images_give_the_raw_images_depth() {
    require_shared!("compressed_png_images_give_the_raw_images_depth");
    let dir = ScratchDir::new("bag-compressed");
    let (raw, compressed) = (dir.join("raw.mcap"), dir.join("compressed.mcap"));
    run(&golden("dive.mcap"), &raw, &options("/slam/points"));
    let asked = BagOptions {
        inputs: InputTopics {
            image: Some("/camera/image_raw/compressed".into()),
            priors: Some("/slam/points".into()),
            ..Default::default()
        },
        ..Default::default()
    };
    run(&golden("dive.mcap"), &compressed, &asked);
    assert_eq!(max_diff(&depth_images(&raw, "/uwdepth/depth"), &depth_images(&compressed, "/uwdepth/depth")), 0.0);
}

/// `dive.mcap` re-written with `edit` applied to each message (`None` drops it).
fn rewrite(path: &Path, edit: impl Fn(&BagMessage) -> Option<Vec<u8>>) {
    let input = golden("dive.mcap");
    let mut writer = BagWriter::create(path).unwrap();
    for m in messages(&input) {
        let Some(data) = edit(&m) else { continue };
        macro_rules! put {
            ($t:ty) => {
                writer.write(&m.topic, m.log_time_ns, &msg::decode::<$t>(&data).unwrap()).unwrap()
            };
        }
        match m.type_name.as_str() {
            "sensor_msgs/msg/Image" => put!(Image),
            "sensor_msgs/msg/CompressedImage" => put!(CompressedImage),
            "sensor_msgs/msg/CameraInfo" => put!(CameraInfo),
            "sensor_msgs/msg/PointCloud2" => put!(PointCloud2),
            _ => put!(PoseStamped),
        }
    }
    writer.finish().unwrap();
}

#[test]
fn bad_bags_give_errors_or_counted_skips() {
    require_shared!("bad_bags_give_errors_or_counted_skips");
    let dir = ScratchDir::new("bag-bad");
    let out = dir.join("out.mcap");
    // No image topic: an error listing the topics.
    let no_images = dir.join("no-images.mcap");
    rewrite(&no_images, |m| (!m.type_name.contains("Image")).then(|| m.data.clone()));
    let err = process_bag(estimator(), &no_images, &out, &options("/slam/points"), |_| {}).unwrap_err().to_string();
    assert!(err.contains("no sensor_msgs/msg/Image") && err.contains("/slam/points"), "{err}");
    assert!(!out.exists());
    // No camera info: every frame skipped and counted (priors and clouds need the camera).
    let no_info = dir.join("no-info.mcap");
    rewrite(&no_info, |m| (m.type_name != CameraInfo::TYPE_NAME).then(|| m.data.clone()));
    let report = run(&no_info, &out, &options("/slam/points"));
    assert_eq!((report.images, report.counts.written, report.counts.without_camera_info), (2, 0, 2));
    // A prior cloud without z: the message is counted as unreadable and the frame runs without priors.
    let no_z = dir.join("no-z.mcap");
    rewrite(&no_z, |m| {
        if m.topic != "/slam/points" {
            return Some(m.data.clone());
        }
        let mut cloud: PointCloud2 = msg::decode(&m.data).unwrap();
        cloud.fields.retain(|f| f.name != "z");
        Some(msg::encode(&cloud).unwrap())
    });
    let report = run(&no_z, &out, &options("/slam/points"));
    assert_eq!((report.counts.written, report.counts.without_priors, report.counts.bad_messages), (2, 2, 2));
    // An image of an unknown encoding: skipped and counted.
    let mono16 = dir.join("mono16.mcap");
    rewrite(&mono16, |m| {
        if m.topic != "/camera/image_raw" {
            return Some(m.data.clone());
        }
        let mut image: Image = msg::decode(&m.data).unwrap();
        image.encoding = "16UC1".into();
        Some(msg::encode(&image).unwrap())
    });
    let report = run(&mono16, &out, &options("/slam/points"));
    assert_eq!((report.counts.written, report.counts.bad_images), (0, 2));
    // A bag cut short: the frames before the cut are written into a valid, complete output bag.
    let bytes = std::fs::read(golden("dive.mcap")).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4]).unwrap();
    let report = run(&cut, &out, &options("/slam/points"));
    assert!(report.input_error.as_deref().is_some_and(|e| e.contains("cut.mcap")), "{report:?}");
    assert!(report.counts.written <= 2);
    assert_eq!(messages(&out).len(), report.counts.written * 3, "depth, σ and cloud of every written frame");
}
