//! # uwdepth-ros2
//!
//! uwdepth as a live ROS 2 node, in pure Rust on RustDDS (no ROS installation, no `rclcpp`): it subscribes to
//! a camera's `sensor_msgs/Image` (or `CompressedImage`), its `CameraInfo`, a SLAM node's `PointCloud2` of
//! tracked points and optionally the camera's `PoseStamped`, and publishes depth and σ (`32FC1`) and a
//! coloured `PointCloud2` with each image's header: what `uwdepth bag` writes, made by the same
//! `uwdepth_pipeline::ros_frame::FrameMatcher`.
//!
//! Subscriptions and publications use the sensor-data QoS (best effort, keep last 5, volatile), which matches
//! camera drivers' publishers and any subscriber. When the network is slower than the camera, the node keeps
//! only the newest image and counts the ones it dropped (`NodeReport::dropped`): depth is never late by more
//! than one frame.
//!
//! The node is behind this crate's feature `dds` (and `uwdepth`'s feature `ros2`), so that the workspace builds
//! without ros2-client and RustDDS by default.

#[cfg(feature = "dds")]
mod node;

#[cfg(feature = "dds")]
pub use node::{NodeError, NodeOptions, NodeReport, Result, run_node, sensor_data_qos};
