//! The ROS 2 messages uwdepth reads and writes, field for field as their `.msg` definitions (Humble to Jazzy:
//! these messages have not changed since Foxy), with their type names and the `ros2msg` schema texts that an
//! MCAP bag carries. [`encode`] and [`decode`] put them into and out of CDR.

use serde::{Deserialize, Serialize};

use crate::cdr;
use crate::error::Result;

/// A ROS message type: its full name and its `ros2msg` schema (the `.msg` text with its dependencies appended,
/// as `ros2 bag record` writes it into an MCAP schema record).
pub trait RosMessage: Serialize + for<'de> Deserialize<'de> {
    /// The type name as ROS 2 spells it, e.g. `sensor_msgs/msg/Image`.
    const TYPE_NAME: &'static str;
    /// The `ros2msg` schema text.
    const SCHEMA: &'static str;
}

/// Encodes a message as CDR with its little-endian encapsulation header (an MCAP `cdr` message's bytes).
pub fn encode<M: RosMessage>(message: &M) -> Result<Vec<u8>> {
    cdr::encode(message, M::TYPE_NAME)
}

/// Decodes a message from CDR with its encapsulation header (little or big endian).
pub fn decode<M: RosMessage>(bytes: &[u8]) -> Result<M> {
    cdr::decode(bytes, M::TYPE_NAME)
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second, `0..1e9`.
    pub nanosec: u32,
}

/// Nanoseconds in a second.
const NANOS_PER_SECOND: i64 = 1_000_000_000;

impl Time {
    /// The time in nanoseconds (negative before the epoch).
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * NANOS_PER_SECOND + i64::from(self.nanosec)
    }

    /// A time from nanoseconds; `None` outside the range of `sec` (an `i32`).
    pub fn from_nanos(nanos: i64) -> Option<Self> {
        let sec = i32::try_from(nanos.div_euclid(NANOS_PER_SECOND)).ok()?;
        let nanosec = u32::try_from(nanos.rem_euclid(NANOS_PER_SECOND)).ok()?;
        Some(Self { sec, nanosec })
    }

    /// The time in seconds.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was captured.
    pub stamp: Time,
    /// The coordinate frame of the data (for a camera, its optical frame: x right, y down, z forward).
    pub frame_id: String,
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// Stamp and optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `bgr8`, `mono8`, `bayer_rggb8`, `32FC1`, ...; REP 118 for depth).
    pub encoding: String,
    /// 1 if the samples are big endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step * height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and optical frame.
    pub header: Header,
    /// `jpeg` or `png`, optionally with image_transport's details (`rgb8; jpeg compressed bgr8`).
    pub format: String,
    /// The compressed file's bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Left column.
    pub x_offset: u32,
    /// Top row.
    pub y_offset: u32,
    /// Rows (0: the full image).
    pub height: u32,
    /// Columns (0: the full image).
    pub width: u32,
    /// Whether the region is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and optical frame (those of the images it describes).
    pub header: Header,
    /// Rows of the calibrated image.
    pub height: u32,
    /// Columns of the calibrated image.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, `equidistant` or empty.
    pub distortion_model: String,
    /// Distortion coefficients (plumb_bob: k1, k2, t1, t2, k3).
    pub d: Vec<f64>,
    /// Intrinsic matrix of the raw image, row-major.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection matrix of the rectified image, row-major 3x4.
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1: none).
    pub binning_x: u32,
    /// Vertical binning (0 or 1: none).
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

/// `sensor_msgs/msg/PointField`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PointField {
    /// Field name (`x`, `y`, `z`, `rgb`, ...).
    pub name: String,
    /// Byte offset in a point.
    pub offset: u32,
    /// One of the `DATATYPE_*` constants.
    pub datatype: u8,
    /// Elements in the field.
    pub count: u32,
}

impl PointField {
    /// `INT8`.
    pub const DATATYPE_INT8: u8 = 1;
    /// `UINT8`.
    pub const DATATYPE_UINT8: u8 = 2;
    /// `INT16`.
    pub const DATATYPE_INT16: u8 = 3;
    /// `UINT16`.
    pub const DATATYPE_UINT16: u8 = 4;
    /// `INT32`.
    pub const DATATYPE_INT32: u8 = 5;
    /// `UINT32`.
    pub const DATATYPE_UINT32: u8 = 6;
    /// `FLOAT32`.
    pub const DATATYPE_FLOAT32: u8 = 7;
    /// `FLOAT64`.
    pub const DATATYPE_FLOAT64: u8 = 8;
}

/// `sensor_msgs/msg/PointCloud2`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PointCloud2 {
    /// Stamp and the frame the points are in.
    pub header: Header,
    /// Rows (1 for an unordered cloud).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// The layout of a point.
    pub fields: Vec<PointField>,
    /// Whether the samples are big endian.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// `row_step * height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
    /// True if no point is invalid (NaN).
    pub is_dense: bool,
}

/// `geometry_msgs/msg/Point`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity, as the message's default (`w = 1`).
    fn default() -> Self {
        Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and the frame the pose is expressed in (the map's).
    pub header: Header,
    /// The camera's pose in that frame (camera to map).
    pub pose: Pose,
}

/// The separator between a schema's definitions (80 `=`).
macro_rules! separator {
    () => {
        "================================================================================\n"
    };
}

macro_rules! header_schema {
    () => {
        concat!(
            separator!(),
            "MSG: std_msgs/Header\n",
            "builtin_interfaces/Time stamp\n",
            "string frame_id\n",
            separator!(),
            "MSG: builtin_interfaces/Time\n",
            "int32 sec\n",
            "uint32 nanosec\n"
        )
    };
}

impl RosMessage for Image {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/Image";
    const SCHEMA: &'static str = concat!(
        "std_msgs/Header header\n",
        "uint32 height\n",
        "uint32 width\n",
        "string encoding\n",
        "uint8 is_bigendian\n",
        "uint32 step\n",
        "uint8[] data\n",
        header_schema!()
    );
}

