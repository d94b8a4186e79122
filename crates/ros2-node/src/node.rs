//! The node (feature `dds`).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use ros2_client::qos::{Durability, History};
use ros2_client::{Context, MessageTypeName, Name, NodeName, QosProfile};
use serde::Serialize;
use serde::de::DeserializeOwned;
use uwdepth_pipeline::DepthEstimator;
use uwdepth_pipeline::bag::OutputTopics;
use uwdepth_pipeline::ros_frame::{DepthMessages, FrameCounts, FrameMatcher, FrameOptions, FrameResult};
use uwdepth_ros::image::{decode_compressed, decode_image};
use uwdepth_ros::msg::{CameraInfo, CompressedImage, Header, Image, PointCloud2, PoseStamped, RosMessage};

/// An error of the live node.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// DDS or ROS 2 set-up failed (a topic name, the participant, a reader or writer).
    #[error("ROS 2: {0}")]
    Ros2(String),
    /// Running the network failed.
    #[error(transparent)]
    Pipeline(#[from] uwdepth_pipeline::PipelineError),
}

/// The node's result type.
pub type Result<T, E = NodeError> = std::result::Result<T, E>;

/// History depth of the sensor-data QoS.
const SENSOR_DATA_DEPTH: usize = 5;
/// How often the receiving thread looks for new messages.
const POLL_INTERVAL: Duration = Duration::from_millis(2);

/// The node's topics and behaviour.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeOptions {
    /// Node name.
    pub node_name: String,
    /// Node namespace.
    pub namespace: String,
    /// DDS domain (ROS_DOMAIN_ID; 0 to 232).
    pub domain_id: u16,
    /// Image topic.
    pub image: String,
    /// Whether the image topic carries `CompressedImage` (jpeg, png).
    pub compressed: bool,
    /// `CameraInfo` topic (`None`: [`FrameOptions::intrinsics`] must be given for clouds and priors).
    pub camera_info: Option<String>,
    /// `PointCloud2` prior topic (`None`: no priors).
    pub priors: Option<String>,
    /// `PoseStamped` topic (the camera in the priors' frame), for priors not in the optical frame.
    pub pose: Option<String>,
    /// Output topics.
    pub outputs: OutputTopics,
    /// Matching and outputs.
    pub frame: FrameOptions,
    /// How long an image waits for its priors to arrive.
    pub wait_for_priors: Duration,
    /// Stop after this many processed frames (`None`: until stopped).
    pub max_frames: Option<usize>,
}

impl Default for NodeOptions {
    /// Node `/uwdepth` in domain 0, topics `/camera/image_raw`, `/camera/camera_info`, `/slam/points`, no pose, a 100 ms
    /// wait for priors.
    fn default() -> Self {
        Self {
            node_name: "uwdepth".into(),
            namespace: "/".into(),
            domain_id: 0,
            image: "/camera/image_raw".into(),
            compressed: false,
            camera_info: Some("/camera/camera_info".into()),
            priors: Some("/slam/points".into()),
            pose: None,
            outputs: OutputTopics::default(),
            frame: FrameOptions::default(),
            wait_for_priors: Duration::from_millis(100),
            max_frames: None,
        }
    }
}

/// Progress of a running node.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct NodeReport {
    /// Images received.
    pub received: usize,
    /// Images replaced by a newer one before the network took them.
    pub dropped: usize,
    /// What the matcher made of the images taken (written, skipped, without priors, ...).
    pub counts: FrameCounts,
}

/// `/a/b/topic` as a ROS name (namespace `/a/b`, base `topic`).
fn ros_name(topic: &str) -> Result<Name> {
    let (namespace, base) = match topic.rsplit_once('/') {
        Some(("", base)) => ("/", base),
        Some((namespace, base)) => (namespace, base),
        None => ("/", topic),
    };
    Name::new(namespace, base).map_err(|e| NodeError::Ros2(format!("topic {topic:?}: {e:?}")))
}

/// `pkg/msg/Type` as ros2-client's type name.
fn type_name<M: RosMessage>() -> MessageTypeName {
    let mut parts = M::TYPE_NAME.split('/');
    let package = parts.next().unwrap_or_default();
    let name = parts.next_back().unwrap_or_default();
    MessageTypeName::new(package, name)
}

/// The sensor-data QoS profile (ROS's `rmw_qos_profile_sensor_data`).
pub fn sensor_data_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: SENSOR_DATA_DEPTH })
}

/// A received message that is not an image.
enum Side {
    CameraInfo(Box<CameraInfo>),
    Priors(PointCloud2),
    Pose(PoseStamped),
}

/// The newest image, waiting for the network.
enum Frame {
    Raw(Image),
    Compressed(CompressedImage),
}

