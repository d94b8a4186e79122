//! A ROS 2 bag in, a bag of depth out: `uwdepth bag`'s engine.
//!
//! The input bag is read once, in file order. Camera images (`sensor_msgs/Image` or `CompressedImage`) wait
//! until the bag's log time has passed them by [`BagOptions::wait_ns`] (a SLAM node publishes its points after
//! the image they were tracked in) or [`MAX_PENDING_FRAMES`] newer images have arrived; then each is matched by
//! header stamp, within [`FrameOptions::max_stamp_diff_ns`], to a `CameraInfo`, a `PointCloud2` of priors and,
//! for priors outside the camera's optical frame, a `PoseStamped` of the camera in the priors' frame. Depth (and
//! σ) at the camera's resolution and the coloured point cloud are written with the image's header (stamp,
//! frame_id) at its log time.

use std::collections::VecDeque;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

use uwdepth_core::RgbImage;
use uwdepth_ros::bag::{BagMessage, BagReader, BagWriter, TopicInfo, list_topics};
use uwdepth_ros::image::{decode_compressed, decode_image};
use uwdepth_ros::msg::{CameraInfo, CompressedImage, Header, Image, PointCloud2, PoseStamped, RosMessage};

use crate::error::{PipelineError, Result};
use crate::estimator::DepthEstimator;
use crate::ros_frame::{DepthMessages, FrameCounts, FrameDetails, FrameMatcher, FrameOptions, FrameResult};

/// Images held back waiting for their priors, at most.
pub const MAX_PENDING_FRAMES: usize = 8;

/// Input topics; `None` picks the bag's only topic of the type (an error if it has several).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct InputTopics {
    /// `sensor_msgs/Image` or `sensor_msgs/CompressedImage`.
    pub image: Option<String>,
    /// `sensor_msgs/CameraInfo`.
    pub camera_info: Option<String>,
    /// `sensor_msgs/PointCloud2` of sparse priors (x, y, z).
    pub priors: Option<String>,
    /// `geometry_msgs/PoseStamped`: the camera's pose in the priors' frame, for priors not in its optical frame.
    pub pose: Option<String>,
}

/// Output topics.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OutputTopics {
    /// Depth, `sensor_msgs/Image` `32FC1` (metres).
    pub depth: String,
    /// σ, `32FC1` (metres).
    pub sigma: String,
    /// The coloured cloud, `sensor_msgs/PointCloud2` (x, y, z, rgb, sigma).
    pub cloud: String,
}

impl Default for OutputTopics {
    /// `/uwdepth/depth`, `/uwdepth/depth_sigma`, `/uwdepth/points`.
    fn default() -> Self {
        Self { depth: "/uwdepth/depth".into(), sigma: "/uwdepth/depth_sigma".into(), cloud: "/uwdepth/points".into() }
    }
}

/// How a bag is processed.
#[derive(Clone, Debug, PartialEq)]
pub struct BagOptions {
    /// Input topics.
    pub inputs: InputTopics,
    /// Output topics.
    pub outputs: OutputTopics,
    /// How long (bag log time, nanoseconds) an image waits for its priors.
    pub wait_ns: u64,
    /// Matching and outputs.
    pub frame: FrameOptions,
}

impl Default for BagOptions {
    /// Topics picked automatically, a 1 s wait, [`FrameOptions::default`].
    fn default() -> Self {
        Self {
            inputs: InputTopics::default(),
            outputs: OutputTopics::default(),
            wait_ns: 1_000_000_000,
            frame: FrameOptions::default(),
        }
    }
}

/// The input topics a bag was read with.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResolvedTopics {
    /// The image topic.
    pub image: String,
    /// Whether it carries `CompressedImage`.
    pub compressed: bool,
    /// The camera info topic, if any.
    pub camera_info: Option<String>,
    /// The prior cloud topic, if any.
    pub priors: Option<String>,
    /// The camera pose topic, if any.
    pub pose: Option<String>,
}

/// What a frame got.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameOutcome {
    /// Depth written, from this many priors.
    Written {
        /// Priors given to the network (before its subset of 200).
        priors: usize,
    },
    /// Skipped, and why.
    Skipped(String),
}

