//! What an estimator is given (a profile with the joint readings of its capture, the joint
//! torques of a period) and what it gives back (the correction, a registration's record,
//! its events).

use nalgebra::{Isometry3, Matrix6, Point3};
use scanservo_control::FilteredPose;
use scanservo_icp::{Registration, Status};
use scanservo_kinematics::Kinematics;
use scanservo_scanner::Profile;
use serde::{Deserialize, Serialize};

use crate::cost::{CostModel, Work};

/// A profile as the estimator gets it: what a cell knows at its capture.
#[derive(Clone, Copy)]
pub struct ProfileMeasurement<'a> {
    /// Capture time (s).
    pub time: f64,
    /// The scanner's frame counter: one more for every profile the sensor takes, so the
    /// profiles it never delivered (a dropout) are a gap in it.
    pub frame: u64,
    /// Profiles the sensor delivered since the last one given to the estimator that were
    /// not given to it (a registrar still busy with an earlier one): a gap in `frame` they
    /// explain is no dropout.
    pub skipped: u64,
    /// The profile, in the sensor frame S.
    pub profile: &'a Profile,
    /// Pose of S in the nominal object frame O at the capture time (from the nominal
    /// kinematics and the joint readings then): the profile in O is `iso_o_s * p` (3.22).
    pub iso_o_s: Isometry3<f64>,
    /// The nominal model's forward kinematics of the joint readings at the capture time
    /// (body poses in the robot base B), for estimators that model the correction as a
    /// function of the configuration.
    pub nominal: &'a Kinematics<'a>,
    /// The joint torque readings then (N m or N; the torque sensors', with rigid joints the
    /// torques commanded), for estimators that model the joints' compliance.
    pub joint_torques: &'a [f64],
}

impl ProfileMeasurement<'_> {
    /// The profile's valid points in the nominal object frame (3.22), into `out` (cleared
    /// first; no allocation once it has the capacity).
    pub fn points_in_o(&self, out: &mut Vec<Point3<f64>>) {
        out.clear();
        out.extend(self.profile.valid_points().map(|p| self.iso_o_s * p));
    }

    /// Profiles the sensor took since the frame `last` that never reached the registrar
    /// (neither given to it nor [`Self::skipped`]): a dropout if any.
    pub fn missing_since(&self, last: u64) -> u64 {
        self.frame
            .saturating_sub(last)
            .saturating_sub(1)
            .saturating_sub(self.skipped)
    }
}

/// The joint torques a controller period knows (N m, N for a prismatic joint).
#[derive(Clone, Copy, Debug)]
pub struct JointTorques<'a> {
    /// The readings now (as [`ProfileMeasurement::joint_torques`]).
    pub measured: &'a [f64],
    /// The torques the loop expects from its model along the desired motion (the
    /// controller's inverse dynamics without feedback, plus forces it feeds forward) as of
    /// its last step, where it has them: they lead the readings and carry none of the
    /// arm's vibration.
    pub expected: Option<&'a [f64]>,
}

/// What an estimator gives the controller every period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The correction H̄_icp (maps the nominal object frame onto the measured one, 3.6) and
    /// its rates (3.25).
    pub correction: FilteredPose,
    /// Its covariance: translation (m², rows 0-2) then rotation (rad², rows 3-5), a left
    /// twist of the correction in O; where the estimator has one.
    pub covariance: Option<Matrix6<f64>>,
    /// For an estimator with a calibrated model ([`crate::Output::calibrated_model`]): the
    /// part of `correction` on top of that model's object frame (`correction` = residual ·
    /// C(q; θ̂)), which the controller fuses with the calibrated model's output. None: the
    /// controller fuses `correction` with the nominal model's.
    pub residual: Option<FilteredPose>,
}

