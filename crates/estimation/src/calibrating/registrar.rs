//! The calibration half of the estimator ([`Calibrator`]): per profile, the registration
//! in the mode the lock is in (acquiring, tracking, measuring a slip), the keyframes and
//! the solve for θ̂; what it changed goes to the output in a [`CalibrationUpdate`].

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Cholesky, DMatrix, DVector, Isometry3, Matrix6, Matrix6xX, Point3, Vector6};
use scanservo_icp::{IcpParams, Target, Workspace};
use scanservo_kinematics::{Kinematics, Model, Result as KinResult, to_isometry};

use super::chain::ObjectChain;
use super::keyframe::KeyframeStore;
use super::lock::{Acquisition, GridRank, Mode, RECONVERGE_ITERATIONS};
use super::params::{Calibration, CalibrationParams};
use super::predict::Predictor;
use super::prior::{default_prior, identified_compliances, slip_prior_info};
use super::relin::{Folded, Pass};
use super::state::{ArmState, joint_twists};
use super::twist::{transform_of, twist_of};
use crate::cell::Cell;
use crate::cost::{Budget, Work};
use crate::error::{EstimationError, Result};
use crate::estimator::Registrar;
use crate::measurement::{EstimatorEvent, IcpRecord, ProfileMeasurement, RegistrationMode};

/// What a registration tells the output: θ̂ after it and the state around it.
#[derive(Clone)]
pub struct CalibrationUpdate {
    pub(super) state: ArmState,
    /// θ̂ changed (a solve ran), so the output blends the step in.
    pub(super) changed: bool,
    /// A lock that did not hold was forgotten: the output starts over from θ̂.
    pub(super) forgot: bool,
    pub(super) locked_at: Option<f64>,
    pub(super) covariance: Option<Matrix6<f64>>,
}

/// The calibration half: registration, keyframes and the solve for θ̂.
pub(super) struct Calibrator {
    pub(super) target: Arc<Target>,
    pub(super) icp: IcpParams,
    /// The tracking ICP iterated to convergence ([`RECONVERGE_ITERATIONS`]).
    pub(super) reconverge: IcpParams,
    pub(super) acquire: IcpParams,
    pub(super) params: CalibrationParams,
    pub(super) predictor: Predictor,
    /// The estimate.
    pub(super) state: ArmState,
    /// The prior: its state and information (in the state's chart).
    pub(super) prior: ArmState,
    pub(super) prior_info: DMatrix<f64>,
    /// The effort limits of the joints whose compliance is identified.
    pub(super) torque_limits: Vec<f64>,
    /// The information of the estimate (the last solve's normal matrix), for its spread.
    pub(super) info: DMatrix<f64>,
    pub(super) keyframes: KeyframeStore,
    /// The closed keyframes that left the window.
    pub(super) folded: Folded,
    /// A relinearisation spread over profiles.
    pub(super) pass: Pass,
    /// The nominal body placements, object pose and torque readings of the profile being
    /// registered.
    pub(super) captured: Vec<Isometry3<f64>>,
    pub(super) captured_object: Isometry3<f64>,
    pub(super) captured_torques: Vec<f64>,
    /// The window's normal equations, linearised at `linearised_at`: relinearised when the
    /// estimate moved and at every fold, so the linearisation never lags far behind the
    /// estimate (a recursive filter that keeps each measurement's linearisation where it
    /// was taken lets the redundant combinations of the twists wander off and its
    /// information turn inconsistent; the folded keyframes share one point instead).
    pub(super) lin_matrix: DMatrix<f64>,
    pub(super) lin_rhs: DVector<f64>,
    pub(super) linearised_at: ArmState,
    /// The bias floor, a covariance in the chart about a patch's centroid.
    pub(super) bias: Matrix6<f64>,
    /// Buffers of the solve (no allocation per profile).
    pub(super) work: DMatrix<f64>,
    pub(super) rhs: DVector<f64>,
    pub(super) shift: DVector<f64>,
    pub(super) weighted_jac: Matrix6xX<f64>,
    pub(super) gate: DMatrix<f64>,
    pub(super) ws: Workspace,
    pub(super) points: Vec<Point3<f64>>,
    /// Every few of `points`, for an acquisition's coarse stage under a finite budget.
    pub(super) coarse_points: Vec<Point3<f64>>,
    /// The acquisition grid's starts in the order tried under a finite budget.
    pub(super) grid: GridRank,
    /// First lock-on time, and what the next profile is for (the lock's state).
    pub(super) locked_at: Option<f64>,
    pub(super) mode: Mode,
    /// The capture time and the frame counter of the profile being registered (of the
    /// last one between two): a gap in the counter is a dropout
    /// ([`ProfileMeasurement::missing_since`]).
    pub(super) time: f64,
    pub(super) last_frame: Option<u64>,
    /// What the last registration did to the estimator's state.
    pub(super) event: Option<EstimatorEvent>,
    /// The running mean RMS of the registrations used while tracking.
    pub(super) rms_level: Option<f64>,
    /// The prediction's covariance at the last tracked profile (translation m², rotation
    /// rad², a left twist of the correction in O), from the gate's J Λ⁻¹ Jᵀ.
    pub(super) covariance: Option<Matrix6<f64>>,
    /// The estimate before the current lock, to forget a lock that does not hold (a buffer:
    /// [`super::lock::Tracking`] says where the lock began).
    pub(super) state_at_lock: ArmState,
    /// Since the last update: whether θ̂ was solved again, whether a lock was forgotten.
    pub(super) changed: bool,
    pub(super) forgot: bool,
    /// The work a profile may do, and what the current one did so far.
    pub(super) budget: Budget,
    pub(super) spent: Work,
}

