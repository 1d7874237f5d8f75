//! [`CalibratingEstimator`]: the correction as a function of the configuration. It learns
//! the arm's kinematic error from the registrations along the course and predicts the
//! correction for the current joint readings, instead of filtering the last results.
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
//! directions a profile constrains weakly count little, well-constrained ones at once. As
//! registrations of the same patch share a bias, each counts by the new surface it shows
//! (its displacement over a correlation length) and no more than a bias floor allows. Each
//! registration updates θ by an iterated extended information filter (Gauss-Newton on the
//! information so far and the new measurement, the error state on the right of each
//! twist); the last twist, the q-independent part, walks randomly. The estimate of every
//! controller period is C(q; θ̂) of that period's joint readings, so it does not lag the
//! moving arm.
//!
//! Acquisition: until a registration locks on, profiles are registered with many
//! iterations, wide gates (a real arm may be 25 mm and 3° off) and starting hypotheses
//! around the best attempt so far; once locked, the scenario's ICP gates (3.21) apply to
//! the deviation from the prediction. docs/estimation.md has the measurements.

use std::time::Instant;

use nalgebra::{Cholesky, DMatrix, DVector, Isometry3, Matrix3, Matrix6, Matrix6xX, Point3};
use nalgebra::{UnitQuaternion, Vector3, Vector6};
use scanservo_control::{FilteredPose, Trajectory};
use scanservo_icp::{IcpParams, Registration, Target, Variant, Workspace, register};
use scanservo_kinematics::{Data, FrameId, Kinematics, Model, Result as KinResult};
use scanservo_kinematics::{forward_kinematics, to_isometry};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::estimator::{Estimate, Estimator, IcpRecord, ProfileMeasurement};
use crate::metrics::frame_error;
use crate::recorder::Recording;
use crate::sim::{Scene, fail};

/// Settings of the [`CalibratingEstimator`] (`[estimator.calibration]` in a scenario).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationParams {
    /// Prior standard deviation of the translation of the error twists at the base and the
    /// joints (m). Default 2e-3.
    pub prior_translation: f64,
    /// Prior standard deviation of their rotation (rad). Default 1 deg.
    pub prior_rotation: f64,
    /// Prior standard deviation of the translation of the last twist, after the flange's
    /// joint: a constant correction of the object pose (mounting, tool), where the part of
    /// the error that does not change with q goes (m). Default 0.05.
    pub prior_object_translation: f64,
    /// Its rotation (rad). Default 10 deg.
    pub prior_object_rotation: f64,
    /// Floor of a registration's residual standard deviation when weighting it (m), so a
    /// noise-free profile does not count infinitely. Default 5e-6.
    pub min_sigma: f64,
    /// A registration locks on when it converged with an RMS residual below this (m): about
    /// three times the scanner's noise (σ = 65 µm gives an RMS near 51 µm), so a profile
    /// that slid to a wrong minimum (RMS of 0.2 mm and more) does not. Default 1.5e-4.
    pub lock_rms: f64,
    /// ICP iterations before lock-on. Default 100.
    pub acquisition_iterations: usize,
    /// Translation gate (3.21) before lock-on (m). Default 0.1.
    pub acquisition_max_translation: f64,
    /// Rotation gate (3.21) before lock-on (rad). Default π (none): from a large offset the
    /// iteration passes rotations far beyond the answer on its way (the thesis's 5° gate
    /// rejects those runs); the lock-on test judges the result instead.
    pub acquisition_max_rotation: f64,
    /// The ICP's `prior` before lock-on (toward the last attempt). Default 1e-3.
    pub acquisition_prior: f64,
    /// Gauss-Newton passes of one update. Default 3.
    pub update_iterations: usize,
    /// A random walk of the last (object) twist, per square root of time: what slowly
    /// changes and the joint model does not explain, and a finite memory for the part of
    /// the correction that does not vary with q: translation (m/√s). Default 1e-5.
    pub object_drift_translation: f64,
    /// Rotation (rad/√s). Default 1e-5.
    pub object_drift_rotation: f64,
    /// A bias every registration of the same patch shares (mesh faceting, correspondence
    /// approximations): translation (m). Default 5e-6.
    pub bias_sigma_translation: f64,
    /// Rotation (rad). Default 1e-4.
    pub bias_sigma_rotation: f64,
    /// How far a profile must move across the part to be a new, independent measurement
    /// (m); nearer ones count in proportion. Default 1e-3.
    pub correlation_length: f64,
    /// A registration whose χ² against the prediction (its own covariance and the
    /// prediction's, six degrees of freedom) exceeds this is not used, and counts as a
    /// failure: against gross outliers (a profile slid to a wrong minimum within the gates
    /// (3.21)). The covariances are optimistic (a registration's median χ² against the truth
    /// is near 7 where 5.3 is expected, and the prediction's spread assumes the bias floor),
    /// so a tight gate rejects good registrations of noise-free profiles. Default 1000.
    pub gate_chi2: f64,
    /// How far the model may move a registration to its keyframe's configuration, the
    /// predicted change of the correction between the two (m; a rotation counts by its
    /// effect over `correlation_length`). Default 2e-5: the model's error on such a move is
    /// far below the bias floor.
    pub max_transport: f64,
    /// The closed keyframes' normal equations are kept at one linearisation point and
    /// rebuilt at the estimate when it has moved from there by more than this (largest
    /// entry of the difference, rad or m). Default 1e-3.
    pub relinearise_after: f64,
    /// A change of the estimate reaches the output with this time constant (s): a step of
    /// the correction where θ̂ changed would be a step of the controller's target. 0: at
    /// once. Default 0.02.
    pub output_time_constant: f64,
    /// After this many registrations in a row without an estimate the lock is lost and
    /// acquisition starts again. Default 40.
    pub lose_lock_after: usize,
}

impl Default for CalibrationParams {
    fn default() -> Self {
        Self {
            prior_translation: 2e-3,
            prior_rotation: 1f64.to_radians(),
            prior_object_translation: 0.05,
            prior_object_rotation: 10f64.to_radians(),
            min_sigma: 5e-6,
            lock_rms: 1.5e-4,
            acquisition_iterations: 100,
            acquisition_max_translation: 0.1,
            acquisition_max_rotation: std::f64::consts::PI,
            acquisition_prior: 1e-3,
            update_iterations: 3,
            lose_lock_after: 40,
            gate_chi2: 1000.0,
            max_transport: 2e-5,
            relinearise_after: 1e-3,
            output_time_constant: 0.02,
            object_drift_translation: 1e-5,
            object_drift_rotation: 1e-5,
            bias_sigma_translation: 5e-6,
            bias_sigma_rotation: 1e-4,
            correlation_length: 1e-3,
        }
    }
}

