//! The live node over real DDS sockets, inside a network namespace this test creates (`unshare --net`, as root,
//! with only the loopback interface up and multicast routed to it), so no discovery packet leaves it. A second
//! participant in the same process publishes the golden bag's camera, camera info and priors, and subscribes
//! to the depth: what comes back is the depth `uwdepth bag` makes of the same frames, and a burst of images
//! faster than the network is dropped, not queued.
#![cfg(feature = "dds")]
#![allow(clippy::unwrap_used)]

use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ros2_client::{Context, MessageTypeName, Name, NodeName, NodeOptions as RosNodeOptions};
use uwdepth_pipeline::ros_frame::FrameResult;
use uwdepth_pipeline::{DepthEstimator, EstimatorOptions, default_device};
use uwdepth_ros::bag::BagReader;
use uwdepth_ros::image::decode_float_image;
use uwdepth_ros::msg::{CameraInfo, Image, PointCloud2};
use uwdepth_ros2::{NodeOptions, run_node, sensor_data_qos};

/// Set inside the namespace, where the inner test runs.
const INSIDE: &str = "UWDEPTH_INSIDE_NETNS";

fn skip(why: &str) {
    use std::io::Write;
    assert!(std::env::var("CI").as_deref() != Ok("true"), "the live node test cannot run in CI: {why}");
    let _ =
        writeln!(std::io::stderr(), "SKIPPED live::the_node_answers_images_with_depth_in_a_network_namespace: {why}");
}

#[test]
fn the_node_answers_images_with_depth_in_a_network_namespace() {
    uwdepth_testkit::require_shared!("the_node_answers_images_with_depth_in_a_network_namespace");
    // SAFETY of the rule "no DDS socket outside a namespace": the sockets are opened only by the inner test, which
    // runs in the child below, inside `unshare --net`.
    let is_root = Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    if !is_root {
        return skip("creating a network namespace needs root");
    }
    let exe = std::env::current_exe().unwrap();
    let script = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec \"$0\" \
                  --exact inner_live_node_round_trip --include-ignored --nocapture --test-threads 1";
    let Ok(out) = Command::new("unshare").args(["--net", "sh", "-c", script]).arg(&exe).env(INSIDE, "1").output()
    else {
        return skip("unshare is not installed");
    };
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success() && stdout.contains("1 passed"), "inner test failed:\n{stdout}\n{stderr}");
}

fn publisher<M: serde::Serialize>(
    node: &mut ros2_client::Node,
    topic: &str,
    type_name: &str,
) -> ros2_client::Publisher<M> {
    let (ns, base) = topic.rsplit_once('/').unwrap();
    let t = node
        .create_topic(
            &Name::new(if ns.is_empty() { "/" } else { ns }, base).unwrap(),
            MessageTypeName::new("sensor_msgs", type_name),
            &sensor_data_qos(),
        )
        .unwrap();
    node.create_publisher(&t, None).unwrap()
}

#[test]
#[ignore = "runs only inside the network namespace the test above creates"]
fn inner_live_node_round_trip() {
    assert_eq!(
        std::env::var(INSIDE).as_deref(),
        Ok("1"),
        "run through the_node_answers_images_with_depth_in_a_network_namespace"
    );
    let bag = uwdepth_testkit::project_root().join("testdata/ros2bag/dive.mcap");
    let messages: Vec<_> = BagReader::open(&bag).unwrap().map(|m| m.unwrap()).collect();
    let of = |topic: &str| messages.iter().filter(|m| m.topic == topic).collect::<Vec<_>>();
    let images: Vec<Image> = of("/camera/image_raw").iter().map(|m| m.decode(&bag).unwrap()).collect();
    let infos: Vec<CameraInfo> = of("/camera/camera_info").iter().map(|m| m.decode(&bag).unwrap()).collect();
    let clouds: Vec<PointCloud2> = of("/slam/points").iter().map(|m| m.decode(&bag).unwrap()).collect();

    let weights = uwdepth_testkit::reference_path("uw_1.pth");
    let (estimator, _) = DepthEstimator::load(&weights, &default_device(), EstimatorOptions::default()).unwrap();
    let stop = AtomicBool::new(false);
    let options =
        NodeOptions { max_frames: Some(4), wait_for_priors: Duration::from_millis(500), ..Default::default() };

    let context = Context::new().unwrap();
    let mut node = context.new_node(NodeName::new("/", "camera_and_slam").unwrap(), RosNodeOptions::new()).unwrap();
    let image_pub = publisher::<Image>(&mut node, "/camera/image_raw", "Image");
    let info_pub = publisher::<CameraInfo>(&mut node, "/camera/camera_info", "CameraInfo");
    let cloud_pub = publisher::<PointCloud2>(&mut node, "/slam/points", "PointCloud2");
    let depth_topic = node
        .create_topic(
            &Name::new("/uwdepth", "depth").unwrap(),
            MessageTypeName::new("sensor_msgs", "Image"),
            &sensor_data_qos(),
        )
        .unwrap();
    let depth_sub = node.create_subscription::<Image>(&depth_topic, None).unwrap();

    let mut written = Vec::new();
    let report = std::thread::scope(|scope| {
        let node_thread = scope.spawn(|| {
            run_node(&estimator, &options, &stop, |_, result| {
                if let FrameResult::Depth(m) = result {
                    written.push(m.depth.clone());
                }
            })
        });
        let mut received = Vec::new();
        let start = Instant::now();
        let mut round = 0usize;
        while received.len() < 2 && start.elapsed() < Duration::from_secs(90) {
            // Camera info and priors first, then the image, as a camera driver and a SLAM node would.
            let i = round % images.len();
            let _ = info_pub.publish(infos[i].clone());
            let _ = cloud_pub.publish(clouds[i].clone());
            // A burst: the network takes a few hundred ms per frame, so all but the newest are dropped.
            for _ in 0..if round == 2 { 6 } else { 1 } {
                let _ = image_pub.publish(images[i].clone());
            }
            round += 1;
            std::thread::sleep(Duration::from_millis(300));
            while let Ok(Some((depth, _))) = depth_sub.take() {
                received.push(depth);
            }
        }
        // Let the node finish its frames, then stop it.
        let deadline = Instant::now() + Duration::from_secs(30);
        while !node_thread.is_finished() && Instant::now() < deadline {
            let _ = image_pub.publish(images[0].clone());
            std::thread::sleep(Duration::from_millis(300));
            while let Ok(Some((depth, _))) = depth_sub.take() {
                received.push(depth);
            }
        }
        stop.store(true, Ordering::Relaxed);
        let report = node_thread.join().unwrap().unwrap();
        (report, received)
    });
    let (report, received) = report;
    assert!(received.len() >= 2, "{} depth messages came back; report {report:?}", received.len());
    // Every depth message that came back is one the node made, with the image's header and depth.
    for depth in &received {
        assert!(images.iter().any(|i| i.header == depth.header), "{:?}", depth.header);
        // The same image is published again in later rounds (its frame number, and so its prior subset, differ).
        assert!(written.iter().any(|w| w.header == depth.header && w.data == depth.data), "not a made depth");
        let values = decode_float_image(depth, "live depth").unwrap();
        assert_eq!((values.width(), values.height()), (242, 152));
        assert!(values.as_slice().iter().all(|v| v.is_finite() && *v > 0.0));
    }
    assert_eq!(report.counts.without_priors, 0, "{report:?}");
    assert!(report.dropped >= 1, "the burst was queued instead of dropped: {report:?}");
    assert!(report.counts.written + report.dropped <= report.received, "{report:?}");
}
