//! The estimator study of docs/estimation.md (`scanservo estimator-study`): every estimator
//! on the scenarios that tell them apart (the thesis's, noise only, model errors drawn at
//! random, five times the speed, another tessellation), one closed-loop run per cell.

use std::sync::atomic::{AtomicUsize, Ordering};

use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::{Scenario, Scene, simulate};

/// The estimators compared: a name, the preset, keys on top of it.
pub const ESTIMATORS: [(&str, &str, &str); 3] = [
    ("thesis", "estimation", ""),
    ("precision", "precision", ""),
    (
        "precision, fused control",
        "precision",
        "[estimator.calibration]\noutput.calibrated_control = false\n",
    ),
];

/// Settings of the study.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorStudyConfig {
    /// Scenarios with model errors drawn at random (each joint's d_y in ±2 mm, q offset in
    /// ±1 deg, as Table 5.1's errors). Default 3.
    pub random_draws: usize,
    /// Seed of the draws. Default 1.
    pub seed: u64,
    /// Course length (m); None: the preset's (the thesis's 0.1 m).
    pub course_length: Option<f64>,
}

impl Default for EstimatorStudyConfig {
    fn default() -> Self {
        Self {
            random_draws: 3,
            seed: 1,
            course_length: None,
        }
    }
}

/// One estimator on one scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorStudyRow {
    /// Estimator (see [`ESTIMATORS`]).
    pub estimator: String,
    /// Scenario name.
    pub scenario: String,
    /// The keys the scenario adds to the estimator's preset (TOML): the run is
    /// `scanservo run --preset P --config` a file with these.
    pub keys: String,
    /// Max and RMS total error over t >= T_init (mm, deg).
    pub max_total_error_mm: f64,
    /// Max total error (deg).
    pub max_total_error_deg: f64,
    /// RMS total error (mm).
    pub rms_total_error_mm: f64,
    /// Max pose-estimation error (mm).
    pub max_pose_estimation_error_mm: f64,
    /// Max pose-estimation error (deg).
    pub max_pose_estimation_error_deg: f64,
    /// When the estimate came within 1 mm for good (s); None if never.
    pub lock_time_s: Option<f64>,
    /// Profiles registered and rejected.
    pub profiles: usize,
    /// Registrations rejected.
    pub rejected: usize,
    /// Median compute time per profile, registration and estimator update (µs).
    pub median_us_per_profile: f64,
    /// How the run ended early, if it did (the numbers are up to then).
    pub error: Option<String>,
}

/// The scenarios: name and keys (TOML) on top of an estimator's preset.
pub fn study_scenarios(config: &EstimatorStudyConfig) -> Vec<(String, String)> {
    let mut out = vec![
        ("thesis (§5.3, cube-sphere mesh)".to_string(), String::new()),
        (
            "noise only".to_string(),
            "[loop]\nmodel_error = false\n".to_string(),
        ),
        (
            "5x speed".to_string(),
            "[trajectory]\nspeed = 0.035\n".to_string(),
        ),
        (
            "geodesic mesh".to_string(),
            "[workpiece.generator]\ntessellation = \"geodesic\"\n".to_string(),
        ),
    ];
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(config.seed);
    for k in 0..config.random_draws {
        let d_y: Vec<f64> = (0..7).map(|_| rng.random_range(-2e-3..2e-3)).collect();
        let q_deg: Vec<f64> = (0..7).map(|_| rng.random_range(-1.0..1.0)).collect();
        out.push((
            format!("random model errors #{}", k + 1),
            format!("[robot]\nmodel_error_d_y = {d_y:?}\nmodel_error_q_deg = {q_deg:?}\n"),
        ));
    }
    out
}

/// Runs every estimator on every scenario (in parallel, rayon); `progress` is called with
/// (finished, total) after each run. A run that ends early is a row with its `error`.
pub fn estimator_study(
    config: &EstimatorStudyConfig,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Vec<EstimatorStudyRow>> {
    use rayon::prelude::*;
    if let Some(l) = config.course_length
        && !(l.is_finite() && l > 0.0)
    {
        return Err(SimError::Config(format!(
            "`course_length` = {l}: must be positive and finite"
        )));
    }
    let length = config
        .course_length
        .map_or(String::new(), |l| format!("[trajectory]\nlength = {l}\n"));
    let mut cells = Vec::new();
    for (estimator, preset, estimator_keys) in ESTIMATORS {
        for (name, keys) in study_scenarios(config) {
            cells.push((
                estimator,
                preset,
                name,
                merge_snippets(&[estimator_keys, &keys, &length])?,
            ));
        }
    }
    // Bad keys fail before any run starts.
    let scenes: Vec<Scenario> = cells
        .iter()
        .map(|(_, preset, _, keys)| Scenario::from_toml(keys, preset))
        .collect::<Result<_>>()?;
    let done = AtomicUsize::new(0);
    let total = cells.len();
    cells
        .par_iter()
        .zip(scenes.par_iter())
        .map(|((estimator, _, name, keys), scenario)| {
            let run = simulate(&Scene::new(scenario)?, |_| true);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            let s = &run.summary;
            Ok(EstimatorStudyRow {
                estimator: estimator.to_string(),
                scenario: name.clone(),
                keys: keys.clone(),
                max_total_error_mm: s.max_total_error_mm,
                max_total_error_deg: s.max_total_error_deg,
                rms_total_error_mm: s.rms_total_error_mm,
                max_pose_estimation_error_mm: s.max_pose_estimation_error_mm,
                max_pose_estimation_error_deg: s.max_pose_estimation_error_deg,
                lock_time_s: s.lock_time_s,
                profiles: s.icp_runs,
                rejected: s.icp_rejected,
                median_us_per_profile: s.icp_median_latency_us,
                error: run.error.map(|e| e.to_string()),
            })
        })
        .collect()
}

/// Merges TOML snippets table by table (a later key wins).
fn merge_snippets(parts: &[&str]) -> Result<String> {
    let mut table = toml::Table::new();
    for part in parts {
        let t: toml::Table = toml::from_str(part).map_err(|e| SimError::Config(e.to_string()))?;
        crate::scenario::merge(&mut table, t);
    }
    toml::to_string(&table).map_err(|e| SimError::Config(e.to_string()))
}

/// The rows as a text table, one line per estimator and scenario.
pub fn estimator_study_table(rows: &[EstimatorStudyRow]) -> String {
    let mut out = format!(
        "{:<26} {:<32} {:>9} {:>9} {:>9} {:>8} {:>9} {:>8}\n",
        "estimator", "scenario", "max mm", "max deg", "rms mm", "lock s", "rejected", "us/prof"
    );
    for r in rows {
        let lock = r
            .lock_time_s
            .map_or("never".to_string(), |t| format!("{t:.3}"));
        out += &format!(
            "{:<26} {:<32} {:>9.4} {:>9.4} {:>9.4} {:>8} {:>4}/{:<5} {:>7.0}{}\n",
            r.estimator,
            r.scenario,
            r.max_total_error_mm,
            r.max_total_error_deg,
            r.rms_total_error_mm,
            lock,
            r.rejected,
            r.profiles,
            r.median_us_per_profile,
            r.error
                .as_ref()
                .map_or(String::new(), |e| format!("  ({e})")),
        );
    }
    out
}
