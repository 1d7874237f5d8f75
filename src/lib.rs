//! scanservo: absolutely accurate path following with a stationary 2D laser line scanner,
//! model-based ICP and task-space control of a KUKA LBR iiwa 14 R820.
//!
//! This facade re-exports the workspace crates:
//! [`kinematics`] (robot model and dynamics), [`mesh`] (the triangle mesh scanner and ICP
//! share, its loaders and the generated workpiece), [`scanner`] (the line scanner),
//! [`icp`] (model-based registration), [`control`] (path, trajectory, filter, controller),
//! [`estimation`] (the pose estimators, on their own: no simulation inside)
//! [`sim`] (studies and the closed loop) and [`ros2`] (ROS 2 messages, CDR and rosbag2
//! bags in MCAP).
#![warn(missing_docs)]

pub use scanservo_control as control;
pub use scanservo_estimation as estimation;
pub use scanservo_icp as icp;
pub use scanservo_kinematics as kinematics;
pub use scanservo_mesh as mesh;
pub use scanservo_ros2 as ros2;
pub use scanservo_scanner as scanner;
pub use scanservo_sim as sim;

// The Rust examples of the README and the docs compile as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeExamples;

#[cfg(doctest)]
#[doc = include_str!("../docs/icp.md")]
struct IcpDocExamples;