impl Frame {
    fn header(&self) -> &Header {
        match self {
            Self::Raw(m) => &m.header,
            Self::Compressed(m) => &m.header,
        }
    }
}

/// The slot the receiver fills and the network empties; `dropped` counts overwritten images.
struct Latest {
    frame: Mutex<Option<Frame>>,
    ready: Condvar,
    received: AtomicUsize,
    dropped: AtomicUsize,
}

impl Latest {
    fn new() -> Self {
        Self {
            frame: Mutex::new(None),
            ready: Condvar::new(),
            received: AtomicUsize::new(0),
            dropped: AtomicUsize::new(0),
        }
    }

    fn put(&self, frame: Frame) {
        self.received.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut slot) = self.frame.lock() {
            if slot.replace(frame).is_some() {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
            self.ready.notify_one();
        }
    }

    fn take(&self, timeout: Duration) -> Option<Frame> {
        let slot = self.frame.lock().ok()?;
        let (mut slot, _) = self.ready.wait_timeout_while(slot, timeout, |s| s.is_none()).ok()?;
        slot.take()
    }
}

/// A subscription taking messages of one type.
struct Reader<M: 'static> {
    subscription: ros2_client::Subscription<M>,
}

impl<M: DeserializeOwned + 'static> Reader<M> {
    fn drain(&self, mut each: impl FnMut(M)) {
        // A message that does not deserialize is dropped by the reader; keep taking the rest.
        while let Ok(Some((message, _info))) = self.subscription.take() {
            each(message);
        }
    }
}

fn ros2_err(what: &str, e: impl std::fmt::Debug) -> NodeError {
    NodeError::Ros2(format!("{what}: {e:?}"))
}

fn subscribe<M: RosMessage + DeserializeOwned + 'static>(
    node: &mut ros2_client::Node,
    topic: &str,
) -> Result<Reader<M>> {
    let t =
        node.create_topic(&ros_name(topic)?, type_name::<M>(), &sensor_data_qos()).map_err(|e| ros2_err(topic, e))?;
    let subscription = node.create_subscription::<M>(&t, None).map_err(|e| ros2_err(topic, e))?;
    Ok(Reader { subscription })
}

fn advertise<M: RosMessage + Serialize>(
    node: &mut ros2_client::Node,
    topic: &str,
) -> Result<ros2_client::Publisher<M>> {
    let t =
        node.create_topic(&ros_name(topic)?, type_name::<M>(), &sensor_data_qos()).map_err(|e| ros2_err(topic, e))?;
    node.create_publisher::<M>(&t, None).map_err(|e| ros2_err(topic, e))
}

/// Runs the node until `stop` is set (or [`NodeOptions::max_frames`] frames are processed); `progress` sees the
/// report after every frame.
pub fn run_node(
    estimator: &DepthEstimator,
    options: &NodeOptions,
    stop: &AtomicBool,
    mut progress: impl FnMut(&NodeReport, &FrameResult),
) -> Result<NodeReport> {
    let context = Context::with_options(ros2_client::ContextOptions::new().domain_id(options.domain_id))
        .map_err(|e| ros2_err("DDS participant", e))?;
    let mut node = context
        .new_node(
            NodeName::new(&options.namespace, &options.node_name).map_err(|e| ros2_err("node name", e))?,
            ros2_client::NodeOptions::new(),
        )
        .map_err(|e| ros2_err("node", e))?;
    let raw = (!options.compressed).then(|| subscribe::<Image>(&mut node, &options.image)).transpose()?;
    let compressed = options.compressed.then(|| subscribe::<CompressedImage>(&mut node, &options.image)).transpose()?;
    let infos = options.camera_info.as_deref().map(|t| subscribe::<CameraInfo>(&mut node, t)).transpose()?;
    let priors = options.priors.as_deref().map(|t| subscribe::<PointCloud2>(&mut node, t)).transpose()?;
    let poses = options.pose.as_deref().map(|t| subscribe::<PoseStamped>(&mut node, t)).transpose()?;
    let depth_out = advertise::<Image>(&mut node, &options.outputs.depth)?;
    let sigma_out = advertise::<Image>(&mut node, &options.outputs.sigma)?;
    let cloud_out = advertise::<PointCloud2>(&mut node, &options.outputs.cloud)?;

    let latest = Latest::new();
    let (side_tx, side_rx) = channel::<Side>();
    let done = AtomicBool::new(false);
    let mut matcher = FrameMatcher::new(options.frame.clone());
    let mut report = NodeReport::default();
    std::thread::scope(|scope| -> Result<()> {
        scope.spawn(|| {
            let send = |side: Side| {
                let _ = side_tx.send(side);
            };
            while !done.load(Ordering::Relaxed) && !stop.load(Ordering::Relaxed) {
                if let Some(r) = &raw {
                    r.drain(|m| latest.put(Frame::Raw(m)));
                }
                if let Some(r) = &compressed {
                    r.drain(|m| latest.put(Frame::Compressed(m)));
                }
                if let Some(r) = &infos {
                    r.drain(|m| send(Side::CameraInfo(Box::new(m))));
                }
                if let Some(r) = &priors {
                    r.drain(|m| send(Side::Priors(m)));
                }
                if let Some(r) = &poses {
                    r.drain(|m| send(Side::Pose(m)));
                }
                std::thread::sleep(POLL_INTERVAL);
            }
        });
        let result = process(estimator, options, stop, &latest, &side_rx, &mut matcher, &mut report, |r, f| {
            progress(r, &f);
            publish(&depth_out, &sigma_out, &cloud_out, f);
        });
        done.store(true, Ordering::Relaxed);
        result
    })?;
    report.counts = matcher.counts.clone();
    Ok(report)
}