/// What an estimator made of a profile, where it changed its state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EstimatorEvent {
    /// The estimator locked on (a first lock, or again after a loss).
    LockedOn,
    /// The estimator lost its lock: this many registrations in a row were not used.
    LockLost {
        /// Of them, not fitting the prediction (beyond their covariance, or their RMS).
        rejected: usize,
        /// Of them, without an estimate (too few points, gates (3.21), degenerate).
        failed: usize,
    },
    /// The estimator found the workpiece far from its prediction after a lock held: it
    /// moved in its holder. Its mounting moves by what it measured; what it knows of the
    /// arm stays.
    SlipDetected,
}

/// What a registration was for: the estimator's state when the profile came.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RegistrationMode {
    /// Finding the workpiece (the calibrating estimator's lock-on and re-locking).
    Acquisition,
    /// Following it from the prediction (every registration of the thesis's estimator).
    #[default]
    Tracking,
    /// Measuring a slip of the workpiece in its holder, and refining that measurement
    /// while tracking resumes.
    Slip,
}

/// One registration of a profile.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct IcpRecord {
    /// Capture time of the profile (s).
    pub time_s: f64,
    /// Valid points of the profile.
    pub points: usize,
    /// ICP iterations.
    pub iterations: usize,
    /// RMS residual of the registration's last correspondences (m; NaN without any).
    pub rms_m: f64,
    /// How the registration ended (serialised as its name, e.g. `converged`).
    pub status: Status,
    /// Compute time of the registration (µs, wall clock).
    pub latency_us: f64,
    /// The estimator used the result (false: no estimate, or rejected against its
    /// prediction).
    pub accepted: bool,
    /// What the estimator made of it, where that changed its state.
    pub event: Option<EstimatorEvent>,
    /// What the registration was for (serialised as its name, e.g. `tracking`).
    #[serde(default)]
    pub mode: RegistrationMode,
    /// The work it did.
    #[serde(default)]
    pub work: Work,
    /// Its compute time as the estimator's cost model prices its work (µs; the scheduler's
    /// with `[loop] icp_compute = "modelled"`).
    #[serde(default)]
    pub cost_us: f64,
}

impl IcpRecord {
    /// The record of the registration `reg` for `mode` of a profile captured at `time` with
    /// `points` valid points, computed in `compute_s` (s).
    pub fn of(
        time: f64,
        points: usize,
        reg: &Registration,
        compute_s: f64,
        accepted: bool,
        event: Option<EstimatorEvent>,
        mode: RegistrationMode,
    ) -> Self {
        Self {
            time_s: time,
            points,
            iterations: reg.iterations,
            rms_m: reg.rms,
            status: reg.status,
            latency_us: compute_s * 1e6,
            accepted,
            event,
            mode,
            work: Work::default(),
            cost_us: 0.0,
        }
    }

    /// The record with the work it did and that work's price under `cost`.
    pub fn priced(self, work: Work, cost: &CostModel) -> Self {
        Self {
            work,
            cost_us: cost.cost_us(&work),
            ..self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use scanservo_kinematics::{Data, Model, forward_kinematics};

    /// A gap in the frame counter is a dropout only beyond the profiles a busy registrar
    /// skipped: the next frame, none; three frames on, two missing; the same two skipped by
    /// a busy registrar, none; a dropout that began while it was busy still is one.
    #[test]
    fn a_gap_the_skipped_profiles_explain_is_no_dropout() {
        let model = Model::iiwa14();
        let mut data = Data::new(&model);
        let fk = forward_kinematics(&model, &mut data, &[0.0; 7]).unwrap();
        let profile = Profile::default();
        let at = |frame: u64, skipped: u64| ProfileMeasurement {
            time: 0.0,
            frame,
            skipped,
            profile: &profile,
            iso_o_s: Isometry3::identity(),
            nominal: &fk,
            joint_torques: &[0.0; 7],
        };
        assert_eq!(at(11, 0).missing_since(10), 0);
        assert_eq!(at(13, 0).missing_since(10), 2);
        assert_eq!(at(13, 2).missing_since(10), 0);
        assert_eq!(at(40, 2).missing_since(10), 27);
        // A counter that did not move (or went back) misses nothing.
        assert_eq!(at(10, 0).missing_since(10), 0);
        assert_eq!(at(5, 0).missing_since(10), 0);
    }
}