impl CalibrationParams {
    /// Checks every field; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("estimator.prior_translation", self.prior_translation),
            ("estimator.prior_rotation", self.prior_rotation),
            (
                "estimator.prior_object_translation",
                self.prior_object_translation,
            ),
            (
                "estimator.prior_object_rotation",
                self.prior_object_rotation,
            ),
            ("estimator.min_sigma", self.min_sigma),
            (
                "estimator.object_drift_translation",
                self.object_drift_translation,
            ),
            (
                "estimator.object_drift_rotation",
                self.object_drift_rotation,
            ),
            (
                "estimator.bias_sigma_translation",
                self.bias_sigma_translation,
            ),
            ("estimator.bias_sigma_rotation", self.bias_sigma_rotation),
            ("estimator.correlation_length", self.correlation_length),
            ("estimator.lock_rms", self.lock_rms),
            ("estimator.gate_chi2", self.gate_chi2),
            ("estimator.max_transport", self.max_transport),
            ("estimator.relinearise_after", self.relinearise_after),
            (
                "estimator.acquisition_max_translation",
                self.acquisition_max_translation,
            ),
            (
                "estimator.acquisition_max_rotation",
                self.acquisition_max_rotation,
            ),
        ];
        if let Some((key, v)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(SimError::Config(format!(
                "`{key}` = {v}: must be positive and finite"
            )));
        }
        let tau = self.output_time_constant;
        if !(tau.is_finite() && tau >= 0.0) {
            return Err(SimError::Config(format!(
                "`estimator.output_time_constant` = {tau}: must be finite and at least 0"
            )));
        }
        for (key, v) in [
            (
                "estimator.acquisition_iterations",
                self.acquisition_iterations,
            ),
            ("estimator.update_iterations", self.update_iterations),
            ("estimator.lose_lock_after", self.lose_lock_after),
        ] {
            if v == 0 {
                return Err(SimError::Config(format!("`{key}`: must be at least 1")));
            }
        }
        Ok(())
    }
}

/// A calibrated arm: what a run writes to `calibration.json` and `[estimator] start_from`
/// reads, so a later run starts from what an earlier one learnt.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The error twists `[ωx, ωy, ωz, vx, vy, vz]` (rotation vector in rad, translation in
    /// m): after the base, then after each joint's motion up to the flange; the last also
    /// holds the object's mounting error.
    pub twists: Vec<[f64; 6]>,
    /// The information matrix of the error state (a twist applied on the right of each
    /// error), row by row, 6 per twist.
    pub information: Vec<Vec<f64>>,
}

impl Calibration {
    /// Reads a `calibration.json`; the error names the file.
    pub fn load(path: &str) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SimError::Config(format!("`estimator.start_from` = {path:?}: {e}")))?;
        serde_json::from_str(&text)
            .map_err(|e| SimError::Config(format!("`estimator.start_from` = {path:?}: {e}")))
    }

    /// Checks that it fits an arm with `twists` error twists: the sizes, finite values, a
    /// symmetric positive definite information matrix.
    pub fn check(&self, twists: usize) -> Result<()> {
        let bad = |why: String| Err(SimError::Config(format!("`estimator.start_from`: {why}")));
        let dim = 6 * twists;
        if self.twists.len() != twists {
            return bad(format!(
                "{} error twists, the arm has {twists} (the base and each joint)",
                self.twists.len()
            ));
        }
        if self.information.len() != dim || self.information.iter().any(|r| r.len() != dim) {
            return bad(format!("the information matrix must be {dim} x {dim}"));
        }
        if let Some(i) = self
            .twists
            .iter()
            .position(|t| !t.iter().all(|v| v.is_finite()))
        {
            return bad(format!("error twist {i} is not finite"));
        }
        let m = self.information_matrix();
        if !m.iter().all(|v| v.is_finite()) {
            return bad("the information matrix is not finite".into());
        }
        let asym = (&m - m.transpose()).amax();
        if asym > 1e-9 * m.amax() {
            return bad("the information matrix is not symmetric".into());
        }
        if Cholesky::new(m).is_none() {
            return bad("the information matrix is not positive definite".into());
        }
        Ok(())
    }

    fn information_matrix(&self) -> DMatrix<f64> {
        let dim = self.information.len();
        DMatrix::from_fn(dim, dim, |i, j| self.information[i][j])
    }
}

/// What the calibrating estimator identified (`summary.json`'s `calibration`).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct CalibrationReport {
    /// When the estimator locked on (s).
    pub locked_at_s: Option<f64>,
    /// The identified error twists `[ωx, ωy, ωz, vx, vy, vz]` (rad, m), as in
    /// [`Calibration`].
    pub twists: Vec<[f64; 6]>,
    /// Their standard deviations (the prior's where the course says nothing).
    pub sd: Vec<[f64; 6]>,
    /// The real arm's error in the same form (simulation only). Most combinations of the
    /// twists are redundant along one course, so the identified twists may differ from
    /// these and still predict the same correction: the course errors below are what
    /// counts.
    pub truth: Vec<[f64; 6]>,
    /// The largest error of the real contact frame as the final model predicts it from the
    /// joint readings, over the recorded samples of the run (mm): whether the identified
    /// model reproduces the true correction over the whole course, not only where the arm
    /// is now.
    pub course_error_mm: f64,
    /// The same, rotation (deg).
    pub course_error_deg: f64,
}

/// The twist `[ω; v]` of an error transform, as the calibration stores it.
fn twist_of(e: &Isometry3<f64>) -> [f64; 6] {
    let w = e.rotation.scaled_axis();
    let v = e.translation.vector;
    [w.x, w.y, w.z, v.x, v.y, v.z]
}

/// The error transform of a stored twist.
fn transform_of(t: &[f64; 6]) -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(t[3], t[4], t[5]),
        Vector3::new(t[0], t[1], t[2]),
    )
}

/// A part's error after the run.
fn setup(e: impl std::fmt::Display) -> SimError {
    SimError::Setup(e.to_string())
}

