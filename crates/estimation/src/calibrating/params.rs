//! The settings of the calibrating estimator and the calibration it writes and reads.

use nalgebra::{Cholesky, DMatrix};
use serde::{Deserialize, Serialize};

use crate::error::{EstimationError, Result};

/// Settings of the [`super::CalibratingEstimator`] (`[estimator.calibration]` in a scenario),
/// one table per part of the estimator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationParams {
    /// The prior of a calibration from nothing.
    pub prior: PriorParams,
    /// How registrations are weighted and merged into keyframes.
    pub keyframes: KeyframeParams,
    /// The Gauss-Newton solve for θ̂.
    pub solve: SolveParams,
    /// Acquisition until a registration locks on.
    pub acquisition: AcquisitionParams,
    /// Tracking: which registrations are used, when a lock is lost or confirmed.
    pub tracking: TrackingParams,
    /// What the controller gets.
    pub output: OutputParams,
    /// The joints' compliance.
    pub compliance: ComplianceParams,
}

/// The prior of a calibration from nothing (`[estimator.calibration.prior]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorParams {
    /// Prior standard deviation of the translation of the error twists at the base and the
    /// joints (m). Default 2e-3.
    pub translation: f64,
    /// Prior standard deviation of their rotation (rad). Default 1 deg.
    pub rotation: f64,
    /// Prior standard deviation of the translation of the last twist, after the flange's
    /// joint: a constant correction of the object pose (mounting, tool), where the part of
    /// the error that does not change with q goes (m). Default 0.05.
    pub object_translation: f64,
    /// Its rotation (rad). Default 10 deg.
    pub object_rotation: f64,
}

impl Default for PriorParams {
    fn default() -> Self {
        Self {
            translation: 2e-3,
            rotation: 1f64.to_radians(),
            object_translation: 0.05,
            object_rotation: 10f64.to_radians(),
        }
    }
}

/// How registrations are weighted and merged into keyframes (`[estimator.calibration.keyframes]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeyframeParams {
    /// Floor of a registration's residual standard deviation when weighting it (m), so a
    /// noise-free profile does not count infinitely. Default 5e-6.
    pub min_sigma: f64,
    /// A bias every registration of the same patch shares (mesh faceting, correspondence
    /// approximations): translation (m). Default 5e-6.
    pub bias_sigma_translation: f64,
    /// Rotation (rad). Default 1e-4.
    pub bias_sigma_rotation: f64,
    /// How far a profile must move across the part to be a new, independent measurement
    /// (m); nearer ones count in proportion. Default 1e-3.
    pub correlation_length: f64,
    /// How far the model may move a registration to its keyframe's configuration, the
    /// predicted change of the correction between the two (m; a rotation counts by its
    /// effect over `keyframes.correlation_length`). Default 2e-5: the model's error on such a move is
    /// far below the bias floor.
    pub max_transport: f64,
    /// The closed keyframes kept and relinearised at the estimate, the most recent ones:
    /// older ones are folded into one quadratic, a quarter of this at a time, each
    /// linearised at the estimate when it leaves, which bounds the memory and the cost of a
    /// relinearisation (about 2.7 µs per keyframe on one core). Default 4096, about 40 s
    /// of course at the default `max_transport`: the folded quadratic holds only near the
    /// estimate it was taken at, and the estimate still moves by 1e-2 along directions
    /// the course barely constrains, where a window of 256 lost 1 random scenario of 30
    /// (docs/estimation.md). At least 4.
    pub window: usize,
}

impl Default for KeyframeParams {
    fn default() -> Self {
        Self {
            min_sigma: 5e-6,
            bias_sigma_translation: 5e-6,
            bias_sigma_rotation: 1e-4,
            correlation_length: 1e-3,
            max_transport: 2e-5,
            window: 4096,
        }
    }
}