impl Calibrator {
    /// The registrar of `cell` with the tracking ICP `icp` and the settings `p`, starting
    /// from `start` (checked against the arm by the caller).
    pub(super) fn new(
        cell: &Cell,
        icp: IcpParams,
        p: CalibrationParams,
        start: Option<&Calibration>,
    ) -> Self {
        let model = &*cell.nominal;
        let frame = &model.frames()[cell.flange];
        let twists = model.nq() + 1;
        let compliances = identified_compliances(&p, model, cell.flange);
        // The slip's twist last.
        let dim = 6 * twists + compliances + 6;
        let bodies = frame.body.map_or(0, |b| b + 1);
        let (prior, prior_info) = prior(start, &p, model, bodies, compliances);
        let folded = Folded::new(&prior, dim);
        let pass = Pass::new(&prior, dim);
        Self {
            target: cell.target.clone(),
            icp,
            reconverge: IcpParams {
                max_iterations: RECONVERGE_ITERATIONS.max(icp.max_iterations),
                ..icp
            },
            acquire: acquisition_icp(&icp, &p),
            params: p,
            predictor: Predictor {
                chain: ObjectChain {
                    flange: cell.flange,
                    iso_e_o: cell.iso_e_o,
                    bodies,
                    tip_placement: to_isometry(&frame.placement),
                },
                joint_twists: joint_twists(model, compliances),
                deflected: vec![Isometry3::identity(); twists],
                frames: vec![Isometry3::identity(); twists],
                jac: Matrix6xX::zeros(dim),
            },
            state: prior.clone(),
            linearised_at: prior.clone(),
            state_at_lock: prior.clone(),
            prior,
            info: prior_info.clone(),
            prior_info,
            torque_limits: torque_limits(model, compliances),
            // A fold waits for a lock to be confirmed: room for a batch more.
            keyframes: KeyframeStore::with_capacity(
                bodies,
                compliances,
                p.keyframes.window + 2 * (p.keyframes.window / 4).max(1),
            ),
            folded,
            pass,
            captured: Vec::with_capacity(bodies),
            captured_object: Isometry3::identity(),
            captured_torques: Vec::with_capacity(compliances),
            lin_matrix: DMatrix::zeros(dim, dim),
            lin_rhs: DVector::zeros(dim),
            bias: bias_floor(&p),
            work: DMatrix::zeros(dim, dim),
            rhs: DVector::zeros(dim),
            shift: DVector::zeros(dim),
            weighted_jac: Matrix6xX::zeros(dim),
            gate: DMatrix::zeros(dim, 6),
            ws: Workspace::with_capacity(cell.profile_points),
            points: Vec::with_capacity(cell.profile_points),
            coarse_points: Vec::with_capacity(cell.profile_points),
            grid: GridRank::new(),
            locked_at: None,
            mode: Mode::Acquiring(Acquisition::default()),
            time: 0.0,
            last_frame: None,
            event: None,
            rms_level: None,
            covariance: None,
            changed: false,
            forgot: false,
            budget: Budget::default(),
            spent: Work::default(),
        }
    }

    /// See [`CalibratingEstimator::identified`].
    pub(super) fn identified(&self) -> (Vec<[f64; 6]>, Vec<[f64; 6]>) {
        let sd = self.sd();
        let twist = |i: usize| std::array::from_fn(|k| sd[6 * i + k]);
        (
            self.state.errors.iter().map(twist_of).collect(),
            (0..self.state.errors.len()).map(twist).collect(),
        )
    }

    /// The standard deviations of the state, in its chart (NaN if its information is
    /// singular).
    pub(super) fn sd(&self) -> DVector<f64> {
        match Cholesky::new(self.info.clone()) {
            Some(ch) => ch.inverse().diagonal().map(f64::sqrt),
            None => DVector::from_element(self.info.nrows(), f64::NAN),
        }
    }

