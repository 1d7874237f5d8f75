//! What a run gives back: the numbers of `summary.json` and the run's result.

use scanservo_estimation::Calibration;
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::evaluation::CalibrationReport;
use crate::faults::FaultReport;
use crate::recorder::Recording;

/// The numbers of `summary.json`. Error maxima and RMS values are taken over t >= T_init
/// (the motion and the final rest); the series in [`Recording`] cover the whole run.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    /// Preset name.
    pub preset: String,
    /// Seed.
    pub seed: u64,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// sim / wall.
    pub realtime_factor: f64,
    /// Controller steps.
    pub controller_steps: usize,
    /// Steps where a torque hit its limit.
    pub torque_clamped_steps: usize,
    /// ICP runs.
    pub icp_runs: usize,
    /// ICP runs rejected, degenerate or with too few points.
    pub icp_rejected: usize,
    /// Mean ICP iterations.
    pub icp_mean_iterations: f64,
    /// Mean valid points per profile.
    pub icp_mean_points: f64,
    /// Median ICP compute time (µs).
    pub icp_median_latency_us: f64,
    /// Max model error (mm).
    pub max_model_error_mm: f64,
    /// Max model error (deg).
    pub max_model_error_deg: f64,
    /// RMS model error (mm).
    pub rms_model_error_mm: f64,
    /// Max pose-estimation error (mm).
    pub max_pose_estimation_error_mm: f64,
    /// Max pose-estimation error (deg).
    pub max_pose_estimation_error_deg: f64,
    /// RMS pose-estimation error (mm).
    pub rms_pose_estimation_error_mm: f64,
    /// Max control error (mm).
    pub max_control_error_mm: f64,
    /// Max control error (deg).
    pub max_control_error_deg: f64,
    /// RMS control error (mm).
    pub rms_control_error_mm: f64,
    /// Max total error (mm).
    pub max_total_error_mm: f64,
    /// Max total error (deg).
    pub max_total_error_deg: f64,
    /// RMS total error (mm).
    pub rms_total_error_mm: f64,
    /// ISO 9283 path accuracy AP_p of the contact point: the largest deviation across the
    /// path (the along-path component removed) while moving (mm).
    pub path_accuracy_mm: f64,
    /// Time to lock on: from this time on the pose-estimation error stayed within 1 mm
    /// (s; None if it did not at the end, or without estimation).
    pub lock_time_s: Option<f64>,
    /// What the calibrating estimator identified (None for the others).
    pub calibration: Option<CalibrationReport>,
    /// The faults injected (`[faults]`) and what the estimator made of them.
    pub faults: FaultReport,
}

/// The result of a run: the summary and recording of what ran, also when it failed.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The summary numbers (of the part that ran, if the run stopped early).
    pub summary: Summary,
    /// The recorded series.
    pub recording: Recording,
    /// Why the run stopped early, if it did.
    pub error: Option<SimError>,
    /// What a calibrating estimator learnt, to start a later run from.
    pub calibration: Option<Calibration>,
}

impl RunResult {
    /// A run of `scene` that stopped with `error` before its first period.
    pub(crate) fn not_started(scene: &crate::scene::Scene, error: SimError) -> Self {
        Self {
            summary: Summary {
                preset: scene.scenario.preset.clone(),
                seed: scene.scenario.seed,
                ..Summary::default()
            },
            recording: Recording::default(),
            error: Some(error),
            calibration: None,
        }
    }
}
