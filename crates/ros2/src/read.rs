//! Reading bags: a rosbag2 folder (the MCAP files its `metadata.yaml` lists) or a bare
//! `.mcap` file ([`BagReader`]), a topic's messages decoded from CDR, and a
//! `PointCloud2`'s points ([`cloud_points`]). Nothing of the input is modified.

use std::path::{Path, PathBuf};

use crate::cdr::decode;
use crate::error::{Result, Ros2Error};
use crate::msg::{Message, PointCloud2, PointField};

/// The MCAP files of a bag, read as streams: a message at a time, so a bag of any length
/// is read in bounded memory.
pub struct BagReader {
    files: Vec<PathBuf>,
}

/// A topic of a bag: its name, its type and how many messages it has.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    pub name: String,
    pub type_name: String,
    pub count: usize,
}

/// One message of a bag as stored: its topic, type, encoding, log time (ns) and bytes.
#[derive(Debug, Clone, Copy)]
pub struct RawMessage<'a> {
    pub topic: &'a str,
    pub type_name: &'a str,
    pub encoding: &'a str,
    pub log_time: u64,
    pub data: &'a [u8],
}

impl RawMessage<'_> {
    /// The message decoded as `M`; an error names the topic if it is of another type or
    /// does not decode (`index`: the message's place on its topic, for the error).
    pub fn decode<M: Message>(&self, index: usize) -> Result<M> {
        if self.type_name != M::TYPE || self.encoding != "cdr" {
            return Err(Ros2Error::Topic {
                topic: self.topic.into(),
                what: format!(
                    "{} in {}, not {} in cdr",
                    self.type_name,
                    self.encoding,
                    M::TYPE
                ),
            });
        }
        decode::<M>(self.data).map_err(|e| Ros2Error::Topic {
            topic: self.topic.into(),
            what: format!("message {index}: {e}"),
        })
    }
}

impl BagReader {
    /// The bag at `path`: a rosbag2 folder with `metadata.yaml`, or an `.mcap` file. Its
    /// files are opened when read.
    pub fn open(path: &Path) -> Result<Self> {
        let io = |path: &Path, source| Ros2Error::Io {
            path: path.into(),
            source,
        };
        let files = if path.is_dir() {
            let meta = path.join("metadata.yaml");
            let text = std::fs::read_to_string(&meta).map_err(|e| io(&meta, e))?;
            let files = relative_file_paths(&text);
            if files.is_empty() {
                return Err(io(
                    &meta,
                    std::io::Error::other("no `relative_file_paths` listed"),
                ));
            }
            files.iter().map(|f| path.join(f)).collect()
        } else {
            vec![path.to_path_buf()]
        };
        for f in &files {
            std::fs::File::open(f).map_err(|e| io(f, e))?;
        }
        Ok(Self { files })
    }

    /// Every topic with its type and message count, in the order first seen.
    pub fn topics(&self) -> Result<Vec<TopicInfo>> {
        let mut out: Vec<TopicInfo> = Vec::new();
        self.for_each(|m| -> Result<()> {
            match out.iter_mut().find(|t| t.name == m.topic) {
                Some(t) => t.count += 1,
                None => out.push(TopicInfo {
                    name: m.topic.into(),
                    type_name: m.type_name.into(),
                    count: 1,
                }),
            }
            Ok(())
        })?;
        Ok(out)
    }

    /// The messages on `topic` with their log times (ns), in the files' order; an error
    /// names the topic if it is missing or of another type, or a message that does not
    /// decode.
    pub fn messages<M: Message>(&self, topic: &str) -> Result<Vec<(u64, M)>> {
        let mut out = Vec::new();
        self.for_each(|m| -> Result<()> {
            if m.topic == topic {
                out.push((m.log_time, m.decode::<M>(out.len())?));
            }
            Ok(())
        })?;
        if out.is_empty() {
            return Err(Ros2Error::Topic {
                topic: topic.into(),
                what: "not in the bag".into(),
            });
        }
        Ok(out)
    }

