//! ROS 2 bags in MCAP (the default storage of `ros2 bag record` since Iron): a streaming reader with bounded
//! memory, the topic list, and an atomic writer with `ros2msg` schemas and CDR messages.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::{Path, PathBuf};

use mcap::sans_io::LinearReaderOptions;
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use uwdepth_core::io::atomic::AtomicFile;

use crate::error::{Result, RosError};
use crate::msg::{self, RosMessage};

/// The largest record the reader accepts (bytes): a 100-megapixel RGB image is 300 MB.
pub const MAX_RECORD_BYTES: usize = 512 << 20;

/// The message encoding of ROS 2 messages in MCAP.
pub const CDR_ENCODING: &str = "cdr";
/// The schema encoding of ROS 2 `.msg` definitions in MCAP.
pub const ROS2MSG_ENCODING: &str = "ros2msg";

/// A topic of a bag.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicInfo {
    /// The topic name.
    pub topic: String,
    /// Its message type, normalised to `pkg/msg/Type`.
    pub type_name: String,
    /// The message encoding (`cdr` for ROS 2).
    pub message_encoding: String,
    /// Messages on it.
    pub messages: u64,
}

/// `pkg/Type` (ROS 1 style, some tools write it) as `pkg/msg/Type`; other names unchanged.
pub fn normalise_type_name(name: &str) -> String {
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [package, type_name] => format!("{package}/msg/{type_name}"),
        _ => name.to_string(),
    }
}

/// The topics of a bag, from its summary section when it has one, else by reading it through (a bag whose
/// recording was cut off has no summary: the topics of the messages before the cut).
pub fn list_topics(path: &Path) -> Result<Vec<TopicInfo>> {
    let topics = match read_summary(path)? {
        Some(summary) => {
            let counts = summary.stats.as_ref().map(|s| s.channel_message_counts.clone()).unwrap_or_default();
            summary
                .channels
                .values()
                .map(|c| TopicInfo {
                    topic: c.topic.clone(),
                    type_name: c.schema.as_ref().map(|s| normalise_type_name(&s.name)).unwrap_or_default(),
                    message_encoding: c.message_encoding.clone(),
                    messages: counts.get(&c.id).copied().unwrap_or(0),
                })
                .collect()
        }
        None => scan_topics(path)?,
    };
    let mut merged: BTreeMap<(String, String), TopicInfo> = BTreeMap::new();
    for t in topics {
        merged.entry((t.topic.clone(), t.type_name.clone())).and_modify(|m| m.messages += t.messages).or_insert(t);
    }
    Ok(merged.into_values().collect())
}

fn open(path: &Path) -> Result<File> {
    File::open(path).map_err(|e| RosError::bag(path, format!("cannot open: {e}")))
}

fn read_summary(path: &Path) -> Result<Option<mcap::Summary>> {
    let mut file = open(path)?;
    let io_err = |e: std::io::Error| RosError::bag(path, format!("cannot read: {e}"));
    let size = file.metadata().map_err(io_err)?.len();
    let options = mcap::sans_io::summary_reader::SummaryReaderOptions::default()
        .with_file_size(size)
        .with_record_length_limit(MAX_RECORD_BYTES);
    let mut reader = SummaryReader::new_with_options(options);
    while let Some(event) = reader.next_event() {
        // A file without a valid footer (cut off) has no usable summary: read it through instead.
        let Ok(event) = event else { return Ok(None) };
        match event {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n)).map_err(io_err)?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(io_err)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

fn scan_topics(path: &Path) -> Result<Vec<TopicInfo>> {
    let mut counts: HashMap<u16, TopicInfo> = HashMap::new();
    let mut reader = BagReader::open(path)?;
    let mut read = 0u64;
    while let Some(message) = reader.next_message() {
        // A bag cut off mid-recording lists the topics of the messages before the cut.
        let message = match message {
            Ok(m) => m,
            Err(_) if read > 0 => break,
            Err(e) => return Err(e),
        };
        read += 1;
        counts
            .entry(message.channel_id)
            .or_insert_with(|| TopicInfo {
                topic: message.topic.clone(),
                type_name: message.type_name.clone(),
                message_encoding: message.message_encoding.clone(),
                messages: 0,
            })
            .messages += 1;
    }
    Ok(counts.into_values().collect())
}

/// One message of a bag, its payload still encoded.
#[derive(Clone, Debug)]
pub struct BagMessage {
    /// Its position in the file (0-based), for messages naming it.
    pub index: u64,
    /// The channel id in the file.
    pub channel_id: u16,
    /// The topic.
    pub topic: String,
    /// The type name, normalised to `pkg/msg/Type`.
    pub type_name: String,
    /// The message encoding.
    pub message_encoding: String,
    /// When it was recorded (nanoseconds).
    pub log_time_ns: u64,
    /// The encoded message.
    pub data: Vec<u8>,
}

impl BagMessage {
    /// `bag.mcap: /topic #index`, for errors.
    pub fn name(&self, bag: &Path) -> String {
        format!("{}: {} #{}", bag.display(), self.topic, self.index)
    }

    /// Decodes the payload as `M`: an error unless the message is CDR of `M`'s type.
    pub fn decode<M: RosMessage>(&self, bag: &Path) -> Result<M> {
        if self.type_name != M::TYPE_NAME || self.message_encoding != CDR_ENCODING {
            return Err(RosError::message(
                self.name(bag),
                format!(
                    "a {} message in {:?}, expected {} in cdr",
                    self.type_name,
                    self.message_encoding,
                    M::TYPE_NAME
                ),
            ));
        }
        msg::decode(&self.data).map_err(|e| RosError::message(self.name(bag), e))
    }
}

/// Reads a bag's messages in file order, one at a time: memory stays at the largest chunk, whatever the bag's
/// size. Chunks compressed with zstd or lz4 are read; CRCs are checked.
pub struct BagReader {
    path: PathBuf,
    inner: mcap::io::MessageReader<BufReader<File>>,
    next_index: u64,
}

impl std::fmt::Debug for BagReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagReader").field("path", &self.path).field("next_index", &self.next_index).finish()
    }
}

