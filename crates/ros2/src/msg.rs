//! The ROS 2 messages a line-scanner cell records, as serde structs whose field order is
//! the interface's (CDR has no field names), and their `ros2msg` definitions: the field
//! lines of the interface packages of ROS 2 Humble (`builtin_interfaces`, `std_msgs`,
//! `geometry_msgs`, `sensor_msgs`, `tf2_msgs`, `nav_msgs`; comments left out), each
//! followed by its dependencies as rosbag2 writes them into MCAP.

use serde::de::{self, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A message type: its name (`pkg/msg/Type`) and its fields.
pub trait Message: Serialize + for<'de> Deserialize<'de> {
    /// The type's name, e.g. `sensor_msgs/msg/PointCloud2`.
    const TYPE: &'static str;
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// The stamp of `seconds` (rounded to the nanosecond; negative times and those beyond
    /// 2038 saturate).
    pub fn from_seconds(seconds: f64) -> Self {
        Self::from_nanos(nanos_of(seconds))
    }

    /// The stamp of `nanos` nanoseconds since the epoch.
    pub fn from_nanos(nanos: u64) -> Self {
        let sec = (nanos / 1_000_000_000).min(i32::MAX as u64) as i32;
        Self {
            sec,
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch (0 before it).
    pub fn nanos(&self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }

    /// Seconds.
    pub fn seconds(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// Nanoseconds of `seconds`, rounded (0 for negative or NaN times).
pub fn nanos_of(seconds: f64) -> u64 {
    if seconds.is_nan() || seconds <= 0.0 {
        return 0;
    }
    (seconds * 1e9).round().min(u64::MAX as f64) as u64
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/PointField`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    pub datatype: u8,
    pub count: u32,
}

impl PointField {
    /// The `datatype` of a 32-bit float.
    pub const FLOAT32: u8 = 7;
    /// The `datatype` of a 64-bit float.
    pub const FLOAT64: u8 = 8;
}

/// `sensor_msgs/msg/PointCloud2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointCloud2 {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: Vec<u8>,
    pub is_dense: bool,
}

impl Message for PointCloud2 {
    const TYPE: &'static str = "sensor_msgs/msg/PointCloud2";
}

impl PointCloud2 {
    /// An unordered cloud of `points` (x, y, z float32, little-endian, in `header`'s
    /// frame), all of them valid.
    pub fn xyz(header: Header, points: impl IntoIterator<Item = [f32; 3]>) -> Self {
        let mut data = Vec::new();
        for c in points.into_iter().flatten() {
            data.extend_from_slice(&c.to_le_bytes());
        }
        Self::xyz_fields(header, data, PointField::FLOAT32, 4)
    }

    /// As [`Self::xyz`], the coordinates as float64 (24 bytes a point): a simulated
    /// profile's points to the bit.
    pub fn xyz64(header: Header, points: impl IntoIterator<Item = [f64; 3]>) -> Self {
        let mut data = Vec::new();
        for c in points.into_iter().flatten() {
            data.extend_from_slice(&c.to_le_bytes());
        }
        Self::xyz_fields(header, data, PointField::FLOAT64, 8)
    }

    fn xyz_fields(header: Header, data: Vec<u8>, datatype: u8, size: u32) -> Self {
        let step = 3 * size;
        let width = data.len() as u32 / step;
        let field = |name: &str, offset| PointField {
            name: name.into(),
            offset,
            datatype,
            count: 1,
        };
        Self {
            header,
            height: 1,
            width,
            fields: vec![field("x", 0), field("y", size), field("z", 2 * size)],
            is_bigendian: false,
            point_step: step,
            row_step: step * width,
            data,
            is_dense: true,
        }
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl Message for JointState {
    const TYPE: &'static str = "sensor_msgs/msg/JointState";
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: `child_frame_id`'s pose in `header.frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}

impl Message for TFMessage {
    const TYPE: &'static str = "tf2_msgs/msg/TFMessage";
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

impl Message for PoseStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PoseStamped";
}

/// `nav_msgs/msg/Path`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub header: Header,
    pub poses: Vec<PoseStamped>,
}

impl Message for Path {
    const TYPE: &'static str = "nav_msgs/msg/Path";
}

/// A row-major 6 x 6 covariance (x, y, z, then the rotations about x, y, z), a fixed-size
/// array in CDR (no length; serde's arrays stop at 32).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Self([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut t = serializer.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Entries;
        impl<'de> Visitor<'de> for Entries {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut out = [0.0; 36];
                for (i, v) in out.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(out))
            }
        }
        deserializer.deserialize_tuple(36, Entries)
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovarianceStamped {
    pub header: Header,
    pub pose: PoseWithCovariance,
}

impl Message for PoseWithCovarianceStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PoseWithCovarianceStamped";
}

/// The field lines of each type (Humble's interface files without their comments and
/// constants but PointField's), and the types they use.
const DEFINITIONS: &[(&str, &str, &[&str])] = &[
    (
        "builtin_interfaces/msg/Time",
        "int32 sec\nuint32 nanosec\n",
        &[],
    ),
    (
        "std_msgs/msg/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
        &["builtin_interfaces/msg/Time"],
    ),
    (
        "sensor_msgs/msg/PointField",
        "uint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 INT16   = 3\nuint8 UINT16  = 4\n\
         uint8 INT32   = 5\nuint8 UINT32  = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\n\
         string name\nuint32 offset\nuint8  datatype\nuint32 count\n",
        &[],
    ),
    (
        "sensor_msgs/msg/PointCloud2",
        "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\n\
         bool    is_bigendian\nuint32  point_step\nuint32  row_step\nuint8[] data\n\
         bool is_dense\n",
        &["std_msgs/msg/Header", "sensor_msgs/msg/PointField"],
    ),
    (
        "sensor_msgs/msg/JointState",
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
         float64[] effort\n",
        &["std_msgs/msg/Header"],
    ),
    (
        "geometry_msgs/msg/Vector3",
        "float64 x\nfloat64 y\nfloat64 z\n",
        &[],
    ),
    (
        "geometry_msgs/msg/Point",
        "float64 x\nfloat64 y\nfloat64 z\n",
        &[],
    ),
    (
        "geometry_msgs/msg/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        &[],
    ),
    (
        "geometry_msgs/msg/Transform",
        "Vector3 translation\nQuaternion rotation\n",
        &["geometry_msgs/msg/Vector3", "geometry_msgs/msg/Quaternion"],
    ),
    (
        "geometry_msgs/msg/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
        &["std_msgs/msg/Header", "geometry_msgs/msg/Transform"],
    ),
    (
        "tf2_msgs/msg/TFMessage",
        "geometry_msgs/TransformStamped[] transforms\n",
        &["geometry_msgs/msg/TransformStamped"],
    ),
    (
        "geometry_msgs/msg/Pose",
        "Point position\nQuaternion orientation\n",
        &["geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion"],
    ),
    (
        "geometry_msgs/msg/PoseStamped",
        "std_msgs/Header header\nPose pose\n",
        &["std_msgs/msg/Header", "geometry_msgs/msg/Pose"],
    ),
    (
        "nav_msgs/msg/Path",
        "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
        &["std_msgs/msg/Header", "geometry_msgs/msg/PoseStamped"],
    ),
    (
        "geometry_msgs/msg/PoseWithCovariance",
        "Pose pose\nfloat64[36] covariance\n",
        &["geometry_msgs/msg/Pose"],
    ),
    (
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "std_msgs/Header header\nPoseWithCovariance pose\n",
        &[
            "std_msgs/msg/Header",
            "geometry_msgs/msg/PoseWithCovariance",
        ],
    ),
];

/// The `ros2msg` schema of the type `name` (`pkg/msg/Type`): its field lines, then each
/// type it uses, directly or not, once, after a line of 80 `=` and `MSG: pkg/Type`; None
/// for a type not here.
pub fn definition(name: &str) -> Option<String> {
    let (_, fields, _) = DEFINITIONS.iter().find(|(n, ..)| *n == name)?;
    let mut used = Vec::new();
    collect(name, &mut used);
    let mut text = fields.to_string();
    for dep in used.iter().skip(1) {
        let (_, dep_fields, _) = DEFINITIONS.iter().find(|(n, ..)| n == dep)?;
        text.push_str(&"=".repeat(80));
        text.push_str("\nMSG: ");
        text.push_str(&dep.replacen("/msg/", "/", 1));
        text.push('\n');
        text.push_str(dep_fields);
    }
    Some(text)
}

/// `name` and every type it uses, depth first, each once.
fn collect(name: &str, out: &mut Vec<String>) {
    if out.iter().any(|n| n == name) {
        return;
    }
    out.push(name.to_string());
    if let Some((_, _, deps)) = DEFINITIONS.iter().find(|(n, ..)| *n == name) {
        for dep in *deps {
            collect(dep, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every message type has a definition, each type it uses is defined, and a type used
    /// twice (Header, Quaternion) is written once.
    #[test]
    fn every_definition_names_its_dependencies_once() {
        for name in [
            PointCloud2::TYPE,
            JointState::TYPE,
            TFMessage::TYPE,
            PoseStamped::TYPE,
            Path::TYPE,
            PoseWithCovarianceStamped::TYPE,
        ] {
            let text = definition(name).unwrap();
            for (_, _, deps) in DEFINITIONS.iter().filter(|(n, ..)| *n == name) {
                for dep in *deps {
                    let line = format!("\nMSG: {}\n", dep.replacen("/msg/", "/", 1));
                    assert_eq!(text.matches(&line).count(), 1, "{name}: {dep}");
                }
            }
        }
        let tf = definition(TFMessage::TYPE).unwrap();
        assert_eq!(tf.matches("MSG: ").count(), 6, "{tf}");
        assert!(definition("sensor_msgs/msg/Image").is_none());
    }

    /// Stamps: whole nanoseconds, both ways.
    #[test]
    fn stamps_are_nanoseconds() {
        let t = Time::from_seconds(12.345_678_901);
        assert_eq!((t.sec, t.nanosec), (12, 345_678_901));
        assert_eq!(t.nanos(), 12_345_678_901);
        assert_eq!(Time::from_seconds(-1.0), Time::default());
        assert_eq!(nanos_of(f64::NAN), 0);
    }
}