    /// Calls `f` with every message in the files' order, one at a time (each file read
    /// through a buffer, its chunks decompressed as they come); the first error `f` returns
    /// ends the reading and is returned, as is a bag's own (`E::from`).
    pub fn for_each<E: From<Ros2Error>>(
        &self,
        mut f: impl FnMut(&RawMessage<'_>) -> std::result::Result<(), E>,
    ) -> std::result::Result<(), E> {
        for path in &self.files {
            let mcap = |source| Ros2Error::Mcap {
                path: path.clone(),
                source,
            };
            let file = std::fs::File::open(path).map_err(|source| Ros2Error::Io {
                path: path.clone(),
                source,
            })?;
            let source = std::io::BufReader::with_capacity(1 << 20, file);
            for message in mcap::io::MessageReader::new(source) {
                let m = message.map_err(mcap)?;
                let raw = RawMessage {
                    topic: &m.channel.topic,
                    type_name: m.channel.schema.as_ref().map_or("", |s| s.name.as_str()),
                    encoding: &m.channel.message_encoding,
                    log_time: m.log_time,
                    data: &m.data,
                };
                f(&raw)?;
            }
        }
        Ok(())
    }
}

/// The files `metadata.yaml` lists under `relative_file_paths` (quotes removed).
fn relative_file_paths(yaml: &str) -> Vec<String> {
    let mut lines = yaml
        .lines()
        .skip_while(|l| l.trim() != "relative_file_paths:");
    lines.next();
    lines
        .map_while(|l| l.trim().strip_prefix("- "))
        .map(|f| f.trim().trim_matches(|c| c == '"' || c == '\'').to_string())
        .collect()
}

/// What a cloud's points were: read, and dropped for a coordinate that is not finite (a
/// scanner's missing beams).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CloudPoints {
    pub points: Vec<[f64; 3]>,
    pub dropped: usize,
}

/// The x, y, z of every point of `cloud` (float32 or float64 fields, little-endian), its
/// points with a NaN or infinite coordinate dropped and counted; an error names what the
/// cloud lacks (a field, its type, enough data).
pub fn cloud_points(cloud: &PointCloud2) -> std::result::Result<CloudPoints, String> {
    if cloud.is_bigendian {
        return Err("big-endian data: only little-endian clouds are read".into());
    }
    let mut fields = [(0usize, 0u8); 3];
    for (slot, name) in fields.iter_mut().zip(["x", "y", "z"]) {
        let f = cloud
            .fields
            .iter()
            .find(|f| f.name == name)
            .ok_or_else(|| format!("no field `{name}`"))?;
        if !matches!(f.datatype, PointField::FLOAT32 | PointField::FLOAT64) || f.count != 1 {
            return Err(format!(
                "field `{name}`: datatype {} x {}, not one float32 or float64",
                f.datatype, f.count
            ));
        }
        *slot = (f.offset as usize, f.datatype);
    }
    let step = cloud.point_step as usize;
    let size = |t: u8| if t == PointField::FLOAT32 { 4 } else { 8 };
    if fields.iter().any(|&(o, t)| o + size(t) > step) {
        return Err(format!(
            "point_step {step} is shorter than the x, y, z fields"
        ));
    }
    let (width, height) = (cloud.width as usize, cloud.height as usize);
    let row = cloud.row_step as usize;
    if row < width * step || cloud.data.len() < row * height {
        return Err(format!(
            "{} bytes of data for {height} rows of {width} points ({row} bytes a row)",
            cloud.data.len()
        ));
    }
    let mut out = CloudPoints::default();
    for r in 0..height {
        for c in 0..width {
            let at = r * row + c * step;
            let p = fields.map(|(o, t)| read_float(&cloud.data[at + o..], t));
            if p.iter().all(|v| v.is_finite()) {
                out.points.push(p);
            } else {
                out.dropped += 1;
            }
        }
    }
    Ok(out)
}