/// The Gauss-Newton solve for θ̂ (`[estimator.calibration.solve]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolveParams {
    /// Gauss-Newton passes of one update (at the lock-on 4 x max(this, 5)). Default 1: the
    /// estimate changes little from one profile to the next, so the solves of consecutive
    /// profiles continue one iteration (3 passes gave the same errors at 1.6x the cost).
    pub update_iterations: usize,
    /// The closed keyframes' normal equations are kept at one linearisation point and
    /// rebuilt at the estimate when it has moved from there by more than this (largest
    /// entry of the difference, rad or m). Default 1e-3.
    pub relinearise_after: f64,
    /// A relinearisation of more keyframes than this is spread over the next profiles,
    /// this many per profile (about 2.7 µs each on one core), the solves going on with the
    /// normal equations they have until it is done. Default 64 (32 gave a p99 per profile
    /// of 140 against 210 µs, and a third more of the error a late result adds); at least
    /// 1.
    pub relinearise_per_profile: usize,
}

impl Default for SolveParams {
    fn default() -> Self {
        Self {
            update_iterations: 1,
            relinearise_after: 1e-3,
            relinearise_per_profile: 64,
        }
    }
}

/// Acquisition until a registration locks on (`[estimator.calibration.acquisition]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AcquisitionParams {
    /// ICP iterations before lock-on. Default 100.
    pub iterations: usize,
    /// Translation gate (3.21) before lock-on (m). Default 0.1.
    pub max_translation: f64,
    /// Rotation gate (3.21) before lock-on (rad). Default π (none): from a large offset the
    /// iteration passes rotations far beyond the answer on its way (the thesis's 5° gate
    /// rejects those runs); the lock-on test judges the result instead.
    pub max_rotation: f64,
    /// The ICP's `prior` before lock-on (toward the last attempt). Default 1e-3.
    pub prior: f64,
    /// The ICP's `damping` before lock-on and while a slip is measured, where the start
    /// may be millimetres off (the tracking's is the scenario's `icp.damping`). Default 3.
    pub damping: f64,
    /// A registration locks on when it converged with an RMS residual below this (m): about
    /// three times the scanner's noise (σ = 65 µm gives an RMS near 51 µm), so a profile
    /// that slid to a wrong minimum (RMS of 0.2 mm and more) does not. Default 1.5e-4.
    pub lock_rms: f64,
}

impl Default for AcquisitionParams {
    fn default() -> Self {
        Self {
            iterations: 100,
            max_translation: 0.1,
            max_rotation: std::f64::consts::PI,
            prior: 1e-3,
            damping: 3.0,
            lock_rms: 1.5e-4,
        }
    }
}

/// Tracking: which registrations are used, when a lock is lost or confirmed (`[estimator.calibration.tracking]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackingParams {
    /// A tracked registration whose RMS residual exceeds this many times `acquisition.lock_rms`, or
    /// this many times the recent used ones' (their running mean over about 50, at least
    /// `lock_rms / 3`), is not used: the prediction no longer
    /// fits the profile (the workpiece moved in its holder, the registration slid off). The
    /// RMS of a profile of hundreds of points varies by a few per cent, so a slip of a
    /// tenth of a millimetre along the surface, which the χ² gate lets through where the
    /// profile barely constrains it, loses the lock and is measured instead of being
    /// learnt as a change of the arm. Default 1.5.
    pub rms_ratio: f64,
    /// A registration whose χ² against the prediction (its own covariance and the
    /// prediction's, six degrees of freedom) exceeds this is not used, and counts as a
    /// failure: against gross outliers (a profile slid to a wrong minimum within the gates
    /// (3.21)). The covariances are optimistic (a registration's median χ² against the truth
    /// is near 7 where 5.3 is expected, and the prediction's spread assumes the bias floor),
    /// so a tight gate rejects good registrations of noise-free profiles. Default 1000.
    pub gate_chi2: f64,
    /// After this many registrations in a row without an estimate the lock is lost and
    /// acquisition starts again. After a lock held `tracking.confirm_lock`, the profiles tracking
    /// rejects are also registered from the prediction as a slip's, and until 30 of them
    /// fit (a slip detected, or not) only those that fit neither way count. Default 40.
    pub lose_lock_after: usize,
    /// A lock lost within this time (s) of its lock-on is forgotten (its keyframes and
    /// estimate): it was a wrong minimum that passed the lock-on test. Default 1.
    pub confirm_lock: f64,
}

