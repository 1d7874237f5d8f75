//! ROS 2 bags for scanservo: the messages of a line-scanner cell ([`msg`]), their CDR
//! ([`cdr`]), and rosbag2's MCAP layout ([`bag`]). Knows nothing of the simulation.

pub mod bag;
pub mod cdr;
pub mod error;
pub mod msg;

pub use bag::{BagWriter, TopicId};
pub use error::{Result, Ros2Error};
