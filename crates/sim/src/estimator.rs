//! Pose estimation: from the scanner's profiles to the correction `H̄_icp` of the nominal
//! object pose that the controller fuses (4.14)-(4.17). [`Estimator`] is what the loop
//! needs of any estimator; [`ThesisEstimator`] is the thesis's: a warm-started ICP per
//! profile (3.27)-(3.28), its result taking effect after the latency, and the pose filter
//! (3.23)-(3.26).

use std::time::Instant;

use nalgebra::{Isometry3, Matrix6, Point3};
use scanservo_control::{FilteredPose, PoseFilter, PoseFilterParams};
use scanservo_icp::{IcpParams, Status, Target, Workspace, register};
use scanservo_kinematics::{Kinematics, Model};
use scanservo_scanner::Profile;
use serde::{Deserialize, Serialize};

use crate::calibration::{Calibration, CalibrationReport};
use crate::error::Result;
use crate::recorder::Recording;
use crate::sim::{Scene, fail};

/// A profile as the estimator gets it.
#[derive(Clone, Copy)]
pub struct ProfileMeasurement<'a> {
    /// Capture time (s).
    pub time: f64,
    /// The profile, in the sensor frame S.
    pub profile: &'a Profile,
    /// Pose of S in the nominal object frame O at the capture time (from the nominal
    /// kinematics and the joint readings then): the profile in O is `iso_o_s * p` (3.22).
    pub iso_o_s: Isometry3<f64>,
    /// The nominal model's forward kinematics of the joint readings at the capture time
    /// (body poses in the robot base B), for estimators that model the correction as a
    /// function of the configuration.
    pub nominal: &'a Kinematics<'a>,
}

impl ProfileMeasurement<'_> {
    /// The profile's valid points in the nominal object frame (3.22), into `out` (cleared
    /// first; no allocation once it has the capacity).
    pub fn points_in_o(&self, out: &mut Vec<Point3<f64>>) {
        out.clear();
        out.extend(self.profile.valid_points().map(|p| self.iso_o_s * p));
    }
}

/// What an estimator gives the controller every period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The correction H̄_icp (maps the nominal object frame onto the measured one, 3.6) and
    /// its rates (3.25).
    pub correction: FilteredPose,
    /// Its covariance (translation m², rotation rad², in O), where the estimator has one.
    pub covariance: Option<Matrix6<f64>>,
    /// For an estimator with a calibrated model ([`Estimator::calibrated_model`]): the part
    /// of `correction` on top of that model's object frame (`correction` = residual ·
    /// C(q; θ̂)), which the controller fuses with the calibrated model's output. None: the
    /// controller fuses `correction` with the nominal model's.
    pub residual: Option<FilteredPose>,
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
    /// How the registration ended (serialised as its name, e.g. `converged`).
    pub status: Status,
    /// Compute time of the registration (µs, wall clock).
    pub latency_us: f64,
}

/// A pose estimator in the loop of Fig. 5.1.
pub trait Estimator {
    /// A profile was taken: register it (or queue it) and say how that went.
    fn measure(&mut self, measurement: &ProfileMeasurement<'_>) -> Result<IcpRecord>;
    /// One controller period starting at `time` (after any `measure` of the same time), with
    /// the nominal forward kinematics of the joint readings now: the correction to use now.
    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>) -> Estimate;
    /// The model the controller should use (kinematics and dynamics) with
    /// [`Estimate::residual`], once the estimator has one (a calibrating estimator's: the
    /// nominal model with the identified errors): its Jacobian and J̇ q̇ then include how
    /// the correction changes with q, which fusing a correction as an exogenous pose
    /// (4.14)-(4.17) leaves out.
    fn calibrated_model(&self) -> Option<&Model> {
        None
    }
    /// After the run, with its recorded samples: what a calibrating estimator learnt, its
    /// report and the calibration to start a later run from. None for estimators that learn
    /// nothing.
    fn finish(
        &mut self,
        _scene: &Scene,
        _recording: &Recording,
    ) -> Result<Option<(CalibrationReport, Calibration)>> {
        Ok(None)
    }
}

/// The thesis's estimator: ApPzE (or any variant) warm-started from the last result, the
/// result held back by the latency, and the second-order pose filter of Table 3.2.
pub struct ThesisEstimator<'s> {
    target: &'s Target,
    icp: IcpParams,
    filter_params: PoseFilterParams,
    /// Fixed delay of a result (s).
    latency: f64,
    /// Whether the registration's own compute time adds to the delay.
    latency_measured: bool,
    ws: Workspace,
    points: Vec<Point3<f64>>,
    /// The warm start (3.27): the last registration with an estimate.
    h_icp: Isometry3<f64>,
    /// A result and when it takes effect.
    pending: Option<(f64, Isometry3<f64>)>,
    filter: PoseFilter,
    filter_started: bool,
}

impl<'s> ThesisEstimator<'s> {
    /// The estimator of `scene`'s scenario (its `icp`, `filter` and latency settings).
    pub fn new(scene: &'s Scene) -> Self {
        let s = &scene.scenario;
        Self {
            target: &scene.target,
            icp: s.icp,
            filter_params: s.filter,
            latency: s.run.icp_latency,
            latency_measured: s.run.icp_latency_measured,
            ws: Workspace::with_capacity(s.scanner.beams),
            points: Vec::with_capacity(s.scanner.beams),
            h_icp: Isometry3::identity(),
            pending: None,
            filter: PoseFilter::new(&s.filter, &Isometry3::identity()),
            filter_started: false,
        }
    }

    /// (3.23d): the filter starts at rest at its first input; later inputs are steps.
    fn apply(&mut self, pose: &Isometry3<f64>) {
        if self.filter_started {
            self.filter.set_input(pose);
        } else {
            self.filter = PoseFilter::new(&self.filter_params, pose);
            self.filter_started = true;
        }
    }
}

impl Estimator for ThesisEstimator<'_> {
    fn measure(&mut self, m: &ProfileMeasurement<'_>) -> Result<IcpRecord> {
        m.points_in_o(&mut self.points);
        let started = Instant::now();
        let reg = register(
            self.target,
            &self.points,
            &self.h_icp,
            &self.icp,
            &mut self.ws,
        )
        .map_err(|e| fail(m.time, e))?;
        let latency_us = started.elapsed().as_secs_f64() * 1e6;
        if reg.status.has_estimate() {
            self.h_icp = reg.transform;
            // A result still waiting (latency longer than the scan period) goes in first.
            if let Some((_, older)) = self.pending.take() {
                self.apply(&older);
            }
            let measured = if self.latency_measured {
                latency_us * 1e-6
            } else {
                0.0
            };
            self.pending = Some((m.time + self.latency + measured, reg.transform));
        }
        Ok(IcpRecord {
            time_s: m.time,
            points: self.points.len(),
            iterations: reg.iterations,
            status: reg.status,
            latency_us,
        })
    }

    fn tick(&mut self, time: f64, _nominal: &Kinematics<'_>) -> Estimate {
        if let Some((when, pose)) = self.pending
            && time >= when
        {
            self.apply(&pose);
            self.pending = None;
        }
        self.filter.step();
        Estimate {
            correction: self.filter.output(),
            covariance: None,
            residual: None,
        }
    }
}
