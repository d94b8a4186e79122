//! # uwdepth-ros
//!
//! ROS 2 without a ROS installation: the messages uwdepth reads and writes ([`msg`]: `sensor_msgs` Image,
//! CompressedImage, CameraInfo, PointCloud2 and `geometry_msgs` PoseStamped, with their `ros2msg` schemas, in
//! CDR), ROS 2 bags in MCAP ([`bag`]: a streaming reader, the topic list, an atomic writer), and conversions to
//! uwdepth's types ([`image`], [`camera`], [`points`]). Framework-free: `uwdepth_pipeline::bag` runs the network
//! over a bag with it.
//!
//! Frames follow REP 103/105: a camera's optical frame has x right, y down, z forward, as
//! [`uwdepth_core::camera`]; depth images follow REP 118 (`32FC1`, metres, NaN where there is no depth).

pub mod bag;
pub mod camera;
pub mod cdr;
pub mod error;
pub mod image;
pub mod msg;
pub mod points;
pub mod sequence;

pub use bag::{BagMessage, BagReader, BagWriter, TopicInfo, list_topics};
pub use error::{Result, RosError};
pub use msg::RosMessage;