/// The error twists that turn `nominal` into `real` (kinematic errors of the joints'
/// placements and offsets), for the first `bodies` joints: a placement error of joint j
/// goes to the twist before it, `P'ⱼ Pⱼ⁻¹`, an offset δⱼ to the twist after its motion,
/// `Mⱼ(δⱼ)`.
fn true_twists(nominal: &Model, real: &Model, bodies: usize) -> Vec<[f64; 6]> {
    let (jn, jr) = (nominal.joints(), real.joints());
    let placement_error = |j: usize| {
        if j < bodies {
            to_isometry(&jr[j].placement) * to_isometry(&jn[j].placement).inverse()
        } else {
            Isometry3::identity()
        }
    };
    let motion = |j: usize| {
        // transform(q) = placement · motion(q + offset): the motion by δ alone.
        let delta = jr[j].q_offset - jn[j].q_offset;
        to_isometry(&jn[j].placement).inverse()
            * to_isometry(&jn[j].transform(delta - jn[j].q_offset))
    };
    std::iter::once(placement_error(0))
        .chain((0..bodies).map(|j| motion(j) * placement_error(j + 1)))
        .map(|e| twist_of(&e))
        .collect()
}

/// The skew matrix [a]× with [a]× b = a × b.
fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// The adjoint of `t` on twists [ω; v]: [R ω; p × R ω + R v].
fn adjoint(t: &Isometry3<f64>) -> Matrix6<f64> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let p = skew(&t.translation.vector) * r;
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(3, 0).copy_from(&p);
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    ad
}

/// The twist [ω; v] of a small transform (first order: `p ↦ p + ω × p + v`).
fn log_small(t: &Isometry3<f64>) -> Vector6<f64> {
    let w = t.rotation.scaled_axis();
    let v = t.translation.vector;
    Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

/// The registration's information about a left correction of its transform, as a twist
/// about the origin: the ICP's chart turns about the centroid c, `v = t + c × ω`.
fn information_at_origin(reg: &Registration, sigma: f64) -> Matrix6<f64> {
    let mut m_inv = Matrix6::identity();
    m_inv
        .fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-skew(&reg.centroid.coords)));
    m_inv.transpose() * reg.normal_matrix * m_inv / (sigma * sigma)
}

/// A patch of the part: the registrations of one stretch of the course shorter than the
/// correlation length, merged into one measurement of the correction at the configuration
/// of its first (their noise averages, their shared bias does not).
#[derive(Debug, Clone, Copy)]
struct Keyframe {
    /// The nominal object pose at the first registration (the body placements are kept
    /// beside, in `CalibratingEstimator::placements`).
    nominal_object: Isometry3<f64>,
    /// The first registration.
    reference: Isometry3<f64>,
    /// Where on the part it was (centroid in O).
    centroid: Point3<f64>,
    /// Σ W_j and Σ W_j d_j of the registrations j, d_j = log(H_j' H_ref⁻¹) with H_j' moved
    /// to the first configuration by the model.
    info_sum: Matrix6<f64>,
    weighted_sum: Vector6<f64>,
}

impl Keyframe {
    fn new(reg: &Registration, nominal_object: Isometry3<f64>, info: Matrix6<f64>) -> Self {
        Self {
            nominal_object,
            reference: reg.transform,
            centroid: reg.centroid,
            info_sum: info,
            weighted_sum: Vector6::zeros(),
        }
    }

    /// The merged measurement: its cost ½ Σ |r + d_j|²_{W_j} with r = log(H_ref C⁻¹) is,
    /// up to a constant, ½ rᵀ W r + rᵀ b with W = Σ W_j, b = Σ W_j d_j. With the bias floor
    /// `bias` (a covariance) W becomes (W⁻¹ + Σ_b)⁻¹ = (1 + W Σ_b)⁻¹ W and b (1 + W Σ_b)⁻¹ b
    /// (the same mean W⁻¹ b), both also for a singular W. Returns (H_ref, W, b) capped.
    fn measurement(&self, bias: &Matrix6<f64>) -> (Isometry3<f64>, Matrix6<f64>, Vector6<f64>) {
        let w = self.info_sum;
        let Some(gain) = (Matrix6::identity() + w * bias).try_inverse() else {
            return (self.reference, Matrix6::zeros(), Vector6::zeros());
        };
        let capped = gain * w;
        (
            self.reference,
            (capped + capped.transpose()) * 0.5,
            gain * self.weighted_sum,
        )
    }
}

/// The calibrating estimator; see the module documentation.
pub struct CalibratingEstimator<'s> {
    target: &'s Target,
    icp: IcpParams,
    acquire: IcpParams,
    params: CalibrationParams,
    iso_e_o: Isometry3<f64>,
    flange: FrameId,
    /// The bodies up to the one the flange frame is fixed to, and its placement there.
    bodies: usize,
    tip_placement: Isometry3<f64>,
    /// The estimated errors Eᵢ = exp(θᵢ), base first.
    errors: Vec<Isometry3<f64>>,
    /// The prior: its errors and the information of a twist applied on their right.
    prior_errors: Vec<Isometry3<f64>>,
    prior_info: DMatrix<f64>,
    /// The information of the estimate (the last solve's normal matrix), for its spread.
    info: DMatrix<f64>,
    /// The closed keyframes and their body placements (`bodies` each, in a row), and the
    /// open one, which the current registrations join.
    keyframes: Vec<Keyframe>,
    placements: Vec<Isometry3<f64>>,
    open: Option<Keyframe>,
    open_placements: Vec<Isometry3<f64>>,
    /// The closed keyframes' normal equations, linearised at `linearised_at`: relinearised
    /// at every keyframe, so the linearisation never lags far behind the estimate (a
    /// recursive filter that keeps each measurement's linearisation lets the redundant
    /// combinations of the twists wander off and its information turn inconsistent).
    lin_matrix: DMatrix<f64>,
    lin_rhs: DVector<f64>,
    linearised_at: Vec<Isometry3<f64>>,
    bias: Matrix6<f64>,
    /// Buffers of the solve (no allocation per profile).
    work: DMatrix<f64>,
    rhs: DVector<f64>,
    shift: DVector<f64>,
    jac: Matrix6xX<f64>,
    weighted_jac: Matrix6xX<f64>,
    gate: DMatrix<f64>,
    chain: Vec<Isometry3<f64>>,
    ws: Workspace,
    points: Vec<Point3<f64>>,
    /// First lock-on time; whether registrations are tracked (else acquired); failures in
    /// a row.
    locked_at: Option<f64>,
    tracking: bool,
    /// The acquisition's best registration so far (RMS, transform) and its attempts.
    acquisition_best: Option<(f64, Isometry3<f64>)>,
    attempts: usize,
    misses: usize,
    /// The model's last prediction and its time, for the rates; whether θ̂ changed since;
    /// the part of a change of θ̂ not yet blended into the output (a left twist).
    last: Option<(f64, Isometry3<f64>)>,
    offset: Vector6<f64>,
    rates: (Vector3<f64>, Vector3<f64>),
    updated: bool,
}