fn read_float(bytes: &[u8], datatype: u8) -> f64 {
    if datatype == PointField::FLOAT32 {
        f64::from(f32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]))
    } else {
        let mut b = [0u8; 8];
        b.copy_from_slice(&bytes[..8]);
        f64::from_le_bytes(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::BagWriter;
    use crate::msg::{Header, JointState, PointField};

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("scanservo-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// A cloud of float64 x, y, z among other fields, one point with a NaN: the others
    /// read back exactly, the NaN one dropped and counted.
    #[test]
    fn a_cloud_of_float64_fields_with_a_missing_beam_reads_back() {
        let field = |name: &str, offset, datatype| PointField {
            name: name.into(),
            offset,
            datatype,
            count: 1,
        };
        let points = [[0.1, -0.2, 0.3], [f64::NAN, 0.0, 0.0], [1e-3, 2e-3, -4e-3]];
        let mut data = Vec::new();
        for p in points {
            data.extend(7.5f32.to_le_bytes()); // intensity first
            data.extend([0u8; 4]);
            for c in p {
                data.extend(c.to_le_bytes());
            }
        }
        let cloud = PointCloud2 {
            header: Header::default(),
            height: 1,
            width: 3,
            fields: vec![
                field("intensity", 0, PointField::FLOAT32),
                field("x", 8, PointField::FLOAT64),
                field("y", 16, PointField::FLOAT64),
                field("z", 24, PointField::FLOAT64),
            ],
            is_bigendian: false,
            point_step: 32,
            row_step: 96,
            data,
            is_dense: false,
        };
        let got = cloud_points(&cloud).unwrap();
        assert_eq!(got.points, vec![points[0], points[2]]);
        assert_eq!(got.dropped, 1);
        let mut no_z = cloud.clone();
        no_z.fields.pop();
        assert_eq!(cloud_points(&no_z).unwrap_err(), "no field `z`");
        let mut short = cloud.clone();
        short.data.truncate(90);
        assert!(cloud_points(&short).unwrap_err().contains("90 bytes"));
        let mut ints = cloud.clone();
        ints.fields[1].datatype = 5;
        assert!(cloud_points(&ints).unwrap_err().contains("field `x`"));
        let big = PointCloud2 {
            is_bigendian: true,
            ..cloud
        };
        assert!(cloud_points(&big).unwrap_err().contains("big-endian"));
    }

    /// A bag written here reads back from its folder and from its bare MCAP file; a
    /// missing topic, a topic of another type and a truncated file are errors naming them.
    #[test]
    fn a_bag_reads_back_from_its_folder_or_its_file() {
        let dir = temp("read");
        let mut bag = BagWriter::create(&dir).unwrap();
        let joints = bag.topic::<JointState>("/joint_states").unwrap();
        let cloud = bag.topic::<PointCloud2>("/cloud").unwrap();
        for k in 0..4u32 {
            let m = JointState {
                position: vec![f64::from(k)],
                ..JointState::default()
            };
            bag.write(joints, u64::from(k) * 10, &m).unwrap();
        }
        let c = PointCloud2::xyz(Header::default(), [[1.0, 2.0, 3.0]]);
        bag.write(cloud, 15, &c).unwrap();
        let dir = bag.finish().unwrap();
        let file = dir.join(format!(
            "{}_0.mcap",
            dir.file_name().unwrap().to_string_lossy()
        ));
        for path in [&dir, &file] {
            let reader = BagReader::open(path).unwrap();
            let topics = reader.topics().unwrap();
            assert_eq!(topics.len(), 2);
            assert_eq!(
                (topics[0].name.as_str(), topics[0].count),
                ("/joint_states", 4)
            );
            let js = reader.messages::<JointState>("/joint_states").unwrap();
            let times: Vec<u64> = js.iter().map(|(t, _)| *t).collect();
            assert_eq!(times, vec![0, 10, 20, 30]);
            assert_eq!(js[3].1.position, vec![3.0]);
            let clouds = reader.messages::<PointCloud2>("/cloud").unwrap();
            assert_eq!(
                cloud_points(&clouds[0].1).unwrap().points,
                vec![[1.0, 2.0, 3.0]]
            );
            let e = reader
                .messages::<JointState>("/nothing")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("/nothing") && e.contains("not in the bag"),
                "{e}"
            );
            let e = reader
                .messages::<JointState>("/cloud")
                .unwrap_err()
                .to_string();
            assert!(e.contains("PointCloud2"), "{e}");
        }
        let bytes = std::fs::read(&file).unwrap();
        let cut = temp("cut").with_extension("mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let e = BagReader::open(&cut).and_then(|r| r.topics()).unwrap_err();
        assert!(e.to_string().contains(&*cut.to_string_lossy()), "{e}");
        assert_eq!(std::fs::read(&file).unwrap(), bytes);
        std::fs::remove_file(&cut).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