    pub(super) fn calibration(&self) -> Calibration {
        // The arm's information with the slip marginalised out (a later run has none):
        // the Schur complement A - B D⁻¹ Bᵀ of the slip's block D.
        let s0 = self.state.slip_row();
        let arm = self.info.view((0, 0), (s0, s0));
        let coupling = self.info.view((0, s0), (s0, 6));
        let slip = self.info.fixed_view::<6, 6>(s0, s0).into_owned();
        let information = match slip.try_inverse() {
            Some(slip_inv) => arm - coupling * slip_inv * coupling.transpose(),
            None => arm.into_owned(),
        };
        Calibration {
            twists: self.state.errors.iter().map(twist_of).collect(),
            compliance: self.state.compliance.clone(),
            information: information
                .row_iter()
                .map(|r| r.iter().copied().collect())
                .collect(),
        }
    }
}

/// The ICP of the acquisition, from the tracking's `icp`: many iterations and wide gates
/// (a real arm may be 25 mm and 3° off), closest points.
fn acquisition_icp(icp: &IcpParams, p: &CalibrationParams) -> IcpParams {
    IcpParams {
        max_iterations: p.acquisition.iterations,
        max_translation: p.acquisition.max_translation,
        max_rotation: p.acquisition.max_rotation,
        // Far from the answer the correspondences are wrong and a weakly constrained
        // rotation can run off in one step: a prior toward the last attempt keeps each
        // step modest, the resting arm's next profiles continue from there.
        prior: p.acquisition.prior,
        damping: p.acquisition.damping,
        variant: icp.variant.with_closest_points(),
        ..*icp
    }
}

/// The prior's state and information: a calibration's to start from, or the default
/// prior ([`default_prior`]); the slip's twist last, with a holder's plausible slip.
fn prior(
    start: Option<&Calibration>,
    p: &CalibrationParams,
    model: &Model,
    bodies: usize,
    compliances: usize,
) -> (ArmState, DMatrix<f64>) {
    let twists = model.nq() + 1;
    let dim = 6 * twists + compliances + 6;
    let (state, info) = match start {
        Some(c) => (
            ArmState::new(
                c.twists.iter().map(transform_of).collect(),
                c.compliance.clone(),
            ),
            c.information_matrix(),
        ),
        None => (
            ArmState::new(vec![Isometry3::identity(); twists], vec![0.0; compliances]),
            default_prior(p, model, bodies, compliances),
        ),
    };
    let mut info = info.resize(dim, dim, 0.0);
    info.fixed_view_mut::<6, 6>(dim - 6, dim - 6)
        .copy_from(&slip_prior_info());
    (state, info)
}

/// The bias floor of the settings `p`: a covariance about a patch's centroid.
fn bias_floor(p: &CalibrationParams) -> Matrix6<f64> {
    let (br, bt) = (
        p.keyframes.bias_sigma_rotation.powi(2),
        p.keyframes.bias_sigma_translation.powi(2),
    );
    Matrix6::from_diagonal(&Vector6::new(br, br, br, bt, bt, bt))
}

/// The effort limits of the first `count` joints of `model`; a URDF without one gets a
/// large arm's (1000 N m), which bounds a compliance's step ([`Calibrator::reach`]).
fn torque_limits(model: &Model, count: usize) -> Vec<f64> {
    model
        .joints()
        .iter()
        .take(count)
        .map(|j| {
            if j.effort_limit.is_finite() {
                j.effort_limit
            } else {
                1e3
            }
        })
        .collect()
}

/// Whose body placements: the open keyframe's, a closed one's, the last capture's.
#[derive(Clone, Copy)]
pub(super) enum Placements {
    Open,
    Closed(usize),
    Captured,
}

