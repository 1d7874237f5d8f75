//! Errors of the estimation crate.

use scanservo_icp::IcpError;
use scanservo_kinematics::KinematicsError;
use thiserror::Error;

/// What an estimator cannot do with its settings or its input.
#[derive(Debug, Clone, Error)]
#[non_exhaustive]
pub enum EstimationError {
    /// A setting or a calibration file is invalid; the message names the key or the file.
    #[error("config: {0}")]
    Config(String),
    /// The registration of the profile captured at `time` refused its input (a point or
    /// the sensor origin not finite, a parameter out of range).
    #[error("run failed at t = {time:.4} s: {source}")]
    Registration {
        /// Capture time of the profile (s).
        time: f64,
        /// The ICP's error.
        #[source]
        source: IcpError,
    },
    /// The nominal kinematics of the profile captured at `time` could not be evaluated (a
    /// joint reading not finite, a frame of another model).
    #[error("run failed at t = {time:.4} s: {source}")]
    Kinematics {
        /// Capture time of the profile (s).
        time: f64,
        /// The kinematics' error.
        #[source]
        source: KinematicsError,
    },
    /// The profile captured at `time` came with fewer joint torque readings than the
    /// estimator identifies compliances (one per joint up to the flange).
    #[error(
        "run failed at t = {time:.4} s: {got} joint torque readings, the estimator needs \
         {expected} (one per joint up to the flange)"
    )]
    JointTorques {
        /// Capture time of the profile (s).
        time: f64,
        /// Readings given.
        got: usize,
        /// Readings needed.
        expected: usize,
    },
    /// The calibration's normal matrix lost its positive definiteness in the solve after
    /// the profile captured at `time` (its prior keeps it definite: a non-finite input got
    /// through).
    #[error(
        "run failed at t = {time:.4} s: the calibration's information matrix is not positive \
         definite"
    )]
    NotPositiveDefinite {
        /// Capture time of the profile (s).
        time: f64,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, EstimationError>;
