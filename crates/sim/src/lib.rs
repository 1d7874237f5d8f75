//! The scanservo simulation layer: the thesis's studies on top of the scanner and ICP
//! crates. [`icp_study`] is §3.4 (Tables 3.4 and 3.5).
#![warn(missing_docs)]

pub mod study;

pub use study::{icp_study, sensor_poses, IcpStudy, IcpStudyConfig, IcpStudyRow};
