//! A rosbag2 bag in MCAP: a folder with `metadata.yaml` and one `.mcap` file, laid out as
//! `ros2 bag record -s mcap` lays it (schema encoding `ros2msg`, message encoding `cdr`,
//! LZ4 chunks), so that `ros2 bag info` and `ros2 bag play` take it. The folder is written
//! under a temporary name and renamed when finished: a bag that was not finished stays
//! in `NAME.partial` with its messages so far.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;

use crate::cdr::encode;
use crate::error::{Result, Ros2Error};
use crate::msg::{Message, definition};

/// A channel of a bag: its topic and type, and what went into it.
#[derive(Debug, Clone)]
struct Topic {
    name: String,
    type_name: String,
    channel: u16,
    count: u64,
    sequence: u32,
}

/// Writes a rosbag2 folder ([`BagWriter::create`], [`BagWriter::write`],
/// [`BagWriter::finish`]).
pub struct BagWriter {
    dir: PathBuf,
    partial: PathBuf,
    file_name: String,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    topics: Vec<Topic>,
    schemas: BTreeMap<String, u16>,
    first_ns: Option<u64>,
    last_ns: u64,
    buffer: Vec<u8>,
}

/// A topic's handle ([`BagWriter::topic`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicId(usize);

impl BagWriter {
    /// A new bag in the folder `dir` (which must not exist yet; its parent is made).
    pub fn create(dir: &Path) -> Result<Self> {
        if dir.exists() {
            return Err(Ros2Error::Exists { path: dir.into() });
        }
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty() && n != "." && n != "..")
            .ok_or_else(|| Ros2Error::Io {
                path: dir.into(),
                source: std::io::Error::other("a bag needs a folder name"),
            })?;
        let partial = dir.with_file_name(format!("{name}.partial"));
        if partial.exists() {
            std::fs::remove_dir_all(&partial).map_err(|source| Ros2Error::Io {
                path: partial.clone(),
                source,
            })?;
        }
        std::fs::create_dir_all(&partial).map_err(|source| Ros2Error::Io {
            path: partial.clone(),
            source,
        })?;
        let file_name = format!("{name}_0.mcap");
        let path = partial.join(&file_name);
        let file = File::create(&path).map_err(|source| Ros2Error::Io {
            path: path.clone(),
            source,
        })?;
        let mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile("ros2")
            .create(BufWriter::new(file))
            .map_err(|source| Ros2Error::Mcap { path, source })?;
        Ok(Self {
            dir: dir.into(),
            partial,
            file_name,
            mcap: Some(mcap),
            topics: Vec::new(),
            schemas: BTreeMap::new(),
            first_ns: None,
            last_ns: 0,
            buffer: Vec::new(),
        })
    }

    /// The topic `name` of the message type `M` (its schema added once per type).
    pub fn topic<M: Message>(&mut self, name: &str) -> Result<TopicId> {
        if self.topics.iter().any(|t| t.name == name) {
            return Err(Ros2Error::Topic {
                topic: name.into(),
                what: "added twice".into(),
            });
        }
        let path = self.mcap_path();
        let mcap = self.mcap.as_mut().ok_or_else(|| finished(&path))?;
        let schema = match self.schemas.get(M::TYPE) {
            Some(&id) => id,
            None => {
                let text = definition(M::TYPE).ok_or_else(|| Ros2Error::Topic {
                    topic: name.into(),
                    what: format!("no definition of {}", M::TYPE),
                })?;
                let id = mcap
                    .add_schema(M::TYPE, "ros2msg", text.as_bytes())
                    .map_err(|source| Ros2Error::Mcap {
                        path: path.clone(),
                        source,
                    })?;
                self.schemas.insert(M::TYPE.into(), id);
                id
            }
        };
        let mut metadata = BTreeMap::new();
        metadata.insert("offered_qos_profiles".to_string(), String::new());
        let channel = mcap
            .add_channel(schema, name, "cdr", &metadata)
            .map_err(|source| Ros2Error::Mcap { path, source })?;
        self.topics.push(Topic {
            name: name.into(),
            type_name: M::TYPE.into(),
            channel,
            count: 0,
            sequence: 0,
        });
        Ok(TopicId(self.topics.len() - 1))
    }

    /// `message` on `topic`, received at `stamp_ns` (nanoseconds since the epoch).
    pub fn write<M: Message>(&mut self, topic: TopicId, stamp_ns: u64, message: &M) -> Result<()> {
        let t = &self.topics[topic.0];
        if t.type_name != M::TYPE {
            return Err(Ros2Error::Topic {
                topic: t.name.clone(),
                what: format!("a {} on a topic of {}", M::TYPE, t.type_name),
            });
        }
        self.buffer = encode(message)?;
        let path = self.mcap_path();
        let t = &mut self.topics[topic.0];
        let header = MessageHeader {
            channel_id: t.channel,
            sequence: t.sequence,
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        t.sequence = t.sequence.wrapping_add(1);
        t.count += 1;
        self.first_ns = Some(self.first_ns.map_or(stamp_ns, |f| f.min(stamp_ns)));
        self.last_ns = self.last_ns.max(stamp_ns);
        let mcap = self.mcap.as_mut().ok_or_else(|| finished(&path))?;
        mcap.write_to_known_channel(&header, &self.buffer)
            .map_err(|source| Ros2Error::Mcap { path, source })
    }

    /// Finishes the MCAP file, writes `metadata.yaml` and gives the folder its name; the
    /// folder's path.
    pub fn finish(mut self) -> Result<PathBuf> {
        self.close()?;
        std::fs::rename(&self.partial, &self.dir).map_err(|source| Ros2Error::Io {
            path: self.dir.clone(),
            source,
        })?;
        Ok(self.dir.clone())
    }

    /// Finishes the MCAP file and writes `metadata.yaml` in the partial folder.
    fn close(&mut self) -> Result<()> {
        let path = self.mcap_path();
        if let Some(mut mcap) = self.mcap.take() {
            mcap.finish().map_err(|source| Ros2Error::Mcap {
                path: path.clone(),
                source,
            })?;
        }
        let yaml = self.metadata();
        let meta = self.partial.join("metadata.yaml");
        std::fs::write(&meta, yaml).map_err(|source| Ros2Error::Io { path: meta, source })
    }

    fn mcap_path(&self) -> PathBuf {
        self.partial.join(&self.file_name)
    }

    /// rosbag2's `metadata.yaml` (version 5, as ROS 2 Humble writes it) of what was
    /// written.
    fn metadata(&self) -> String {
        let start = self.first_ns.unwrap_or(0);
        let duration = self.last_ns.saturating_sub(start);
        let count: u64 = self.topics.iter().map(|t| t.count).sum();
        let mut y = String::from("rosbag2_bagfile_information:\n  version: 5\n");
        y += "  storage_identifier: mcap\n";
        y += &format!("  duration:\n    nanoseconds: {duration}\n");
        y += &format!("  starting_time:\n    nanoseconds_since_epoch: {start}\n");
        y += &format!("  message_count: {count}\n  topics_with_message_count:\n");
        for t in &self.topics {
            y += &format!(
                "    - topic_metadata:\n        name: {}\n        type: {}\n        \
                 serialization_format: cdr\n        offered_qos_profiles: \"\"\n      \
                 message_count: {}\n",
                quoted(&t.name),
                quoted(&t.type_name),
                t.count
            );
        }
        y += "  compression_format: \"\"\n  compression_mode: \"\"\n";
        y += &format!(
            "  relative_file_paths:\n    - {}\n",
            quoted(&self.file_name)
        );
        y += &format!(
            "  files:\n    - path: {}\n      starting_time:\n        \
             nanoseconds_since_epoch: {start}\n      duration:\n        nanoseconds: \
             {duration}\n      message_count: {count}\n",
            quoted(&self.file_name)
        );
        y
    }
}