impl BagReader {
    /// Opens a bag.
    pub fn open(path: &Path) -> Result<Self> {
        let options =
            LinearReaderOptions::default().with_validate_chunk_crcs(true).with_record_length_limit(MAX_RECORD_BYTES);
        let inner = mcap::io::MessageReader::new_with_options(BufReader::new(open(path)?), options);
        Ok(Self { path: path.to_path_buf(), inner, next_index: 0 })
    }

    /// The bag's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next message, `None` at the end. After an error (a truncated or corrupt file) there are no more.
    pub fn next_message(&mut self) -> Option<Result<BagMessage>> {
        let message = match self.inner.next()? {
            Ok(m) => m,
            Err(e) => {
                let at = self.next_index;
                return Some(Err(RosError::bag(&self.path, format!("unreadable after {at} messages: {e}"))));
            }
        };
        let index = self.next_index;
        self.next_index += 1;
        Some(Ok(BagMessage {
            index,
            channel_id: message.channel.id,
            topic: message.channel.topic.clone(),
            type_name: message.channel.schema.as_ref().map(|s| normalise_type_name(&s.name)).unwrap_or_default(),
            message_encoding: message.channel.message_encoding.clone(),
            log_time_ns: message.log_time,
            data: message.data.into_owned(),
        }))
    }
}

impl Iterator for BagReader {
    type Item = Result<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_message()
    }
}

/// Writes a ROS 2 bag (MCAP, `ros2` profile, zstd chunks) that appears under its name only when
/// [`finish`](Self::finish)ed; dropped unfinished, nothing is left behind.
pub struct BagWriter {
    path: PathBuf,
    writer: mcap::Writer<AtomicFile>,
    channels: HashMap<String, (u16, &'static str)>,
    schemas: HashMap<&'static str, u16>,
    sequence: u32,
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter").field("path", &self.path).field("sequence", &self.sequence).finish()
    }
}