impl Default for TrackingParams {
    fn default() -> Self {
        Self {
            rms_ratio: 1.5,
            gate_chi2: 1000.0,
            lose_lock_after: 40,
            confirm_lock: 1.0,
        }
    }
}

/// What the controller gets (`[estimator.calibration.output]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputParams {
    /// A change of the estimate reaches the output with this time constant (s): a step of
    /// the correction where θ̂ changed would be a step of the controller's target. 0: at
    /// once. Default 0.02.
    pub time_constant: f64,
    /// A lock-on's step from the correction given before it reaches the output with this
    /// time constant (s), ending after four of them (an exponential lowered to end: a
    /// lock that long before T_init leaves none of its step there), and a lock that is
    /// forgotten leaves its last correction held until the next: on an elastic arm a step
    /// of centimetres at once swings the joints into deflections the rigid prediction does
    /// not have, which lose the lock again. 0: steps at once, and no correction without a
    /// lock. Default 0.
    pub lock_on_time_constant: f64,
    /// The controller uses the calibrated model (the nominal one with the identified
    /// errors) once locked on, so its Jacobian and J̇ q̇ include how the correction changes
    /// with q; false: it fuses the correction with the nominal model's output (4.14)-(4.17)
    /// as for the thesis's estimator. Default true.
    pub calibrated_control: bool,
    /// The calibrated model follows θ̂ with this time constant (s). Its dynamics are the
    /// controller's too: a change of them is a step of the torques that the PID's
    /// integrator had settled, so it must be slow against the integrator (poles at 30/s);
    /// the residual carries what the lagging kinematics miss. Default 0.3
    /// (docs/estimation.md has the measurements).
    pub model_time_constant: f64,
}

impl Default for OutputParams {
    fn default() -> Self {
        Self {
            time_constant: 0.02,
            lock_on_time_constant: 0.0,
            calibrated_control: true,
            model_time_constant: 0.3,
        }
    }
}

/// The joints' compliance (`[estimator.calibration.compliance]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ComplianceParams {
    /// Prior standard deviation of each joint's compliance (rad/Nm, m/N for a prismatic
    /// joint): the link lags its position reading by this times its torque reading, as an
    /// elastic joint's does (what a torque sensor's compensation leaves of it, or all of
    /// it). 0: not identified, the joints are taken as rigid. Default 0.
    pub prior: f64,
    /// The torque readings of the correction given to the controller pass a low-pass of
    /// this time constant (s) before the compliances deflect the joints by them. Default
    /// 0.05.
    pub time_constant: f64,
    /// Whether the torques that deflect the joints of the correction add to the readings'
    /// low-pass the high-pass of the torques the loop expects along the desired motion
    /// (a complementary filter: the readings' mean, the model's lead, neither's lag or
    /// the arm's vibration). Without expected torques the low-pass alone. Default true.
    pub feedforward: bool,
}

impl Default for ComplianceParams {
    fn default() -> Self {
        Self {
            prior: 0.0,
            time_constant: 0.05,
            feedforward: true,
        }
    }
}