impl<'s> CalibratingEstimator<'s> {
    /// The estimator of `scene`'s scenario (its `icp` and `estimator` settings).
    pub fn new(scene: &'s Scene) -> Self {
        let s = &scene.scenario;
        let p = s.estimator.calibration;
        let model = &scene.nominal;
        let frame = &model.frames()[scene.setup.flange];
        let twists = model.nq() + 1;
        let dim = 6 * twists;
        let bodies = frame.body.map_or(0, |b| b + 1);
        let (prior_errors, prior_info) = match &scene.calibration {
            Some(c) => (
                c.twists.iter().map(transform_of).collect(),
                c.information_matrix(),
            ),
            None => (
                vec![Isometry3::identity(); twists],
                default_prior(&p, model, bodies),
            ),
        };
        let (br, bt) = (
            p.bias_sigma_rotation.powi(2),
            p.bias_sigma_translation.powi(2),
        );
        // A keyframe per correlation length of the course: reserved for a long course.
        let reserve = 4096;
        Self {
            target: &scene.target,
            icp: s.icp,
            acquire: IcpParams {
                max_iterations: p.acquisition_iterations,
                max_translation: p.acquisition_max_translation,
                max_rotation: p.acquisition_max_rotation,
                // Far from the answer the correspondences are wrong and a weakly constrained
                // rotation can run off in one step: a prior toward the last attempt keeps
                // each step modest, the resting arm's next profiles continue from there.
                prior: p.acquisition_prior,
                ..s.icp
            },
            params: p,
            iso_e_o: scene.setup.iso_e_o,
            flange: scene.setup.flange,
            bodies,
            tip_placement: to_isometry(&frame.placement),
            errors: prior_errors.clone(),
            linearised_at: prior_errors.clone(),
            prior_errors,
            info: prior_info.clone(),
            prior_info,
            keyframes: Vec::with_capacity(reserve),
            placements: Vec::with_capacity(reserve * bodies),
            open: None,
            open_placements: Vec::with_capacity(bodies),
            lin_matrix: DMatrix::zeros(dim, dim),
            lin_rhs: DVector::zeros(dim),
            bias: Matrix6::from_diagonal(&Vector6::new(br, br, br, bt, bt, bt)),
            work: DMatrix::zeros(dim, dim),
            rhs: DVector::zeros(dim),
            shift: DVector::zeros(dim),
            jac: Matrix6xX::zeros(dim),
            weighted_jac: Matrix6xX::zeros(dim),
            gate: DMatrix::zeros(dim, 6),
            chain: vec![Isometry3::identity(); twists],
            ws: Workspace::with_capacity(s.scanner.beams),
            points: Vec::with_capacity(s.scanner.beams),
            locked_at: None,
            tracking: false,
            acquisition_best: None,
            attempts: 0,
            misses: 0,
            last: None,
            offset: Vector6::zeros(),
            rates: (Vector3::zeros(), Vector3::zeros()),
            updated: false,
        }
    }

    /// When the estimate locked on (s), if it has.
    pub fn locked_at(&self) -> Option<f64> {
        self.locked_at
    }

    /// The identified error twists [ω; v] (rad, m), one per joint and one for the base
    /// (first), and their standard deviations (the prior's where the course says nothing).
    pub fn identified(&self) -> (Vec<[f64; 6]>, Vec<[f64; 6]>) {
        let dim = self.rhs.len();
        let twist = |v: &DVector<f64>, i: usize| std::array::from_fn(|k| v[6 * i + k]);
        let theta = DVector::from_iterator(dim, self.errors.iter().flat_map(twist_of));
        let sd = match Cholesky::new(self.info.clone()) {
            Some(ch) => ch.inverse().diagonal().map(f64::sqrt),
            None => DVector::from_element(dim, f64::NAN),
        };
        let n = self.errors.len();
        (
            (0..n).map(|i| twist(&theta, i)).collect(),
            (0..n).map(|i| twist(&sd, i)).collect(),
        )
    }

    /// What it learnt, to start a later run from (`[estimator] start_from`).
    pub fn calibration(&self) -> Calibration {
        Calibration {
            twists: self.errors.iter().map(twist_of).collect(),
            information: self
                .info
                .row_iter()
                .map(|r| r.iter().copied().collect())
                .collect(),
        }
    }

    /// The report of `summary.json`: the identified twists, their spread, the truth of
    /// `scene`, and how well the final model predicts the real contact frame over the run
    /// `recording` (its joint readings, the contact frames of the course replayed).
    pub fn report(&mut self, scene: &Scene, recording: &Recording) -> Result<CalibrationReport> {
        let (twists, sd) = self.identified();
        let s = &scene.scenario;
        let mut course = Trajectory::new(s.trajectory, &scene.path).map_err(setup)?;
        let mut steps = 0;
        let (mut nominal, mut real) = (Data::new(&scene.nominal), Data::new(&scene.real));
        let (mut worst_mm, mut worst_deg) = (0.0f64, 0.0f64);
        let samples = recording.q.chunks_exact(scene.nominal.nq());
        for (time, q) in recording.time_s.iter().zip(samples) {
            // The loop's period k has stepped the trajectory k + 1 times.
            let k = (time / s.run.controller_dt).round() as usize;
            while steps <= k {
                course.step();
                steps += 1;
            }
            let iso_o_k = course.desired(&scene.path).pose;
            let fk = forward_kinematics(&scene.nominal, &mut nominal, q).map_err(setup)?;
            let predicted = self.predict(&fk, false).map_err(setup)?;
            let iso_b_o_nominal = fk.frame_pose(self.flange).map_err(setup)? * self.iso_e_o;
            let fk_real = forward_kinematics(&scene.real, &mut real, q).map_err(setup)?;
            let iso_b_o_real = fk_real.frame_pose(self.flange).map_err(setup)? * self.iso_e_o;
            let (mm, deg) = frame_error(
                &(iso_b_o_nominal * predicted.inverse() * iso_o_k),
                &(iso_b_o_real * iso_o_k),
            );
            worst_mm = worst_mm.max(mm);
            worst_deg = worst_deg.max(deg);
        }
        Ok(CalibrationReport {
            locked_at_s: self.locked_at,
            twists,
            sd,
            truth: true_twists(&scene.nominal, &scene.real, self.bodies),
            course_error_mm: worst_mm,
            course_error_deg: worst_deg,
        })
    }

