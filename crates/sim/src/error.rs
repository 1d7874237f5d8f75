//! Errors of the simulation crate.

use thiserror::Error;

/// What can stop a run.
#[derive(Debug, Clone, Error)]
#[non_exhaustive]
pub enum SimError {
    /// The scenario is invalid; the message names the key.
    #[error("config: {0}")]
    Config(String),
    /// Building the scene failed (mesh, URDF, path, IK) without an error of a part to name.
    #[error("setup: {0}")]
    Setup(String),
    /// A part of the run could not be built or evaluated (`part` names it: the URDF, the
    /// workpiece file, the course, the controller, ...); `source` is the part's own error.
    #[error("setup: {source}")]
    Part {
        /// What was being built.
        part: &'static str,
        /// The part's error.
        #[source]
        source: std::sync::Arc<dyn std::error::Error + Send + Sync>,
    },
    /// The run failed at a time; the records up to then are kept.
    #[error("run failed at t = {time:.4} s: {reason}")]
    Failed {
        /// Simulated time (s).
        time: f64,
        /// What happened.
        reason: String,
    },
    /// Interrupted by the caller.
    #[error("interrupted at t = {0:.3} s")]
    Interrupted(f64),
    /// A quantity of the loop became NaN or infinite (the plant's joint state, the
    /// controller's torque or one of its matrices).
    #[error("run failed at t = {time:.4} s: {what} is not finite")]
    NonFinite {
        /// Simulated time (s).
        time: f64,
        /// What is not finite.
        what: String,
    },
    /// A joint of the plant left its range.
    #[error("run failed at t = {time:.4} s: joint {joint} left its limits: {position:.3} rad")]
    JointLimit {
        /// Simulated time (s).
        time: f64,
        /// The joint, counted from 1 at the base.
        joint: usize,
        /// Its position (rad, or m for a prismatic joint).
        position: f64,
    },
    /// The control error exceeded 100 mm: the controller no longer follows the path.
    #[error(
        "run failed at t = {time:.4} s: the controller diverged: control error {control_error_mm:.1} mm"
    )]
    Diverged {
        /// Simulated time (s).
        time: f64,
        /// The control error then (mm).
        control_error_mm: f64,
    },
    /// The estimator refused its settings or its input (the registration of a profile, the
    /// nominal kinematics of its readings, the calibration's solve).
    #[error(transparent)]
    Estimation(#[from] scanservo_estimation::EstimationError),
    /// A recording (a ROS 2 bag) does not hold what it should: a missing topic, a message
    /// of another type or that does not decode, a truncated file, readings that do not
    /// fit the cell. The message names the topic or message.
    #[error("ROS 2 bag: {0}")]
    Bag(String),
    /// Writing output failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What happened.
        message: String,
    },
}

/// A bag's error: its file unreadable is an I/O error, anything else its content's
/// ([`SimError::Bag`]).
impl From<scanservo_ros2::Ros2Error> for SimError {
    fn from(e: scanservo_ros2::Ros2Error) -> Self {
        match e {
            scanservo_ros2::Ros2Error::Io { .. } => SimError::Io {
                path: "ROS 2 bag".into(),
                message: e.to_string(),
            },
            _ => SimError::Bag(e.to_string()),
        }
    }
}

impl SimError {
    /// The error of the part that failed ([`SimError::Part`]), to downcast to its own type
    /// (`KinematicsError`, `MeshError`, ...).
    pub fn part_cause(&self) -> Option<&(dyn std::error::Error + Send + Sync + 'static)> {
        match self {
            SimError::Part { source, .. } => Some(&**source),
            _ => None,
        }
    }

    /// `map_err` of a part's error: a [`SimError::Part`] named `part`, its cause kept.
    pub(crate) fn part<E: std::error::Error + Send + Sync + 'static>(
        part: &'static str,
    ) -> impl FnOnce(E) -> SimError {
        move |e| SimError::Part {
            part,
            source: std::sync::Arc::new(e),
        }
    }
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, SimError>;

/// A part's error at simulated `time`.
pub(crate) fn fail(time: f64, e: impl std::fmt::Display) -> SimError {
    SimError::Failed {
        time,
        reason: e.to_string(),
    }
}
