//! Pose estimators of scanservo: from a stationary line scanner's profiles of the workpiece
//! a robot carries, and the robot's joint readings, to the correction `H̄_icp` of the
//! nominal object pose that the controller fuses (thesis (3.6), (4.14)-(4.17)).
//!
//! - [`Estimator`]: a profile in ([`ProfileMeasurement`]: capture time, frame counter, the
//!   profile in S, the nominal pose of S in O, the nominal kinematics of the joint readings,
//!   the joint torques), an [`Estimate`] out every controller period; [`Split`] is the same
//!   estimator in two halves ([`Registrar`], [`Output`]) for a caller that registers on
//!   another thread or delays each result by a latency;
//! - [`FilteringEstimator`]: the thesis's (a warm-started ICP per profile (3.27)-(3.28), the
//!   pose filter (3.23)-(3.26));
//! - [`CalibratingEstimator`]: learns the arm's kinematic error (and, optionally, its joints'
//!   compliances) online and predicts the correction from the joint readings
//!   ([`calibrating`]).
//!
//! An estimator is built from what a real cell has ([`Cell`]: the nominal model, where the
//! workpiece sits on the flange, its mesh) and its settings; [`CellFeed`] gives it a
//! cell's raw readings (a profile's points in S, the joint readings). Nothing here knows a
//! simulation or the truth: the same code runs in the simulated loop, on recorded data and
//! from Python.
#![warn(missing_docs)]

pub mod calibrating;
mod cell;
mod cost;
mod error;
mod estimator;
mod feed;
mod filtering;
mod measurement;

pub use calibrating::{CalibratingEstimator, Calibration, CalibrationParams, CalibrationUpdate};
pub use cell::Cell;
pub use cost::{Budget, CostModel, Work};
pub use error::{EstimationError, Result};
pub use estimator::{Estimator, Output, Registrar, Split};
pub use feed::{CellFeed, FedEstimate, JointReadings};
pub use filtering::{FilteredOutput, FilteringEstimator, WarmStartedIcp};
pub use measurement::{
    Estimate, EstimatorEvent, IcpRecord, JointTorques, ProfileMeasurement, RegistrationMode,
};