impl Drop for BagWriter {
    /// A bag not finished keeps its messages: the MCAP file and `metadata.yaml` are
    /// finished in `NAME.partial`.
    fn drop(&mut self) {
        if self.mcap.is_some() {
            let _ = self.close();
        }
    }
}

fn finished(path: &Path) -> Ros2Error {
    Ros2Error::Io {
        path: path.into(),
        source: std::io::Error::other("the bag is finished"),
    }
}

/// A YAML double-quoted scalar.
fn quoted(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::decode;
    use crate::msg::{Header, JointState, Time};

    fn joint_state(k: u32) -> JointState {
        JointState {
            header: Header {
                stamp: Time { sec: 1, nanosec: k },
                frame_id: "base_link".into(),
            },
            name: vec!["a".into(), "b".into()],
            position: vec![f64::from(k), -1.0],
            ..JointState::default()
        }
    }

    /// A bag reads back with the `mcap` crate: the schema's encoding and text, the
    /// channel's, each message's times and bytes; metadata.yaml counts them; a second bag
    /// in the same folder is refused.
    #[test]
    fn a_bag_reads_back_and_its_folder_is_never_overwritten() {
        let dir = std::env::temp_dir().join(format!("scanservo-bag-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut bag = BagWriter::create(&dir).unwrap();
        let topic = bag.topic::<JointState>("/joint_states").unwrap();
        assert!(bag.topic::<JointState>("/joint_states").is_err());
        for k in 0..3 {
            bag.write(topic, 1_000_000_000 + u64::from(k), &joint_state(k))
                .unwrap();
        }
        let done = bag.finish().unwrap();
        let bytes = std::fs::read(done.join(format!(
            "{}_0.mcap",
            dir.file_name().unwrap().to_string_lossy()
        )))
        .unwrap();
        let mut seen = 0;
        for (k, m) in mcap::MessageStream::new(&bytes).unwrap().enumerate() {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(
                (schema.name.as_str(), schema.encoding.as_str()),
                (JointState::TYPE, "ros2msg")
            );
            assert_eq!(
                schema.data.as_ref(),
                definition(JointState::TYPE).unwrap().as_bytes()
            );
            assert_eq!(
                (
                    m.channel.topic.as_str(),
                    m.channel.message_encoding.as_str()
                ),
                ("/joint_states", "cdr")
            );
            assert_eq!(m.log_time, 1_000_000_000 + k as u64);
            assert_eq!(
                decode::<JointState>(&m.data).unwrap(),
                joint_state(k as u32)
            );
            seen += 1;
        }
        assert_eq!(seen, 3);
        let yaml = std::fs::read_to_string(done.join("metadata.yaml")).unwrap();
        assert!(
            yaml.contains("message_count: 3\n") && yaml.contains("nanoseconds: 2\n"),
            "{yaml}"
        );
        assert!(matches!(
            BagWriter::create(&dir),
            Err(Ros2Error::Exists { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A bag dropped before it was finished keeps its messages in `NAME.partial`.
    #[test]
    fn an_unfinished_bag_keeps_its_messages() {
        let dir = std::env::temp_dir().join(format!("scanservo-dropped-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        {
            let mut bag = BagWriter::create(&dir).unwrap();
            let topic = bag.topic::<JointState>("/joint_states").unwrap();
            bag.write(topic, 5, &joint_state(0)).unwrap();
        }
        let partial = dir.with_file_name(format!(
            "{}.partial",
            dir.file_name().unwrap().to_string_lossy()
        ));
        assert!(!dir.exists());
        let file = std::fs::read_dir(&partial)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|e| e == "mcap"))
            .unwrap();
        let bytes = std::fs::read(file).unwrap();
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 1);
        assert!(partial.join("metadata.yaml").exists());
        std::fs::remove_dir_all(&partial).unwrap();
    }
}