    /// The correction C(q; θ̂) for the nominal kinematics `nominal`, and (if `jacobian`) its
    /// derivative with respect to θ as a left twist in `self.jac`.
    fn predict(&mut self, nominal: &Kinematics<'_>, jacobian: bool) -> KinResult<Isometry3<f64>> {
        let nominal_object = nominal.frame_pose(self.flange)? * self.iso_e_o;
        let parents = nominal.data().iso_parent_body.iter().take(self.bodies);
        Ok(self.predict_chain(parents.map(to_isometry), &nominal_object, jacobian))
    }

    /// [`Self::predict`] from the nominal body placements `parents` (each in its parent)
    /// and the nominal object pose.
    fn predict_chain(
        &mut self,
        parents: impl Iterator<Item = Isometry3<f64>>,
        nominal_object: &Isometry3<f64>,
        jacobian: bool,
    ) -> Isometry3<f64> {
        // X_θ: the frame after each error twist, then the flange and the object.
        let mut x = self.errors[0];
        self.chain[0] = x;
        for (body, iso_parent_body) in parents.enumerate() {
            x = x * iso_parent_body * self.errors[body + 1];
            self.chain[body + 1] = x;
        }
        let object = x * self.tip_placement * self.iso_e_o;
        if jacobian {
            self.jac.fill(0.0);
            // E_i ← E_i exp(δ): the object moves by exp(Ad_{G⁻¹} δ) on the right, G = chain_i⁻¹
            // object; the correction C = object⁻¹ nominal by exp(-Ad_{G⁻¹} δ) on the left.
            for i in 0..=self.bodies {
                let g_inv = object.inverse() * self.chain[i];
                let block = -adjoint(&g_inv);
                self.jac.fixed_view_mut::<6, 6>(0, 6 * i).copy_from(&block);
            }
        }
        object.inverse() * nominal_object
    }
}