/// One processed image, for progress reports and recordings.
#[derive(Clone, Debug)]
pub struct FrameEvent {
    /// The image's header stamp (nanoseconds).
    pub stamp_ns: i64,
    /// The image message's name (topic and position in the bag); empty when it did not decode.
    pub name: String,
    /// What happened.
    pub outcome: FrameOutcome,
    /// What the depth was made from, with `FrameOptions::keep_details`.
    pub details: Option<Box<FrameDetails>>,
}

/// A processed bag.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BagReport {
    /// Images on the image topic.
    pub images: usize,
    /// What happened to them and to the other messages.
    pub counts: FrameCounts,
    /// Why the input ended early, when it was truncated or corrupt: the output holds the frames before.
    pub input_error: Option<String>,
}

/// The topics of a bag as `topic (type), ...`, for errors.
fn listing(topics: &[TopicInfo]) -> String {
    topics.iter().map(|t| format!("{} ({})", t.topic, t.type_name)).collect::<Vec<_>>().join(", ")
}

fn topic_error(bag: &Path, reason: String) -> PipelineError {
    PipelineError::Ros(uwdepth_ros::RosError::Topics { path: bag.into(), reason })
}

fn pick(topics: &[TopicInfo], types: &[&str], asked: Option<&str>, what: &str, bag: &Path) -> Result<Option<String>> {
    if let Some(asked) = asked {
        let Some(found) = topics.iter().find(|t| t.topic == asked) else {
            return Err(topic_error(bag, format!("no topic {asked} (topics: {})", listing(topics))));
        };
        if !types.contains(&found.type_name.as_str()) {
            return Err(topic_error(
                bag,
                format!("{asked} carries {}, the {what} topic must carry {}", found.type_name, types.join(" or ")),
            ));
        }
        return Ok(Some(asked.to_string()));
    }
    let candidates: Vec<&TopicInfo> = topics.iter().filter(|t| types.contains(&t.type_name.as_str())).collect();
    match candidates.as_slice() {
        [] => Ok(None),
        [one] => Ok(Some(one.topic.clone())),
        several => Err(topic_error(
            bag,
            format!(
                "{} topics carry {}: name the {what} topic ({})",
                several.len(),
                types.join(" or "),
                several.iter().map(|t| t.topic.as_str()).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

/// The input topics of `bag` for `asked` (an error naming the bag's topics when one is missing or ambiguous).
pub fn resolve_topics(bag: &Path, asked: &InputTopics) -> Result<ResolvedTopics> {
    let topics = list_topics(bag)?;
    // A bag's only raw image topic is taken even beside compressed ones; otherwise its only image topic of either
    // kind (or the one asked for).
    let image = match pick(&topics, &[Image::TYPE_NAME], asked.image.as_deref(), "image", bag) {
        Ok(Some(topic)) => topic,
        _ => pick(&topics, &[Image::TYPE_NAME, CompressedImage::TYPE_NAME], asked.image.as_deref(), "image", bag)?
            .ok_or_else(|| {
                topic_error(
                    bag,
                    format!("no sensor_msgs/msg/Image or CompressedImage topic (topics: {})", listing(&topics)),
                )
            })?,
    };
    let compressed = topics.iter().any(|t| t.topic == image && t.type_name == CompressedImage::TYPE_NAME);
    Ok(ResolvedTopics {
        image,
        compressed,
        camera_info: pick(&topics, &[CameraInfo::TYPE_NAME], asked.camera_info.as_deref(), "camera info", bag)?,
        priors: pick(&topics, &[PointCloud2::TYPE_NAME], asked.priors.as_deref(), "priors", bag)?,
        pose: pick(&topics, &[PoseStamped::TYPE_NAME], asked.pose.as_deref(), "pose", bag)?,
    })
}

/// Runs `estimator` over every image of the bag `input` and writes `output` (atomically: it appears complete or
/// not at all). A truncated or corrupt input ends the run early with [`BagReport::input_error`] set and the
/// frames before it written. `progress` sees every frame.
///
/// Three stages overlap: a reader thread reads the bag and decodes the images, this thread matches them and runs
/// the network, a writer thread encodes and compresses the outputs.
pub fn process_bag(
    estimator: &DepthEstimator,
    input: &Path,
    output: &Path,
    options: &BagOptions,
    mut progress: impl FnMut(&FrameEvent),
) -> Result<(ResolvedTopics, BagReport)> {
    if options.frame.sigma && !estimator.options().uncertainty {
        return Err(PipelineError::Input("σ output needs an estimator that computes the uncertainty".into()));
    }
    let topics = resolve_topics(input, &options.inputs)?;
    let reader = BagReader::open(input)?;
    let writer = BagWriter::create(output)?;
    let (read_tx, read_rx) = sync_channel::<Read>(READ_AHEAD);
    let (write_tx, write_rx) = sync_channel::<(u64, Box<DepthMessages>)>(WRITE_BEHIND);
    let mut matcher = FrameMatcher::new(options.frame.clone());
    let mut report = BagReport::default();
    // Set when the network fails: the writer then leaves no output (an input that ends early still gives one).
    let failed = AtomicBool::new(false);
    std::thread::scope(|scope| -> Result<()> {
        scope.spawn(|| read_bag(reader, &topics, read_tx));
        let writing = scope.spawn(|| write_bag(writer, &options.outputs, write_rx, &failed));
        let mut job = Job { estimator, input, topics: &topics, matcher: &mut matcher, write_tx };
        let result = job.run(read_rx, options.wait_ns, &mut report, &mut progress);
        // Closing the channel ends the writer; its error (a full disk) comes first.
        failed.store(result.is_err(), Ordering::Relaxed);
        drop(job);
        let written = writing.join().map_err(|_| PipelineError::Input("the bag writer thread panicked".into()))?;
        written.and(result)
    })?;
    report.counts = matcher.counts;
    Ok((topics, report))
}

/// Decoded images read ahead of the network, at most.
const READ_AHEAD: usize = 4;
/// Frames of outputs waiting to be written, at most.
const WRITE_BEHIND: usize = 2;

/// An image message decoded: the image and its header, its name, or why it did not decode.
type Decoded = std::result::Result<(RgbImage, Header, String), String>;

/// What the reader thread passes on.
enum Read {
    /// An image (log time and the decoded image).
    Image(u64, Decoded),
    /// A camera info, prior or pose message.
    Side(BagMessage),
    /// The log time of a message on another topic (it moves the bag's clock on).
    Time(u64),
    /// The bag ended early: why.
    Failed(String),
}

fn read_bag(mut reader: BagReader, topics: &ResolvedTopics, tx: SyncSender<Read>) {
    let bag = reader.path().to_path_buf();
    while let Some(message) = reader.next_message() {
        let item = match message {
            Ok(m) if m.topic == topics.image => {
                let decoded = decode_bag_image(&m, &bag).map(|(image, header)| (image, header, m.name(&bag)));
                Read::Image(m.log_time_ns, decoded.map_err(|e| e.to_string()))
            }
            Ok(m)
                if [&topics.camera_info, &topics.priors, &topics.pose].iter().any(|t| t.as_ref() == Some(&m.topic)) =>
            {
                Read::Side(m)
            }
            Ok(m) => Read::Time(m.log_time_ns),
            Err(e) => Read::Failed(e.to_string()),
        };
        let failed = matches!(item, Read::Failed(_));
        // The receiver stops early on an error of its own: nothing more to read then.
        if tx.send(item).is_err() || failed {
            return;
        }
    }
}

fn write_bag(
    mut writer: BagWriter,
    outputs: &OutputTopics,
    rx: Receiver<(u64, Box<DepthMessages>)>,
    failed: &AtomicBool,
) -> Result<()> {
    for (log_time, messages) in rx {
        writer.write(&outputs.depth, log_time, &messages.depth)?;
        if let Some(sigma) = &messages.sigma {
            writer.write(&outputs.sigma, log_time, sigma)?;
        }
        if let Some(cloud) = &messages.cloud {
            writer.write(&outputs.cloud, log_time, cloud)?;
        }
    }
    if failed.load(Ordering::Relaxed) {
        // Dropped unfinished: the temporary file is removed.
        return Ok(());
    }
    Ok(writer.finish()?)
}

struct Job<'a> {
    estimator: &'a DepthEstimator,
    input: &'a Path,
    topics: &'a ResolvedTopics,
    matcher: &'a mut FrameMatcher,
    write_tx: SyncSender<(u64, Box<DepthMessages>)>,
}

impl Job<'_> {
    /// Reads `rx` to its end: images wait (up to `wait_ns` of bag time, or while fewer than
    /// [`MAX_PENDING_FRAMES`] are waiting) for their priors, then are estimated in order.
    fn run(
        &mut self,
        rx: Receiver<Read>,
        wait_ns: u64,
        report: &mut BagReport,
        progress: &mut impl FnMut(&FrameEvent),
    ) -> Result<()> {
        // Images waiting for their priors: log time, frame number (the prior subset's seed index, as `uwdepth
        // infer` numbers frames), the decoded image.
        let mut pending: VecDeque<(u64, usize, Decoded)> = VecDeque::new();
        for item in rx {
            let now = match item {
                Read::Image(logged, decoded) => {
                    pending.push_back((logged, report.images, decoded));
                    report.images += 1;
                    logged
                }
                Read::Side(message) => {
                    self.take(&message);
                    message.log_time_ns
                }
                Read::Time(logged) => logged,
                Read::Failed(e) => {
                    report.input_error = Some(e);
                    break;
                }
            };
            while let Some(&(logged, _, _)) = pending.front() {
                if pending.len() <= MAX_PENDING_FRAMES && now < logged.saturating_add(wait_ns) {
                    break;
                }
                if let Some((logged, number, image)) = pending.pop_front() {
                    progress(&self.frame(logged, number, image)?);
                }
            }
        }
        while let Some((logged, number, image)) = pending.pop_front() {
            progress(&self.frame(logged, number, image)?);
        }
        Ok(())
    }

    /// Keeps a camera info, prior cloud or pose message for matching (one that cannot be used is counted).
    fn take(&mut self, message: &BagMessage) {
        let (bag, topic) = (self.input, Some(message.topic.as_str()));
        // The reader passes only the camera info, prior and pose topics.
        let name = message.name(bag);
        // Unusable messages are counted by the matcher, or here when they do not decode.
        let taken = if topic == self.topics.camera_info.as_deref() {
            message.decode::<CameraInfo>(bag).map(|info| {
                let _ = self.matcher.take_camera_info(&info, &name);
            })
        } else if topic == self.topics.priors.as_deref() {
            message.decode::<PointCloud2>(bag).map(|cloud| {
                let _ = self.matcher.take_priors(&cloud, &name);
            })
        } else {
            message.decode::<PoseStamped>(bag).map(|pose| self.matcher.take_pose(&pose))
        };
        if taken.is_err() {
            self.matcher.counts.bad_messages += 1;
        }
    }

    /// Estimates image `number` of the bag and hands its outputs to the writer, at the image's log time.
    fn frame(&mut self, log_time: u64, number: usize, decoded: Decoded) -> Result<FrameEvent> {
        let (image, header, name) = match decoded {
            Ok(decoded) => decoded,
            Err(reason) => {
                self.matcher.count_bad_image();
                return Ok(FrameEvent {
                    stamp_ns: 0,
                    name: String::new(),
                    outcome: FrameOutcome::Skipped(reason),
                    details: None,
                });
            }
        };
        let stamp_ns = header.stamp.as_nanos();
        let mut details = None;
        let outcome = match self.matcher.estimate(self.estimator, image, &header, number, &name)? {
            FrameResult::Skipped(reason) => FrameOutcome::Skipped(reason),
            FrameResult::Depth(mut messages) => {
                let priors = messages.priors;
                details = messages.details.take();
                self.write_tx
                    .send((log_time, messages))
                    .map_err(|_| PipelineError::Input("the bag writer stopped".into()))?;
                FrameOutcome::Written { priors }
            }
        };
        Ok(FrameEvent { stamp_ns, name, outcome, details })
    }
}

/// The image of a bag message (raw or compressed), for tools that read bags frame by frame.
pub fn decode_bag_image(message: &BagMessage, bag: &Path) -> Result<(RgbImage, Header)> {
    let name = message.name(bag);
    if message.type_name == CompressedImage::TYPE_NAME {
        let m = message.decode::<CompressedImage>(bag)?;
        Ok((decode_compressed(&m, &name)?, m.header))
    } else {
        let m = message.decode::<Image>(bag)?;
        Ok((decode_image(&m, &name)?, m.header))
    }
}
