//! [`CalibratingEstimator`]: the correction as a function of the configuration. It learns
//! the arm's kinematic error from the registrations along the course and predicts the
//! correction for the current joint readings, instead of filtering the last results.
//! With `compliance.prior` > 0 it also learns each joint's compliance: the joint yields by
//! cⱼ τⱼ from its reading, τⱼ its torque reading (what an elastic joint does, or what its
//! torque sensor's compensation leaves of it).
//!
//! The model: an error twist θᵢ = [ωᵢ; vᵢ] after the base (i = 0) and after every joint's
//! motion (i = 1..N), `X_θ(q) = E₀ Π (Pᵢ Mᵢ(qᵢ) Eᵢ) P_tip` with `Eᵢ = exp(θᵢ)`. Every static
//! geometric error of a serial chain is of this form (the thesis's (2.25) among them), most
//! of its 6 (N + 1) parameters are redundant or unobservable along one course; a Gaussian
//! prior keeps those at zero, so rank-deficient combinations never fail.
//!
//! The correction of the object pose (3.6) at q is `C(q; θ) = (X_θ O)⁻¹ (X_nom O)`, O the
//! object on the flange. A registration H of a profile captured at q measures C(q; θ_true),
//! with the information of the ICP's normal matrix (3.15) over the squared residual:
//! directions a profile constrains weakly count little, well-constrained ones at once.
//! Registrations of the same patch share a bias, so they are merged into keyframes (one
//! per correlation length of the course), each capped by a bias floor. θ̂ is the
//! Gauss-Newton solution over the prior and every keyframe, the window of recent closed
//! ones relinearised when the estimate has moved (a recursive filter that kept each
//! measurement's linearisation turned inconsistent: docs/estimation.md), the older ones
//! folded into one quadratic linearised at one point, so its cost does not grow with the
//! course. The estimate of every controller
//! period is C(q; θ̂) of that period's joint readings, so it does not lag the moving arm.
//!
//! Acquisition: until a registration locks on, profiles are registered with many
//! iterations, wide gates (a real arm may be 25 mm and 3° off) and starting hypotheses
//! around the best attempt so far; once locked, the scenario's ICP gates (3.21) apply to
//! the deviation from the prediction. docs/estimation.md has the measurements.
//!
//! The parts, one job each: `state` (the arm's error state and its chart), `chain` (the
//! object on the chain and its pose), `keyframe` (merged registrations), `fold` (the keyframes
//! that left the window), `pass` (a relinearisation spread over profiles), `relin` (their
//! buffers), `prior`,
//! `normal_equations` and `solve` (Gauss-Newton over the prior and the keyframes), `track`
//! (gating the tracked registrations, losing and confirming a lock), `acquire` (the
//! starting hypotheses), `slip` and `slipping` (measuring a slip of the workpiece), the
//! registrar that runs them per profile (`registrar`), and the output that predicts every
//! period's correction (`output`).

use nalgebra::Isometry3;
use scanservo_icp::IcpParams;
use scanservo_kinematics::{Kinematics, Model, Result as KinResult};

mod acquire;
mod chain;
mod fold;
mod keyframe;
mod lock;
mod normal_equations;
mod output;
mod params;
mod pass;
mod predict;
mod prior;
mod registrar;
mod relin;
mod slip;
mod slipping;
mod solve;
mod state;
#[cfg(test)]
mod tests;
mod track;
pub mod twist;

use crate::cell::Cell;
use crate::cost::Budget;
use crate::error::{EstimationError, Result};
use crate::estimator::{Estimator, Output, Registrar, Split, measure_at_once};
use crate::measurement::{Estimate, IcpRecord, JointTorques, ProfileMeasurement};
use output::CalibratedOutput;
pub use params::{
    AcquisitionParams, Calibration, CalibrationParams, ComplianceParams, KeyframeParams,
    OutputParams, PriorParams, SolveParams, TrackingParams,
};
pub use prior::identified_compliances;
pub use registrar::CalibrationUpdate;
use registrar::Calibrator;

/// The calibrating estimator; see the module documentation. Its halves ([`Split`]): the
/// calibration, which registers the profiles and solves for θ̂, and the output, which
/// predicts the correction for every period's joint readings from the θ̂ of the updates
/// applied by then.
pub struct CalibratingEstimator {
    registrar: Calibrator,
    output: CalibratedOutput,
    /// The update of [`Estimator::measure`], applied at once.
    update: CalibrationUpdate,
}

/// The tracking ICP the calibrating estimator is made for, on top of `base` (the `precision`
/// and `realistic` presets' `icp`): exact correspondences (RePzE), no prior toward the
/// prediction (it would bias each registration), the (3.21) gates (2 mm, 0.05 rad) on the
/// deviation from the prediction, and one iteration from the prediction: it is within
/// micrometres, so the correspondences there are the answer's and the step's error is of
/// second order (more iterations gave the same errors at 2-3x the cost; the acquisition
/// has its own, [`AcquisitionParams`]).
pub fn tracking_icp(base: &IcpParams) -> IcpParams {
    IcpParams {
        variant: scanservo_icp::Variant::RefinedPointToPlane,
        prior: 0.0,
        max_iterations: 1,
        min_step_translation: 1e-7,
        min_step_rotation: 1e-6,
        max_translation: 2e-3,
        max_rotation: 0.05,
        ..*base
    }
}