impl CalibratingEstimator<'_> {
    /// A registration `reg` of a profile with the nominal kinematics `nominal` and the
    /// model's prediction `predicted` for it: it joins the open keyframe, or closes it and
    /// opens the next one when it shows new surface; then the estimate is solved again.
    fn update(
        &mut self,
        reg: &Registration,
        nominal: &Kinematics<'_>,
        predicted: &Isometry3<f64>,
        time: f64,
    ) -> Result<()> {
        let p = self.params;
        let info = information_at_origin(reg, reg.rms.max(p.min_sigma));
        let nominal_object =
            nominal.frame_pose(self.flange).map_err(|e| fail(time, e))? * self.iso_e_o;
        // Joins the open keyframe if it shows the same patch and the model moves it there
        // by little (H' = H C(q)⁻¹ C(q_ref)): a transport the model would get wrong by more
        // than a fraction of the bias floor would feed the estimate back into its data.
        let transport = self.open.map(|k| {
            let c_ref = self.predict_placements(&k.nominal_object, false, Placements::Open);
            (k, predicted.inverse() * c_ref)
        });
        let joins = transport.filter(|(k, moved)| {
            let (dw, dv) = (moved.rotation.angle(), moved.translation.vector.norm());
            (reg.centroid - k.centroid).norm() < p.correlation_length
                && dv < p.max_transport
                && dw * p.correlation_length < p.max_transport
        });
        if let Some((open, moved)) = joins {
            let d = log_small(&(reg.transform * moved * open.reference.inverse()));
            let open = self.open.as_mut().expect("joins the open keyframe");
            open.info_sum += info;
            open.weighted_sum += info * d;
        } else {
            self.close_keyframe();
            self.open = Some(Keyframe::new(reg, nominal_object, info));
            self.open_placements.clear();
            let parents = nominal.data().iso_parent_body.iter().take(self.bodies);
            self.open_placements.extend(parents.map(to_isometry));
        }
        let iterations = if self.tracking {
            p.update_iterations
        } else {
            // The lock-on: from the prior, which may be far.
            4 * p.update_iterations.max(5)
        };
        self.solve(iterations)?;
        self.updated = true;
        Ok(())
    }

    /// The χ² of a registration against the prediction: its innovation r = log(H C⁻¹) over
    /// the registration's covariance (bias floor included) plus the prediction's,
    /// `rᵀ (W⁻¹ + J Λ⁻¹ Jᵀ)⁻¹ r = rᵀ W (1 + S W)⁻¹ r`, S = J Λ⁻¹ Jᵀ from the last solve's
    /// Cholesky factor. A registration that slid to a wrong minimum within the gates
    /// (3.21) is far out.
    fn innovation_chi2(
        &mut self,
        reg: &Registration,
        nominal: &Kinematics<'_>,
        predicted: &Isometry3<f64>,
    ) -> KinResult<f64> {
        let p = &self.params;
        let info = information_at_origin(reg, reg.rms.max(p.min_sigma));
        let w = (Matrix6::identity() + info * self.bias)
            .try_inverse()
            .map_or(Matrix6::zeros(), |g| g * info);
        self.predict(nominal, true)?;
        // X = L⁻¹ Jᵀ with Λ = L Lᵀ (the factor `work` holds after a solve): S = Xᵀ X.
        self.gate.copy_from(&self.jac.transpose());
        if self.open.is_none() || !self.work.solve_lower_triangular_mut(&mut self.gate) {
            return Ok(0.0);
        }
        let s: Matrix6<f64> = self
            .gate
            .tr_mul(&self.gate)
            .fixed_view::<6, 6>(0, 0)
            .into_owned();
        let r = log_small(&(reg.transform * predicted.inverse()));
        let m = (Matrix6::identity() + s * w)
            .try_inverse()
            .map_or(Matrix6::zeros(), |g| w * g);
        Ok(r.dot(&(m * r)))
    }

    /// Moves the open keyframe to the closed ones and relinearises them all at the current
    /// estimate.
    fn close_keyframe(&mut self) {
        let Some(open) = self.open.take() else {
            return;
        };
        self.keyframes.push(open);
        self.placements.extend_from_slice(&self.open_placements);
        difference(&self.errors, &self.linearised_at, &mut self.shift);
        if self.shift.amax() > self.params.relinearise_after {
            self.lin_matrix.fill(0.0);
            self.lin_rhs.fill(0.0);
            self.linearised_at.copy_from_slice(&self.errors);
            self.shift.fill(0.0);
            for k in 0..self.keyframes.len() {
                self.linearise(k);
            }
        } else {
            self.linearise(self.keyframes.len() - 1);
        }
    }

    /// Adds closed keyframe `k`, linearised at the current estimate θ, to the normal
    /// equations kept at θ_lin (`shift` = θ ⊖ θ_lin): its gradient there is
    /// g_k(θ) + A_k (θ ⊖ θ_lin) to first order.
    fn linearise(&mut self, k: usize) {
        let keyframe = self.keyframes[k];
        let (h, w, b) = keyframe.measurement(&self.bias);
        let c = self.predict_placements(&keyframe.nominal_object, true, Placements::Closed(k));
        let r = log_small(&(h * c.inverse()));
        let moved = &self.jac * &self.shift;
        self.weighted_jac.gemm(1.0, &w, &self.jac, 0.0);
        self.lin_matrix
            .gemm_tr(1.0, &self.jac, &self.weighted_jac, 1.0);
        self.lin_rhs
            .gemv_tr(1.0, &self.jac, &(w * (r + moved) + b), 1.0);
    }

    /// Gauss-Newton on the prior, the closed keyframes (linearised at `linearised_at`) and
    /// the open keyframe (exactly, at each iterate): `iterations` passes at most.
    fn solve(&mut self, iterations: usize) -> Result<()> {
        let Some(open) = self.open else {
            return Ok(());
        };
        let (h, w, b) = open.measurement(&self.bias);
        for _ in 0..iterations {
            // The prior's and the closed keyframes' gradient at the iterate, from their
            // quadratic models: -Λ₀ (θ ⊖ θ₀) and g_lin - A_lin (θ ⊖ θ_lin).
            difference(&self.errors, &self.prior_errors, &mut self.shift);
            self.rhs.gemv(-1.0, &self.prior_info, &self.shift, 0.0);
            difference(&self.errors, &self.linearised_at, &mut self.shift);
            self.rhs += &self.lin_rhs;
            self.rhs.gemv(-1.0, &self.lin_matrix, &self.shift, 1.0);
            self.work.copy_from(&self.prior_info);
            self.work += &self.lin_matrix;
            // The open keyframe: r = log(H C⁻¹), r(θ + δ) ≈ r - J δ.
            let c = self.predict_placements(&open.nominal_object, true, Placements::Open);
            let r = log_small(&(h * c.inverse()));
            self.weighted_jac.gemm(1.0, &w, &self.jac, 0.0);
            self.work.gemm_tr(1.0, &self.jac, &self.weighted_jac, 1.0);
            self.rhs.gemv_tr(1.0, &self.jac, &(w * r + b), 1.0);
            self.info.copy_from(&self.work);
            let step = self.solve_work()?;
            for (i, e) in self.errors.iter_mut().enumerate() {
                let d = self.rhs.fixed_rows::<6>(6 * i).into_owned();
                *e *= exp_small(&d);
            }
            if step < 1e-12 {
                break;
            }
        }
        Ok(())
    }

    /// [`Self::predict_chain`] at a keyframe's configuration.
    fn predict_placements(
        &mut self,
        nominal_object: &Isometry3<f64>,
        jacobian: bool,
        which: Placements,
    ) -> Isometry3<f64> {
        // Taken out for the call (no allocation), put back after.
        let (store, range) = match which {
            Placements::Open => (std::mem::take(&mut self.open_placements), 0..self.bodies),
            Placements::Closed(k) => (
                std::mem::take(&mut self.placements),
                k * self.bodies..(k + 1) * self.bodies,
            ),
        };
        let c = self.predict_chain(store[range].iter().copied(), nominal_object, jacobian);
        match which {
            Placements::Open => self.open_placements = store,
            Placements::Closed(_) => self.placements = store,
        }
        c
    }

    /// Solves `work · x = rhs` in place (x in `rhs`) by Cholesky, keeping the buffer; returns
    /// the step's largest entry.
    fn solve_work(&mut self) -> Result<f64> {
        let work = std::mem::replace(&mut self.work, DMatrix::zeros(0, 0));
        let dim = self.rhs.len();
        match Cholesky::new(work) {
            Some(ch) => {
                ch.solve_mut(&mut self.rhs);
                self.work = ch.unpack();
                Ok(self.rhs.amax())
            }
            None => {
                self.work = DMatrix::zeros(dim, dim);
                Err(SimError::Setup(
                    "the calibration's information matrix is not positive definite".into(),
                ))
            }
        }
    }
}

/// Which keyframe's body placements.
#[derive(Clone, Copy)]
enum Placements {
    Open,
    Closed(usize),
}

/// The prior of a calibration from nothing: 2 mm / 1° (by default) per twist at the base
/// and the joints, wider for the last, the object's mounting. A rotation about a joint's
/// axis and a translation along it commute with the joint's motion: in the twist after the
/// motion they equal the same in the twist before it, so they are held at zero there
/// (σ = 1e-6): otherwise the estimate wanders along these exact redundancies, which only
/// the prior bounds, and its linearisation with it.
fn default_prior(p: &CalibrationParams, model: &Model, bodies: usize) -> DMatrix<f64> {
    let dim = 6 * (model.nq() + 1);
    let mut info = DMatrix::from_fn(dim, dim, |i, j| {
        if i != j {
            return 0.0;
        }
        let (rotation, translation) = if i / 6 == bodies {
            (p.prior_object_rotation, p.prior_object_translation)
        } else {
            (p.prior_rotation, p.prior_translation)
        };
        let sd = if i % 6 < 3 { rotation } else { translation };
        1.0 / (sd * sd)
    });
    let held = 1.0 / (1e-6f64 * 1e-6);
    for (j, joint) in model.joints().iter().take(bodies).enumerate() {
        let a = joint.axis();
        let block = a * a.transpose() * held;
        let o = 6 * (j + 1);
        for start in [o, o + 3] {
            let mut view = info.fixed_view_mut::<3, 3>(start, start);
            view += block;
        }
    }
    info
}