impl Registrar<CalibrationUpdate> for Calibrator {
    fn register(
        &mut self,
        m: &ProfileMeasurement<'_>,
        update: &mut CalibrationUpdate,
    ) -> Result<IcpRecord> {
        m.points_in_o(&mut self.points);
        let started = Instant::now();
        self.spent = Work::default();
        let locked = matches!(self.mode, Mode::Tracking(_));
        self.time = m.time;
        let expected = self.predictor.joint_twists.len();
        if m.joint_torques.len() < expected {
            return Err(EstimationError::JointTorques {
                time: m.time,
                got: m.joint_torques.len(),
                expected,
            });
        }
        self.capture(m.nominal, m.joint_torques)
            .map_err(|source| EstimationError::Kinematics {
                time: m.time,
                source,
            })?;
        // The start of the registration; tracked, also the gate's (with its Jacobian).
        let object = self.captured_object;
        let predicted = self.predict_placements(&object, locked, Placements::Captured);
        let sensor_origin = Point3::from(m.iso_o_s.translation.vector);
        // Profiles the sensor never delivered: the arm moved on the model's prediction
        // alone. The profiles a busy registrar skipped are no dropout: over its
        // milliseconds the prediction moves by micrometres, and iterating the next profile
        // to convergence would keep it busy longer, and so on (and fits a slip in a
        // profile's weak directions, within the gate).
        let dropout = self
            .last_frame
            .is_some_and(|last| m.missing_since(last) > 0);
        self.last_frame = Some(m.frame);
        // A slip's measurement and its refinement while tracking resumes are slip work.
        let mode = match &self.mode {
            Mode::Acquiring(_) => RegistrationMode::Acquisition,
            Mode::MeasuringSlip(_) => RegistrationMode::Slip,
            Mode::Tracking(t) if t.slip_refining.is_some() => RegistrationMode::Slip,
            Mode::Tracking(_) => RegistrationMode::Tracking,
        };
        // A pass that replaces the window's equations (a forgotten lock's) goes first: the
        // acquisition takes what is left of the budget.
        if self.pass.replaces {
            self.advance_pass_in_budget(1);
        }
        let (reg, accepted) = match &mut self.mode {
            Mode::MeasuringSlip(slip) => {
                let slip = *slip;
                self.measure_slip(slip, &predicted, &sensor_origin, m.time)?
            }
            Mode::Tracking(tracking) => {
                tracking.prediction_moved |= dropout;
                let tracking = *tracking;
                self.track_profile(tracking, &predicted, &sensor_origin, m.time)?
            }
            Mode::Acquiring(acquisition) => {
                let acquisition = *acquisition;
                self.acquire_profile(acquisition, &predicted, &sensor_origin, m.time)?
            }
        };
        // A pass goes on by what the budget leaves, one keyframe at least; one that folds
        // two, so that it gains on the keyframes closing meanwhile (one per profile at
        // most) and ends.
        self.advance_pass_in_budget(if self.pass.folding() { 2 } else { 1 });
        update.state.copy_from(&self.state);
        update.changed = std::mem::take(&mut self.changed);
        update.forgot = std::mem::take(&mut self.forgot);
        update.locked_at = self.locked_at;
        update.covariance = self.covariance;
        let compute = started.elapsed().as_secs_f64();
        let (points, event) = (self.points.len(), self.event.take());
        Ok(
            IcpRecord::of(m.time, points, &reg, compute, accepted, event, mode)
                .priced(self.spent, &self.budget.cost),
        )
    }
}

/// A registration's error for the profile captured at `time`.
pub(super) fn registration(time: f64, source: scanservo_icp::IcpError) -> EstimationError {
    EstimationError::Registration { time, source }
}

impl Calibrator {
    /// Goes on with a running pass by as many keyframes as the budget leaves
    /// (`solve.relinearise_per_profile` at most), `least` at least.
    fn advance_pass_in_budget(&mut self, least: usize) {
        let keyframes = self
            .budget
            .keyframes(&self.spent, self.params.solve.relinearise_per_profile);
        self.advance_pass(keyframes.max(least));
    }

    /// Keeps the nominal configuration of a profile's capture (its body placements and
    /// object pose) and its torque readings `torques` (at least one per identified
    /// compliance: the caller checks), which its registration measures.
    pub(super) fn capture(&mut self, nominal: &Kinematics<'_>, torques: &[f64]) -> KinResult<()> {
        self.captured_object = self.predictor.chain.nominal_object(nominal)?;
        self.captured.clear();
        self.captured.extend(self.predictor.chain.parents(nominal));
        self.captured_torques.clear();
        self.captured_torques
            .extend_from_slice(&torques[..self.predictor.joint_twists.len()]);
        Ok(())
    }
}

impl Calibrator {
    /// The correction C(q, τ; θ̂) now for the nominal kinematics `nominal` and the torque
    /// readings `torques` ([`super::CalibratingEstimator::correction_at`]).
    pub(super) fn predict_now(
        &mut self,
        nominal: &Kinematics<'_>,
        torques: &[f64],
    ) -> Result<Isometry3<f64>> {
        let expected = self.predictor.joint_twists.len();
        if torques.len() < expected {
            return Err(EstimationError::JointTorques {
                time: self.time,
                got: torques.len(),
                expected,
            });
        }
        self.capture(nominal, torques)
            .map_err(|source| EstimationError::Kinematics {
                time: self.time,
                source,
            })?;
        let object = self.captured_object;
        Ok(self.predict_placements(&object, false, Placements::Captured))
    }
}