impl CalibratingEstimator {
    /// The estimator of `cell` with the tracking ICP `icp` (the acquisition's is derived
    /// from it and `params`), starting from the calibration `start` of an earlier run (its
    /// twists and compliances the prior's mean, its information the prior's) or, without
    /// one, from the nominal model. Errors name the setting or what does not fit the arm.
    pub fn new(
        cell: &Cell,
        icp: IcpParams,
        params: CalibrationParams,
        start: Option<&Calibration>,
    ) -> Result<Self> {
        params.validate()?;
        if cell.nominal.frames().get(cell.flange).is_none() {
            return Err(EstimationError::Config(format!(
                "the workpiece's frame {} is not a frame of the arm",
                cell.flange
            )));
        }
        if let Some(c) = start {
            let compliances = identified_compliances(&params, &cell.nominal, cell.flange);
            c.check(cell.nominal.nq() + 1, compliances)?;
        }
        let registrar = Calibrator::new(cell, icp, params, start);
        let output = CalibratedOutput::new(&registrar, cell.nominal.clone());
        let update = output.new_update();
        Ok(Self {
            registrar,
            output,
            update,
        })
    }

    /// Bounds each profile's work by `budget` (unbounded otherwise): an acquisition attempt
    /// that does not fit goes on with the next profile. Its prices are the records'
    /// `cost_us`. The error names a setting out of range.
    pub fn set_budget(&mut self, budget: Budget) -> Result<()> {
        budget.validate()?;
        self.registrar.budget = budget;
        Ok(())
    }

    /// When the estimate locked on (s), if it has.
    pub fn locked_at(&self) -> Option<f64> {
        self.registrar.locked_at
    }

    /// The keyframes closed so far, and of them those folded (beyond the window,
    /// `keyframes.window`).
    pub fn keyframes(&self) -> (usize, usize) {
        let k = &self.registrar.keyframes;
        (k.len(), k.folded)
    }

    /// The identified error twists [ω; v] (rad, m), one per joint and one for the base
    /// (first), and their standard deviations (the prior's where the course says nothing).
    pub fn identified(&self) -> (Vec<[f64; 6]>, Vec<[f64; 6]>) {
        self.registrar.identified()
    }

    /// The identified joint compliances (rad/Nm or m/N; none unless `compliance.prior` >
    /// 0) and their standard deviations.
    pub fn compliance(&self) -> (Vec<f64>, Vec<f64>) {
        let c0 = 6 * self.registrar.state.errors.len();
        let sd = self.registrar.sd();
        let n = self.registrar.predictor.joint_twists.len();
        (
            self.registrar.state.compliance.clone(),
            sd.rows(c0, n).iter().copied().collect(),
        )
    }

    /// The bodies from the base up to the one that holds the workpiece: the error twists
    /// after the base's that move it ([`Self::identified`] has one per joint).
    pub fn bodies(&self) -> usize {
        self.registrar.predictor.chain.bodies
    }

    /// What it learnt, to start a later run from (`[estimator] start_from`).
    pub fn calibration(&self) -> Calibration {
        self.registrar.calibration()
    }

    /// The correction C(q; θ̂) the identified errors give for the nominal kinematics
    /// `nominal` of joint readings q, without the joints' deflections: the identified
    /// geometry alone, what a later run starts from.
    pub fn geometric_correction(&self, nominal: &Kinematics<'_>) -> KinResult<Isometry3<f64>> {
        self.registrar
            .predictor
            .chain
            .correction(&self.registrar.state.errors, nominal)
    }

    /// The correction C(q, τ; θ̂) the registrar predicts for the nominal kinematics
    /// `nominal` of joint readings q and the torque readings `torques` (one per joint, at
    /// least one per identified compliance): the identified errors with each identified
    /// joint deflected by its compliance.
    pub fn correction_at(
        &mut self,
        nominal: &Kinematics<'_>,
        torques: &[f64],
    ) -> Result<Isometry3<f64>> {
        self.registrar.predict_now(nominal, torques)
    }
}

impl Split for CalibratingEstimator {
    type Update = CalibrationUpdate;

    fn halves(
        &mut self,
    ) -> (
        &mut dyn Registrar<CalibrationUpdate>,
        &mut dyn Output<CalibrationUpdate>,
    ) {
        (&mut self.registrar, &mut self.output)
    }
}

impl Estimator for CalibratingEstimator {
    fn measure(&mut self, m: &ProfileMeasurement<'_>) -> Result<IcpRecord> {
        measure_at_once(&mut self.registrar, &mut self.output, &mut self.update, m)
    }

    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>, torques: JointTorques<'_>) -> Estimate {
        self.output.tick(time, nominal, torques)
    }

    fn calibrated_model(&self) -> Option<&Model> {
        self.output.calibrated_model()
    }
}