impl CalibrationParams {
    /// Checks every field; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, v: String, why: &str| {
            Err(EstimationError::Config(format!(
                "`estimator.calibration.{key}` = {v}: {why}"
            )))
        };
        let positive = [
            ("prior.translation", self.prior.translation),
            ("prior.rotation", self.prior.rotation),
            ("prior.object_translation", self.prior.object_translation),
            ("prior.object_rotation", self.prior.object_rotation),
            ("keyframes.min_sigma", self.keyframes.min_sigma),
            (
                "keyframes.bias_sigma_translation",
                self.keyframes.bias_sigma_translation,
            ),
            (
                "keyframes.bias_sigma_rotation",
                self.keyframes.bias_sigma_rotation,
            ),
            (
                "keyframes.correlation_length",
                self.keyframes.correlation_length,
            ),
            ("acquisition.lock_rms", self.acquisition.lock_rms),
            ("tracking.rms_ratio", self.tracking.rms_ratio),
            ("tracking.gate_chi2", self.tracking.gate_chi2),
            ("keyframes.max_transport", self.keyframes.max_transport),
            ("solve.relinearise_after", self.solve.relinearise_after),
            (
                "acquisition.max_translation",
                self.acquisition.max_translation,
            ),
            ("acquisition.max_rotation", self.acquisition.max_rotation),
        ];
        if let Some((key, v)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return bad(key, v.to_string(), "must be positive and finite");
        }
        let non_negative = [
            ("output.time_constant", self.output.time_constant),
            (
                "output.lock_on_time_constant",
                self.output.lock_on_time_constant,
            ),
            (
                "output.model_time_constant",
                self.output.model_time_constant,
            ),
            ("tracking.confirm_lock", self.tracking.confirm_lock),
            ("compliance.prior", self.compliance.prior),
            ("compliance.time_constant", self.compliance.time_constant),
            ("acquisition.prior", self.acquisition.prior),
            ("acquisition.damping", self.acquisition.damping),
        ];
        if let Some((key, v)) = non_negative
            .iter()
            .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
        {
            return bad(key, v.to_string(), "must be finite and at least 0");
        }
        let counts = [
            ("acquisition.iterations", self.acquisition.iterations),
            ("solve.update_iterations", self.solve.update_iterations),
            ("tracking.lose_lock_after", self.tracking.lose_lock_after),
            (
                "solve.relinearise_per_profile",
                self.solve.relinearise_per_profile,
            ),
        ];
        if let Some((key, v)) = counts.iter().find(|(_, v)| *v == 0) {
            return bad(key, v.to_string(), "must be at least 1");
        }
        if self.keyframes.window < 4 {
            let v = self.keyframes.window.to_string();
            return bad("keyframes.window", v, "must be at least 4");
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
    /// The joints' compliances (rad/Nm or m/N; empty where they were not identified,
    /// `compliance.prior` 0).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub compliance: Vec<f64>,
    /// The information matrix of the error state (a twist applied on the right of each
    /// error, then the compliances), row by row, 6 per twist and one per compliance.
    pub information: Vec<Vec<f64>>,
}

impl Calibration {
    /// Reads a `calibration.json`; the error names the file.
    pub fn load(path: &str) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            EstimationError::Config(format!("`estimator.start_from` = {path:?}: {e}"))
        })?;
        serde_json::from_str(&text)
            .map_err(|e| EstimationError::Config(format!("`estimator.start_from` = {path:?}: {e}")))
    }

    /// Checks that it fits an arm with `twists` error twists and `compliances` identified
    /// joint compliances: the sizes, finite values, a symmetric positive definite
    /// information matrix.
    pub fn check(&self, twists: usize, compliances: usize) -> Result<()> {
        let bad = |why: String| {
            Err(EstimationError::Config(format!(
                "`estimator.start_from`: {why}"
            )))
        };
        let dim = 6 * twists + compliances;
        if self.twists.len() != twists {
            return bad(format!(
                "{} error twists, the arm has {twists} (the base and each joint)",
                self.twists.len()
            ));
        }
        if self.compliance.len() != compliances {
            return bad(format!(
                "{} joint compliances, the scenario identifies {compliances} \
                 (`estimator.calibration.compliance.prior` > 0: one per joint up to the flange)",
                self.compliance.len()
            ));
        }
        if !self.compliance.iter().all(|c| c.is_finite()) {
            return bad("a joint compliance is not finite".into());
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

    /// [`Self::information`] as a matrix.
    pub fn information_matrix(&self) -> DMatrix<f64> {
        let dim = self.information.len();
        DMatrix::from_fn(dim, dim, |i, j| self.information[i][j])
    }
}