/// `out` = θ ⊖ θ₀: per twist the right difference log(E₀⁻¹ E) (first order).
fn difference(errors: &[Isometry3<f64>], from: &[Isometry3<f64>], out: &mut DVector<f64>) {
    for (i, (e, e0)) in errors.iter().zip(from).enumerate() {
        out.fixed_rows_mut::<6>(6 * i)
            .copy_from(&log_small(&(e0.inverse() * e)));
    }
}

/// The small transform of a twist [ω; v] (the inverse of [`log_small`] to first order).
fn exp_small(d: &Vector6<f64>) -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(d[3], d[4], d[5]),
        Vector3::new(d[0], d[1], d[2]),
    )
}

impl CalibratingEstimator<'_> {
    /// A registration far from the answer: exact point-to-point ICP first (closest points
    /// and Kabsch, which cannot slide off along a weakly constrained direction the way a
    /// point-to-plane step from wrong correspondences can), then the scenario's variant
    /// from its result; both with the acquisition's wide gates.
    fn acquire(&mut self, guess: &Isometry3<f64>) -> scanservo_icp::Result<Registration> {
        let coarse = IcpParams {
            variant: Variant::ExactPointToPoint,
            ..self.acquire
        };
        let first = register(self.target, &self.points, guess, &coarse, &mut self.ws)?;
        let start = if first.status.has_estimate() {
            first.transform
        } else {
            *guess
        };
        let fine = register(
            self.target,
            &self.points,
            &start,
            &self.acquire,
            &mut self.ws,
        )?;
        Ok(Registration {
            iterations: first.iterations + fine.iterations,
            ..fine
        })
    }
}

/// Translations (m, in O) tried around the acquisition's best guess in turn, one per
/// profile: a cold start 15-25 mm off may converge to a wrong minimum (the profile slid
/// along the surface, RMS far above the noise), from which warm starts never leave.
const HYPOTHESES: [[f64; 3]; 13] = [
    [0.0, 0.0, 0.0],
    [0.01, 0.0, 0.0],
    [-0.01, 0.0, 0.0],
    [0.0, 0.01, 0.0],
    [0.0, -0.01, 0.0],
    [0.0, 0.0, 0.01],
    [0.0, 0.0, -0.01],
    [0.02, 0.0, 0.0],
    [-0.02, 0.0, 0.0],
    [0.0, 0.02, 0.0],
    [0.0, -0.02, 0.0],
    [0.0, 0.0, 0.02],
    [0.0, 0.0, -0.02],
];

impl CalibratingEstimator<'_> {
    /// The start of the next acquisition attempt: the best registration so far (or the
    /// model's prediction `predicted`) moved by the next of [`HYPOTHESES`].
    fn hypothesis(&mut self, predicted: Isometry3<f64>) -> Isometry3<f64> {
        let base = self.acquisition_best.map_or(predicted, |(_, t)| t);
        let [x, y, z] = HYPOTHESES[self.attempts % HYPOTHESES.len()];
        self.attempts += 1;
        Isometry3::translation(x, y, z) * base
    }
}

