//! ROS 2 bags for scanservo: the messages of a line-scanner cell ([`msg`]), their CDR
//! ([`cdr`]), rosbag2's MCAP layout ([`bag`]) and reading bags back ([`read`]). Knows
//! nothing of the simulation.

pub mod bag;
pub mod cdr;
pub mod error;
pub mod msg;
pub mod read;

pub use bag::{BagWriter, TopicId};
pub use error::{Result, Ros2Error};
pub use read::{BagReader, CloudPoints, RawMessage, TopicInfo, cloud_points};