fn publish(
    depth: &ros2_client::Publisher<Image>,
    sigma: &ros2_client::Publisher<Image>,
    cloud: &ros2_client::Publisher<PointCloud2>,
    frame: FrameResult,
) {
    // Best effort, as the QoS: a publication that fails (no buffer) is a dropped sample, not an error.
    if let FrameResult::Depth(messages) = frame {
        let DepthMessages { depth: d, sigma: s, cloud: c, .. } = *messages;
        let _ = depth.publish(d);
        if let Some(s) = s {
            let _ = sigma.publish(s);
        }
        if let Some(c) = c {
            let _ = cloud.publish(c);
        }
    }
}

fn drain_side(rx: &Receiver<Side>, matcher: &mut FrameMatcher) {
    while let Ok(side) = rx.try_recv() {
        match side {
            // Unusable messages are counted by the matcher.
            Side::CameraInfo(info) => {
                let _ = matcher.take_camera_info(&info, "camera info");
            }
            Side::Priors(cloud) => {
                let _ = matcher.take_priors(&cloud, "priors");
            }
            Side::Pose(pose) => matcher.take_pose(&pose),
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn process(
    estimator: &DepthEstimator,
    options: &NodeOptions,
    stop: &AtomicBool,
    latest: &Latest,
    side_rx: &Receiver<Side>,
    matcher: &mut FrameMatcher,
    report: &mut NodeReport,
    mut each: impl FnMut(&NodeReport, FrameResult),
) -> Result<()> {
    let mut number = 0;
    while !stop.load(Ordering::Relaxed) && options.max_frames.is_none_or(|max| matcher.counts.written < max) {
        drain_side(side_rx, matcher);
        let Some(frame) = latest.take(Duration::from_millis(100)) else { continue };
        let stamp = frame.header().stamp.as_nanos();
        // The SLAM node publishes an image's points after the image: wait a little for them.
        let start = Instant::now();
        while options.priors.is_some() && !matcher.has_priors_near(stamp) && start.elapsed() < options.wait_for_priors {
            std::thread::sleep(POLL_INTERVAL);
            drain_side(side_rx, matcher);
        }
        let name = format!("{} at {stamp} ns", options.image);
        let decoded = match &frame {
            Frame::Raw(m) => decode_image(m, &name),
            Frame::Compressed(m) => decode_compressed(m, &name),
        };
        let result = match decoded {
            Ok(image) => matcher.estimate(estimator, image, frame.header(), number, &name)?,
            Err(e) => {
                matcher.count_bad_image();
                FrameResult::Skipped(e.to_string())
            }
        };
        number += 1;
        report.received = latest.received.load(Ordering::Relaxed);
        report.dropped = latest.dropped.load(Ordering::Relaxed);
        report.counts = matcher.counts.clone();
        each(report, result);
    }
    report.received = latest.received.load(Ordering::Relaxed);
    report.dropped = latest.dropped.load(Ordering::Relaxed);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_split_into_namespace_and_name() {
        for topic in ["/camera/image_raw", "/a/b/c", "/points", "points"] {
            assert!(ros_name(topic).is_ok(), "{topic}");
        }
        assert!(format!("{:?}", type_name::<Image>()).contains("Image"));
    }

    #[test]
    fn the_newest_image_replaces_an_untaken_one_and_counts_it_dropped() {
        let latest = Latest::new();
        for sec in 0..3 {
            let mut image = Image::default();
            image.header.stamp.sec = sec;
            latest.put(Frame::Raw(image));
        }
        let taken = latest.take(Duration::from_millis(1)).unwrap();
        assert_eq!(taken.header().stamp.sec, 2);
        assert!(latest.take(Duration::from_millis(1)).is_none());
        assert_eq!((latest.received.load(Ordering::Relaxed), latest.dropped.load(Ordering::Relaxed)), (3, 2));
    }
}
