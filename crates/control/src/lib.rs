//! Everything between "a path on the workpiece" and "seven motor torques every 125 µs"
//! (thesis chapter 4 and §3.3.2):
//!
//! - [`Path`]: C⁴ quintic spline through points and normals on the surface, arc-length
//!   parametrised, with the contact frame (4.1) and its derivatives;
//! - [`Trajectory`]: rest, constant speed, rest (4.3), smoothed by the filter (4.4)-(4.5),
//!   desired pose, twist and acceleration (4.6)-(4.8);
//! - [`DiscreteLti`]: zero-order hold of any continuous LTI system, used by every filter;
//! - [`PoseFilter`]: the seven second-order filters on the ICP pose (3.23)-(3.26);
//! - [`tool_output`], [`fuse`], [`Controller`]: stationary-tool kinematics (4.9)-(4.10),
//!   sensor fusion (4.14)-(4.17), inverse dynamics (4.12) with PD/PID (4.18, 4.23-4.24)
//!   and null-space control (4.28)-(4.29).
#![warn(missing_docs)]

mod controller;
mod error;
mod filter;
mod jet;
mod path;
mod spans;
mod trajectory;
mod zoh;

pub use controller::{
    ControlErrors, ControlLaw, Controller, ControllerParams, Gains, JointState, Setup, ToolOutput,
    fuse, orientation_error, tool_output, tool_output_at,
};
pub use error::{ControlError, Result};
pub use filter::{FilteredPose, PoseFilter, PoseFilterParams};
pub use jet::{Jet, Jet3};
pub use path::{Heading, Path, PathFrame};
pub use trajectory::{Desired, Stop, Trajectory, TrajectoryParams, linear_speed};
pub use zoh::DiscreteLti;
