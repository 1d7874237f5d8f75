//! The numbers of `summary.json`, and the calibrating estimator's report in it.

use serde::{Deserialize, Serialize};

use crate::faults::FaultReport;
use crate::scenario::ComputeTime;

/// The numbers of `summary.json`. Error maxima and RMS values are taken over t >= T_init
/// (the motion and the final rest); the series in [`crate::Recording`] cover the whole run.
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
    /// The registrations' compute time by what they were for (wall clock: differs from
    /// run to run and machine to machine).
    pub compute: ComputeReport,
    /// The total error over each section of a drawn course (its passes, turns, segments;
    /// none for a line), over t >= T_init.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sections: Vec<SectionSummary>,
    /// Where the run was stopped because the estimator was blind for longer than
    /// `estimator.max_blind_s` (absent if it ran to its end).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped: Option<StopReport>,
}

/// A run stopped because no registration was used for too long (`summary.stopped`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StopReport {
    /// When the motion began to decelerate (s).
    pub at_s: f64,
    /// For how long no registration had been used then (s).
    pub blind_s: f64,
    /// The arc length along the course where the desired motion came to rest (m).
    pub rest_at_m: f64,
}

impl Summary {
    /// The summary with what measures the machine rather than the run zeroed (the wall
    /// time, the real-time factor, the registrations' compute times): what two runs of
    /// one scenario share.
    pub fn machine_independent(&self) -> Self {
        let mut s = self.clone();
        s.wall_time_s = 0.0;
        s.realtime_factor = 0.0;
        s.icp_median_latency_us = 0.0;
        for m in [
            &mut s.compute.acquisition,
            &mut s.compute.tracking,
            &mut s.compute.slip,
        ] {
            (m.median_us, m.p99_us, m.max_us, m.over_budget) = (0.0, 0.0, 0.0, 0);
        }
        s
    }
}

/// The registrations' compute time (`summary.json`'s `compute`), by mode.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct ComputeReport {
    /// What a registration is counted against (µs): the calibrating estimator's budget
    /// (`[estimator] budget_us`, one scan period unless set), the others' one scan period.
    pub budget_us: f64,
    /// Whether the times are the wall clock's or the cost model's (`[loop] icp_compute`).
    #[serde(default)]
    pub time: ComputeTime,
    /// Registrations while finding the workpiece (lock-on, re-locking).
    pub acquisition: ModeCompute,
    /// Registrations while following it.
    pub tracking: ModeCompute,
    /// Registrations while measuring a slip.
    pub slip: ModeCompute,
    /// Profiles not registered: taken while a registrar that takes one at a time was
    /// still busy (`[loop] icp_one_at_a_time`; as `faults.busy_profiles`).
    pub not_registered: usize,
}

/// The compute time of one mode's registrations.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct ModeCompute {
    /// Registrations.
    pub profiles: usize,
    /// Median compute time (µs; 0 without any).
    pub median_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// Largest (µs).
    pub max_us: f64,
    /// Registrations that took longer than the budget.
    pub over_budget: usize,
}

impl ModeCompute {
    /// From the compute times `us` (sorted in place) against `budget_us`.
    pub fn of(us: &mut [f64], budget_us: f64) -> Self {
        us.sort_by(f64::total_cmp);
        let n = us.len();
        if n == 0 {
            return Self::default();
        }
        let at = |q: f64| us[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        Self {
            profiles: n,
            median_us: us[n / 2],
            p99_us: at(0.99),
            max_us: us[n - 1],
            over_budget: us.iter().filter(|&&t| t > budget_us).count(),
        }
    }
}

/// The total error over one section of the course (`summary.json`'s `sections`).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SectionSummary {
    /// `pass 3`, `turn 3`, `segment 0`.
    pub name: String,
    /// Where it starts along the course (m).
    pub from_m: f64,
    /// Where it ends (m).
    pub to_m: f64,
    /// Largest total error while the desired contact point was on it (mm).
    pub max_total_error_mm: f64,
    /// Largest total error (deg).
    pub max_total_error_deg: f64,
    /// RMS of the total error (mm).
    pub rms_total_error_mm: f64,
}

/// What the calibrating estimator identified (`summary.json`'s `calibration`).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct CalibrationReport {
    /// When the estimator locked on (s).
    pub locked_at_s: Option<f64>,
    /// The identified error twists `[ωx, ωy, ωz, vx, vy, vz]` (rad, m), as in
    /// [`scanservo_estimation::Calibration`].
    pub twists: Vec<[f64; 6]>,
    /// Their standard deviations (the prior's where the course says nothing).
    pub sd: Vec<[f64; 6]>,
    /// The identified joint compliances (rad/Nm or m/N; empty if not identified).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub compliance: Vec<f64>,
    /// Their standard deviations.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub compliance_sd: Vec<f64>,
    /// The real arm's (simulation only): what the readings miss of an elastic joint's
    /// deflection, 1/K - 1/K̂ with the torque sensors' compensation, 1/K without; 0 for
    /// rigid joints.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub compliance_truth: Vec<f64>,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_the_budget_of_a_known_sample() {
        // 1 .. 100 µs, shuffled.
        let mut us: Vec<f64> = (1..=100).map(|k| ((k * 37) % 100 + 1) as f64).collect();
        let m = ModeCompute::of(&mut us, 90.0);
        assert_eq!(
            (m.profiles, m.median_us, m.p99_us, m.max_us, m.over_budget),
            (100, 51.0, 99.0, 100.0, 10)
        );
        assert_eq!(ModeCompute::of(&mut [], 1.0), ModeCompute::default());
        let one = ModeCompute::of(&mut [7.0], 5.0);
        assert_eq!(
            (one.median_us, one.p99_us, one.max_us, one.over_budget),
            (7.0, 7.0, 7.0, 1)
        );
    }
}
