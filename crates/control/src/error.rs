//! Errors of the control crate.

use thiserror::Error;

/// What can go wrong building or running the control chain.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ControlError {
    /// The path could not be built.
    #[error("path: {0}")]
    Path(String),
    /// A parameter outside its range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Name.
        name: &'static str,
        /// Value.
        value: f64,
        /// Valid range.
        reason: &'static str,
    },
    /// The robot model has another number of joints than the controller.
    #[error("the controller is for {expected} joints, the model has {got}")]
    JointCount {
        /// The model's joints.
        got: usize,
        /// The controller's.
        expected: usize,
    },
    /// An error of the kinematics crate.
    #[error(transparent)]
    Kinematics(#[from] scanservo_kinematics::KinematicsError),
    /// A non-finite input or result.
    #[error("{0} is not finite")]
    NonFinite(&'static str),
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, ControlError>;