impl Estimator for CalibratingEstimator<'_> {
    fn measure(&mut self, m: &ProfileMeasurement<'_>) -> Result<IcpRecord> {
        m.points_in_o(&mut self.points);
        let started = Instant::now();
        let locked = self.tracking;
        let predicted = self
            .predict(m.nominal, false)
            .map_err(|e| fail(m.time, e))?;
        let guess = if locked {
            predicted
        } else {
            self.hypothesis(predicted)
        };
        let reg = if locked {
            register(self.target, &self.points, &guess, &self.icp, &mut self.ws)
        } else {
            self.acquire(&guess)
        }
        .map_err(|e| fail(m.time, e))?;
        let good = reg.status.has_estimate();
        let consistent = !(locked && good) || {
            let chi2 = self
                .innovation_chi2(&reg, m.nominal, &predicted)
                .map_err(|e| fail(m.time, e))?;
            chi2 <= self.params.gate_chi2
        };
        if locked && good && consistent {
            self.update(&reg, m.nominal, &predicted, m.time)?;
            self.misses = 0;
        } else if locked {
            self.misses += 1;
            if self.misses >= self.params.lose_lock_after {
                // Acquire again from the prediction; the model learnt so far stays.
                self.tracking = false;
                self.acquisition_best = None;
                self.attempts = 0;
            }
        } else if good {
            if self.acquisition_best.is_none_or(|(rms, _)| reg.rms < rms) {
                self.acquisition_best = Some((reg.rms, reg.transform));
            }
            let converged = reg.status == scanservo_icp::Status::Converged;
            if converged && reg.rms < self.params.lock_rms {
                self.update(&reg, m.nominal, &predicted, m.time)?;
                self.locked_at.get_or_insert(m.time);
                self.tracking = true;
                self.misses = 0;
            }
        }
        Ok(IcpRecord {
            time_s: m.time,
            points: self.points.len(),
            iterations: reg.iterations,
            status: reg.status,
            latency_us: started.elapsed().as_secs_f64() * 1e6,
        })
    }

    fn finish(
        &mut self,
        scene: &Scene,
        recording: &Recording,
    ) -> Result<Option<(CalibrationReport, Calibration)>> {
        Ok(Some((self.report(scene, recording)?, self.calibration())))
    }

    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>) -> Estimate {
        // Before the first lock-on nothing is known: no correction.
        if self.locked_at.is_none() {
            return Estimate {
                correction: FilteredPose {
                    pose: Isometry3::identity(),
                    velocity: Vector3::zeros(),
                    angular_velocity: Vector3::zeros(),
                },
                covariance: None,
            };
        }
        // A prediction that fails (a non-finite reading) keeps the last one: the plant's
        // state checks end the run with the culprit.
        let model = match self.predict(nominal, false) {
            Ok(p) => p,
            Err(_) => self.last.map_or(Isometry3::identity(), |(_, p)| p),
        };
        if let Some((t0, m0)) = self.last
            && time > t0
        {
            let dt = time - t0;
            if self.updated {
                // θ̂ changed: the output continues from where the old model would be now
                // (its last pose moved by its rates), the step is blended in.
                let (v, w) = self.rates;
                let old_here = Isometry3::from_parts(
                    (m0.translation.vector + v * dt).into(),
                    UnitQuaternion::from_scaled_axis(w * dt) * m0.rotation,
                );
                self.offset = log_small(&(exp_small(&self.offset) * old_here * model.inverse()));
            } else {
                // Rates of C(q(t); θ̂) at fixed θ̂.
                let velocity = (model.translation.vector - m0.translation.vector) / dt;
                let angular = (model.rotation * m0.rotation.inverse()).scaled_axis() / dt;
                self.rates = (velocity, angular);
            }
            let tau = self.params.output_time_constant;
            self.offset *= if tau > 0.0 { (-dt / tau).exp() } else { 0.0 };
        }
        let pose = exp_small(&self.offset) * model;
        let decay = if self.params.output_time_constant > 0.0 {
            -self.offset / self.params.output_time_constant
        } else {
            Vector6::zeros()
        };
        self.updated = false;
        self.last = Some((time, model));
        Estimate {
            correction: FilteredPose {
                pose,
                velocity: self.rates.0 + decay.fixed_rows::<3>(3),
                angular_velocity: self.rates.1 + decay.fixed_rows::<3>(0),
            },
            covariance: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// Before any registration the estimator knows nothing: no error, the prior's spread,
    /// one twist for the base and one per joint; a rotation about a joint's axis and a
    /// translation along it are held in the twist after its motion.
    #[test]
    fn nothing_is_identified_before_a_registration() {
        let scene = Scene::new(&Scenario::preset("estimation").unwrap()).unwrap();
        let est = CalibratingEstimator::new(&scene);
        assert_eq!(est.locked_at(), None);
        let (twists, sd) = est.identified();
        assert_eq!(twists.len(), scene.nominal.nq() + 1);
        let p = CalibrationParams::default();
        for (i, (t, s)) in twists.iter().zip(&sd).enumerate() {
            assert_eq!(t, &[0.0; 6]);
            let (r, v) = if i == scene.nominal.nq() {
                (p.prior_object_rotation, p.prior_object_translation)
            } else {
                (p.prior_rotation, p.prior_translation)
            };
            // The iiwa's axes are the joint frames' z.
            let held = i > 0 && scene.nominal.joints()[i - 1].axis().z.abs() == 1.0;
            for (k, got) in s.iter().enumerate() {
                let want = if k < 3 { r } else { v };
                if held && k % 3 == 2 {
                    assert!(*got < 1.001e-6, "twist {i}[{k}]: {got}");
                } else {
                    assert!((got - want).abs() < 1e-9 * want, "twist {i}[{k}]: {got}");
                }
            }
        }
    }

    /// The true twists of a scene's kinematic errors predict its true correction exactly,
    /// at configurations far from the start: the model covers (2.25) and the truth in the
    /// report is right.
    #[test]
    fn true_twists_predict_the_true_correction() {
        let mut scenario = Scenario::preset("estimation").unwrap();
        // Errors at every joint, placements and offsets.
        scenario.robot.model_error_d_y = vec![1e-3, -2e-3, 1.5e-3, 2e-3, -1e-3, 0.5e-3, -1.5e-3];
        scenario.robot.model_error_q_deg = vec![0.5, -1.0, 0.8, 1.0, -0.7, 0.3, 1.0];
        let scene = Scene::new(&scenario).unwrap();
        let mut est = CalibratingEstimator::new(&scene);
        let truth = true_twists(&scene.nominal, &scene.real, est.bodies);
        est.errors = truth.iter().map(transform_of).collect();
        let (mut nominal, mut real) = (Data::new(&scene.nominal), Data::new(&scene.real));
        for k in 0..5 {
            let q: Vec<f64> = scene
                .q0
                .iter()
                .enumerate()
                .map(|(i, q)| q + 0.5 * ((3 * k + i) as f64).sin())
                .collect();
            let fk = forward_kinematics(&scene.nominal, &mut nominal, &q).unwrap();
            let predicted = est.predict(&fk, false).unwrap();
            let o_nominal = fk.frame_pose(est.flange).unwrap() * est.iso_e_o;
            let fk_real = forward_kinematics(&scene.real, &mut real, &q).unwrap();
            let o_real = fk_real.frame_pose(est.flange).unwrap() * est.iso_e_o;
            let truth = o_real.inverse() * o_nominal;
            let e = log_small(&(truth * predicted.inverse()));
            assert!(e.norm() < 1e-12, "q #{k}: {e}");
            // ... and the model error there is of the size the twists must explain.
            assert!(truth.translation.vector.norm() > 1e-3);
        }
    }

    /// The Jacobian of the correction with respect to the error twists agrees with central
    /// differences of the prediction, at a random configuration and random errors.
    #[test]
    fn jacobian_matches_finite_differences() {
        let scene = Scene::new(&Scenario::preset("estimation").unwrap()).unwrap();
        let mut est = CalibratingEstimator::new(&scene);
        let q: Vec<f64> = scene
            .q0
            .iter()
            .enumerate()
            .map(|(i, q)| q + 0.1 * (i as f64).sin())
            .collect();
        let mut data = Data::new(&scene.nominal);
        let fk = forward_kinematics(&scene.nominal, &mut data, &q).unwrap();
        // Errors of a real arm's size (mm, about a degree) at every twist.
        for (i, e) in est.errors.iter_mut().enumerate() {
            let f = i as f64;
            *e = Isometry3::new(
                Vector3::new(1e-3 * f.sin(), -2e-3 * f.cos(), 1.5e-3),
                Vector3::new(0.01 * f.cos(), 0.015, -0.012 * f.sin()),
            );
        }
        let c0 = est.predict(&fk, true).unwrap();
        let jac = est.jac.clone();
        let h = 1e-6;
        for k in 0..jac.ncols() {
            let (i, axis) = (k / 6, k % 6);
            let base = est.errors[i];
            let mut moved = |sign: f64| {
                let mut d = Vector6::zeros();
                d[axis] = sign * h;
                let step = Isometry3::new(
                    Vector3::new(d[3], d[4], d[5]),
                    Vector3::new(d[0], d[1], d[2]),
                );
                est.errors[i] = base * step;
                let c = est.predict(&fk, false).unwrap();
                est.errors[i] = base;
                log_small(&(c * c0.inverse()))
            };
            let d = (moved(1.0) - moved(-1.0)) / (2.0 * h);
            let col = jac.column(k);
            // Exact at the current errors (a right perturbation): only the differences'
            // truncation and the small-angle log remain.
            assert!(
                (d - col).norm() <= 1e-6 * col.norm().max(1e-3),
                "column {k}: {d} vs {col}"
            );
        }
    }
}