impl RosMessage for CompressedImage {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CompressedImage";
    const SCHEMA: &'static str =
        concat!("std_msgs/Header header\n", "string format\n", "uint8[] data\n", header_schema!());
}

impl RosMessage for CameraInfo {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CameraInfo";
    const SCHEMA: &'static str = concat!(
        "std_msgs/Header header\n",
        "uint32 height\n",
        "uint32 width\n",
        "string distortion_model\n",
        "float64[] d\n",
        "float64[9] k\n",
        "float64[9] r\n",
        "float64[12] p\n",
        "uint32 binning_x\n",
        "uint32 binning_y\n",
        "sensor_msgs/RegionOfInterest roi\n",
        header_schema!(),
        separator!(),
        "MSG: sensor_msgs/RegionOfInterest\n",
        "uint32 x_offset\n",
        "uint32 y_offset\n",
        "uint32 height\n",
        "uint32 width\n",
        "bool do_rectify\n"
    );
}

impl RosMessage for PointCloud2 {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/PointCloud2";
    const SCHEMA: &'static str = concat!(
        "std_msgs/Header header\n",
        "uint32 height\n",
        "uint32 width\n",
        "sensor_msgs/PointField[] fields\n",
        "bool is_bigendian\n",
        "uint32 point_step\n",
        "uint32 row_step\n",
        "uint8[] data\n",
        "bool is_dense\n",
        header_schema!(),
        separator!(),
        "MSG: sensor_msgs/PointField\n",
        "uint8 INT8=1\n",
        "uint8 UINT8=2\n",
        "uint8 INT16=3\n",
        "uint8 UINT16=4\n",
        "uint8 INT32=5\n",
        "uint8 UINT32=6\n",
        "uint8 FLOAT32=7\n",
        "uint8 FLOAT64=8\n",
        "string name\n",
        "uint32 offset\n",
        "uint8 datatype\n",
        "uint32 count\n"
    );
}

impl RosMessage for PoseStamped {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/PoseStamped";
    const SCHEMA: &'static str = concat!(
        "std_msgs/Header header\n",
        "geometry_msgs/Pose pose\n",
        header_schema!(),
        separator!(),
        "MSG: geometry_msgs/Pose\n",
        "geometry_msgs/Point position\n",
        "geometry_msgs/Quaternion orientation\n",
        separator!(),
        "MSG: geometry_msgs/Point\n",
        "float64 x\n",
        "float64 y\n",
        "float64 z\n",
        separator!(),
        "MSG: geometry_msgs/Quaternion\n",
        "float64 x 0\n",
        "float64 y 0\n",
        "float64 z 0\n",
        "float64 w 1\n"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_round_trips_through_nanoseconds() {
        for nanos in [0, 1, 999_999_999, 1_700_000_000_123_456_789, -1, -1_500_000_000] {
            let t = Time::from_nanos(nanos).unwrap();
            assert!(t.nanosec < 1_000_000_000);
            assert_eq!(t.as_nanos(), nanos);
        }
        assert_eq!(Time::from_nanos(-1), Some(Time { sec: -1, nanosec: 999_999_999 }));
        assert_eq!(Time::from_nanos(i64::MAX), None);
    }

    #[test]
    fn an_image_encodes_as_cdr_does() {
        // Hand-assembled CDR: header, sec, nanosec, frame_id "cam" (length 4 with the NUL), height, width,
        // encoding "mono8" (6 with the NUL), is_bigendian (one byte, no alignment), padding to 4, step, data
        // length, data.
        let image = Image {
            header: Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "cam".into() },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: 2,
            data: vec![7, 8],
        };
        let mut expected = vec![0, 1, 0, 0];
        expected.extend([1, 0, 0, 0, 2, 0, 0, 0, 4, 0, 0, 0, b'c', b'a', b'm', 0]);
        expected.extend([1, 0, 0, 0, 2, 0, 0, 0, 6, 0, 0, 0, b'm', b'o', b'n', b'o', b'8', 0]);
        expected.extend([0, 0, 2, 0, 0, 0, 2, 0, 0, 0, 7, 8]);
        let bytes = encode(&image).unwrap();
        assert_eq!(bytes, expected);
        assert_eq!(decode::<Image>(&bytes).unwrap(), image);
    }

    #[test]
    fn float64_fields_are_aligned_to_eight_bytes_after_the_encapsulation_header() {
        let info = CameraInfo { d: vec![0.5], k: [1.0; 9], ..Default::default() };
        let bytes = encode(&info).unwrap();
        // Header: 4 (sec) + 4 (nanosec) + 4 + 1 (empty frame_id) → 13, padding to 16; height, width → 24;
        // distortion_model "" → 29, padding to 32; d's length → 36, padding to 40; d[0] at 40..48.
        let body = &bytes[4..];
        assert_eq!(&body[40..48], &0.5f64.to_le_bytes());
        assert_eq!(&body[48..56], &1.0f64.to_le_bytes());
        assert_eq!(decode::<CameraInfo>(&bytes).unwrap(), info);
    }

    #[test]
    fn every_schema_names_its_dependencies_once() {
        for schema in [Image::SCHEMA, CompressedImage::SCHEMA, CameraInfo::SCHEMA, PointCloud2::SCHEMA] {
            assert_eq!(schema.matches("MSG: std_msgs/Header\n").count(), 1);
            assert_eq!(schema.matches("MSG: builtin_interfaces/Time\n").count(), 1);
        }
        assert!(PoseStamped::SCHEMA.contains("MSG: geometry_msgs/Quaternion\n"));
    }
}