impl BagWriter {
    /// Starts a bag at `path` (written to a temporary file beside it).
    pub fn create(path: &Path) -> Result<Self> {
        let file = AtomicFile::create(path)?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("uwdepth ", env!("CARGO_PKG_VERSION")))
            .create(file)
            .map_err(|e| RosError::bag(path, format!("cannot start the bag: {e}")))?;
        Ok(Self { path: path.to_path_buf(), writer, channels: HashMap::new(), schemas: HashMap::new(), sequence: 0 })
    }

    /// Writes `message` on `topic` (created on first use; one type per topic) at `log_time_ns`.
    pub fn write<M: RosMessage>(&mut self, topic: &str, log_time_ns: u64, message: &M) -> Result<()> {
        let bag_err = |e: mcap::McapError| RosError::bag(&self.path, format!("cannot write {topic}: {e}"));
        let channel_id = match self.channels.get(topic) {
            Some(&(id, type_name)) if type_name == M::TYPE_NAME => id,
            Some(&(_, type_name)) => {
                return Err(RosError::bag(
                    &self.path,
                    format!("topic {topic} already carries {type_name}, not {}", M::TYPE_NAME),
                ));
            }
            None => {
                let schema_id = match self.schemas.get(M::TYPE_NAME) {
                    Some(&id) => id,
                    None => {
                        let id = self
                            .writer
                            .add_schema(M::TYPE_NAME, ROS2MSG_ENCODING, M::SCHEMA.as_bytes())
                            .map_err(bag_err)?;
                        self.schemas.insert(M::TYPE_NAME, id);
                        id
                    }
                };
                let id = self.writer.add_channel(schema_id, topic, CDR_ENCODING, &BTreeMap::new()).map_err(bag_err)?;
                self.channels.insert(topic.to_string(), (id, M::TYPE_NAME));
                id
            }
        };
        let data = msg::encode(message)?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer.write_to_known_channel(&header, &data).map_err(bag_err)
    }

    /// Writes the summary and footer and moves the bag into place.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish().map_err(|e| RosError::bag(&self.path, format!("cannot finish the bag: {e}")))?;
        let file = self.writer.into_inner();
        Ok(file.commit()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Header, Image, PoseStamped, Time};

    #[test]
    fn a_written_bag_reads_back_with_its_topics() {
        let dir = uwdepth_testkit::ScratchDir::new("ros-bag");
        let path = dir.join("out.mcap");
        let mut writer = BagWriter::create(&path).unwrap();
        let header = Header { stamp: Time { sec: 5, nanosec: 6 }, frame_id: "cam".into() };
        let image = Image {
            header: header.clone(),
            height: 1,
            width: 1,
            encoding: "mono8".into(),
            step: 1,
            data: vec![9],
            ..Default::default()
        };
        writer.write("/cam/image", 10, &image).unwrap();
        writer.write("/cam/pose", 11, &PoseStamped { header, ..Default::default() }).unwrap();
        writer.write("/cam/image", 12, &image).unwrap();
        assert!(writer.write("/cam/image", 13, &PoseStamped::default()).is_err(), "one type per topic");
        assert!(!path.exists(), "the bag appears only when finished");
        writer.finish().unwrap();

        let topics = list_topics(&path).unwrap();
        assert_eq!(topics.len(), 2);
        assert_eq!(
            (topics[0].topic.as_str(), topics[0].type_name.as_str(), topics[0].messages),
            ("/cam/image", "sensor_msgs/msg/Image", 2)
        );
        let messages: Vec<BagMessage> = BagReader::open(&path).unwrap().map(|m| m.unwrap()).collect();
        assert_eq!(messages.iter().map(|m| m.log_time_ns).collect::<Vec<_>>(), vec![10, 11, 12]);
        assert_eq!(messages[0].decode::<Image>(&path).unwrap(), image);
        let err = messages[1].decode::<Image>(&path).unwrap_err().to_string();
        assert!(err.contains("/cam/pose #1") && err.contains("geometry_msgs/msg/PoseStamped"), "{err}");
    }

    #[test]
    fn a_cut_off_bag_gives_its_complete_messages_then_an_error() {
        let dir = uwdepth_testkit::ScratchDir::new("ros-bag-cut");
        let path = dir.join("full.mcap");
        let mut writer = BagWriter::create(&path).unwrap();
        let mut state = 1u32;
        for i in 0..50u64 {
            // Noise, so that the chunks do not compress to nothing and the cut falls among the messages.
            let data = (0..10_000)
                .map(|_| {
                    state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (state >> 24) as u8
                })
                .collect();
            let image =
                Image { height: 100, width: 100, encoding: "mono8".into(), step: 100, data, ..Default::default() };
            writer.write("/cam", i, &image).unwrap();
        }
        writer.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let results: Vec<Result<BagMessage>> = BagReader::open(&cut).unwrap().collect();
        assert!(results.last().unwrap().is_err(), "the cut is reported");
        let err = results.last().unwrap().as_ref().unwrap_err().to_string();
        assert!(err.contains("cut.mcap") && err.contains("unreadable"), "{err}");
        // The topic list of a bag without a summary comes from reading it through, up to the cut.
        let topics = list_topics(&cut).unwrap();
        assert_eq!(topics.len(), 1);
        assert!(topics[0].messages > 0 && topics[0].messages < 50, "{topics:?} {}", results.len());
        let garbage = dir.join("garbage.mcap");
        std::fs::write(&garbage, b"not a bag at all").unwrap();
        assert!(BagReader::open(&garbage).unwrap().next().unwrap().is_err());
    }

    #[test]
    fn ros1_style_type_names_are_normalised() {
        assert_eq!(normalise_type_name("sensor_msgs/Image"), "sensor_msgs/msg/Image");
        assert_eq!(normalise_type_name("sensor_msgs/msg/Image"), "sensor_msgs/msg/Image");
    }
}
