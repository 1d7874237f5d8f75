//! The ICP comparison of thesis §3.4: ten sensor poses around the workpiece, noise-free
//! profiles, each registered without and with the offset `Tz(-5 mm) Ry(2 deg)` in S (3.29);
//! the error metric r = [r_T, r_R] (3.33) from H_E (3.34) per variant.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use scanservo_icp::{IcpParams, Status, Target, Variant, Workspace, register};
use scanservo_scanner::{LineScanner, Mesh, ScannerParams, WorkpieceParams};
use serde::{Deserialize, Serialize};

/// Settings of the study; defaults are Table 3.3.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IcpStudyConfig {
    /// Workpiece generator settings (1e5 triangles by default).
    pub workpiece: WorkpieceParams,
    /// Scanner (Table 2.2); noise is not used in this study.
    pub scanner: ScannerParams,
    /// ICP parameters (Table 3.3) shared by all variants.
    pub icp: IcpParams,
    /// Offset translation d_v along S's z (m). Default -0.005.
    pub offset_translation: f64,
    /// Offset rotation α_v about S's y (rad). Default 2 deg.
    pub offset_rotation: f64,
    /// Number of sensor poses. Default 10.
    pub poses: usize,
    /// Variants to compare.
    pub variants: Vec<Variant>,
    /// Repetitions of each registration for the timing (the result is the same). Default 3.
    pub timing_repeats: usize,
}

impl Default for IcpStudyConfig {
    fn default() -> Self {
        Self {
            workpiece: WorkpieceParams::default(),
            scanner: ScannerParams::default(),
            icp: IcpParams::default(),
            offset_translation: -0.005,
            offset_rotation: 2f64.to_radians(),
            poses: 10,
            variants: Variant::ALL.to_vec(),
            timing_repeats: 3,
        }
    }
}

/// One line of Table 3.4 / 3.5.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IcpStudyRow {
    /// Variant (thesis short name).
    pub variant: String,
    /// With the offset (Table 3.5) or without (Table 3.4).
    pub offset: bool,
    /// Mean compute time per registration (s).
    pub mean_time_s: f64,
    /// Mean iterations k_it.
    pub mean_iterations: f64,
    /// Mean and standard deviation of r_T (m), over the poses that were not rejected.
    pub mean_r_t_m: f64,
    /// Standard deviation of r_T (m).
    pub std_r_t_m: f64,
    /// Mean r_R (deg).
    pub mean_r_r_deg: f64,
    /// Standard deviation of r_R (deg).
    pub std_r_r_deg: f64,
    /// Registrations rejected by (3.21) or degenerate.
    pub rejected: usize,
    /// Registrations in all.
    pub runs: usize,
    /// Mean number of points per profile.
    pub mean_points: f64,
}

/// The whole study.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IcpStudy {
    /// One row per variant and offset setting.
    pub rows: Vec<IcpStudyRow>,
    /// Triangles of the workpiece.
    pub triangles: usize,
}

/// The sensor poses of the study: looking down at the workpiece top from about 240 mm,
/// spread over the region the path crosses, turned and tilted so every profile crosses the
/// freeform surface differently. Returns `iso_s_o` (O in S) per pose.
pub fn sensor_poses(count: usize) -> Vec<Isometry3<f64>> {
    (0..count)
        .map(|k| {
            let u = k as f64 / count.max(2) as f64;
            let pos = Vector3::new(-0.07 + 0.14 * u, 0.03 * (7.0 * u).sin(), 0.112 + 0.232);
            let look =
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2);
            let tilt = UnitQuaternion::from_euler_angles(
                0.12 * (5.0 * u).cos(),
                0.15 * (9.0 * u).sin(),
                std::f64::consts::PI * u,
            );
            Isometry3::from_parts(Translation3::from(pos), tilt * look).inverse()
        })
        .collect()
}

/// Runs the study. Deterministic apart from the timings.
pub fn icp_study(config: &IcpStudyConfig) -> crate::Result<IcpStudy> {
    let mesh =
        Mesh::workpiece_with(&config.workpiece).map_err(crate::SimError::part("the ICP study"))?;
    let triangles = mesh.triangles().len();
    let target = Target::new(mesh).map_err(crate::SimError::part("the ICP study"))?;
    // The exact variants are timed: their BVH must not be built inside the first run.
    target.prepare_exact();
    let scanner = LineScanner::new(ScannerParams {
        noise_sigma: 0.0,
        ..config.scanner
    })
    .map_err(crate::SimError::part("the ICP study"))?;
    // Profiles in S, noise-free.
    let poses = sensor_poses(config.poses);
    let mut scans = Vec::new();
    for iso_s_o in &poses {
        let profile = scanner
            .scan_exact(target.mesh(), iso_s_o)
            .map_err(crate::SimError::part("the ICP study"))?;
        scans.push((
            iso_s_o,
            profile.valid_points().collect::<Vec<Point3<f64>>>(),
        ));
    }
    let h_v = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, config.offset_translation),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), config.offset_rotation),
    ); // (3.29)
    let mut rows = Vec::new();
    let mut ws = Workspace::new();
    for offset in [false, true] {
        for &variant in &config.variants {
            let params = IcpParams {
                variant,
                ..config.icp
            };
            let h = if offset { h_v } else { Isometry3::identity() };
            let timing_repeats = config.timing_repeats;
            rows.push(study_row(
                &target,
                &scans,
                (offset, &h),
                &params,
                timing_repeats,
                &mut ws,
            )?);
        }
    }
    Ok(IcpStudy { rows, triangles })
}

/// One row of the study: every profile of `scans` (each with its pose in S) moved by the
/// offset `h` (3.29; `offset` whether it is Table 3.5's) and registered with `params` from the identity, timed over
/// `timing_repeats` runs.
fn study_row(
    target: &Target,
    scans: &[(&Isometry3<f64>, Vec<Point3<f64>>)],
    (offset, h): (bool, &Isometry3<f64>),
    params: &IcpParams,
    timing_repeats: usize,
    ws: &mut Workspace,
) -> crate::Result<IcpStudyRow> {
    let variant = params.variant;
    let (mut rt, mut rr, mut times, mut its, mut points) = (Vec::new(), Vec::new(), 0.0, 0.0, 0.0);
    let mut rejected = 0;
    for (iso_s_o, p_s) in scans {
        let iso_o_s = iso_s_o.inverse();
        let o_p_v: Vec<Point3<f64>> = p_s.iter().map(|p| iso_o_s * (*h * p)).collect(); // (3.30), (3.31)
        let start = Instant::now();
        let mut reg = register(target, &o_p_v, &Isometry3::identity(), params, ws)
            .map_err(crate::SimError::part("the ICP study"))?;
        for _ in 1..timing_repeats {
            reg = register(target, &o_p_v, &Isometry3::identity(), params, ws)
                .map_err(crate::SimError::part("the ICP study"))?;
        }
        times += start.elapsed().as_secs_f64() / timing_repeats.max(1) as f64;
        its += reg.iterations as f64;
        points += p_s.len() as f64;
        if !matches!(reg.status, Status::Converged | Status::MaxIterations) {
            rejected += 1;
            continue;
        }
        // (3.34): H_E maps O P_S onto O P̂_S.
        let h_e = reg.transform * iso_o_s * h * **iso_s_o;
        let o_p_s: Vec<Point3<f64>> = p_s.iter().map(|p| iso_o_s * p).collect();
        let m =
            Point3::from(o_p_s.iter().map(|p| p.coords).sum::<Vector3<f64>>() / o_p_s.len() as f64);
        rt.push(scanservo_icp::translation_metric(&h_e, &m)); // (3.33), (3.17)
        rr.push(scanservo_icp::rotation_metric(&h_e).to_degrees()); // (3.18)
    }
    let n = scans.len() as f64;
    let (mt, st) = mean_std(&rt);
    let (mr, sr) = mean_std(&rr);
    Ok(IcpStudyRow {
        variant: variant.short_name().into(),
        offset,
        mean_time_s: times / n,
        mean_iterations: its / n,
        mean_r_t_m: mt,
        std_r_t_m: st,
        mean_r_r_deg: mr,
        std_r_r_deg: sr,
        rejected,
        runs: scans.len(),
        mean_points: points / n,
    })
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

impl IcpStudy {
    /// The table in the layout of Tables 3.4 and 3.5.
    pub fn table(&self) -> String {
        let mut s = String::new();
        for offset in [false, true] {
            s += if offset {
                "Table 3.5: with offset Tz(-5 mm) Ry(2 deg)\n"
            } else {
                "Table 3.4: without offset\n"
            };
            s += &format!(
                "{:<7} {:>11} {:>6} {:>12} {:>12} {:>12} {:>12} {:>9} {:>7}\n",
                "name",
                "time",
                "iter",
                "mean r_T",
                "std r_T",
                "mean r_R",
                "std r_R",
                "rejected",
                "points"
            );
            s += &format!(
                "{:<7} {:>11} {:>6} {:>12} {:>12} {:>12} {:>12} {:>9} {:>7}\n",
                "", "ms", "1", "m", "m", "deg", "deg", "", ""
            );
            for r in self.rows.iter().filter(|r| r.offset == offset) {
                s += &format!(
                    "{:<7} {:>11.4} {:>6.2} {:>12.2e} {:>12.2e} {:>12.2e} {:>12.2e} {:>5}/{:<3} {:>7.0}\n",
                    r.variant,
                    r.mean_time_s * 1e3,
                    r.mean_iterations,
                    r.mean_r_t_m,
                    r.std_r_t_m,
                    r.mean_r_r_deg,
                    r.std_r_r_deg,
                    r.rejected,
                    r.runs,
                    r.mean_points
                );
            }
            s += "\n";
        }
        s
    }
}

/// One row of the beam-count study (§5.6, Table 5.2).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BeamStudyRow {
    /// Beams of the scanner.
    pub beams: usize,
    /// Mean valid points per profile.
    pub mean_points: f64,
    /// Mean ICP compute time (ms).
    pub mean_latency_ms: f64,
    /// Mean ICP iterations.
    pub mean_iterations: f64,
    /// ICP runs rejected, degenerate or with too few points.
    pub rejections: usize,
    /// ICP runs.
    pub runs: usize,
    /// Max pose-estimation error (mm).
    pub max_pose_estimation_error_mm: f64,
    /// Max pose-estimation error (deg).
    pub max_pose_estimation_error_deg: f64,
    /// Max total error (mm).
    pub max_total_error_mm: f64,
}

/// §5.6: the closed loop of `base` with 640, 320, 160 and 80 beams (or `beams`), the runs
/// in parallel with rayon; each run is deterministic, so the rows do not depend on the
/// thread count (the latencies aside).
pub fn beam_study(base: &crate::Scenario, beams: &[usize]) -> crate::Result<Vec<BeamStudyRow>> {
    use rayon::prelude::*;
    beams
        .par_iter()
        .map(|&n| {
            let mut s = base.clone();
            s.scanner.beams = n;
            let scene = crate::Scene::new(&s)?;
            let r = crate::simulate(&scene, |_| true);
            if let Some(e) = r.error {
                return Err(crate::SimError::Failed {
                    time: r.summary.sim_time_s,
                    reason: format!("{n} beams: {e}"),
                });
            }
            let icp = &r.recording.icp;
            let runs = icp.len().max(1) as f64;
            Ok(BeamStudyRow {
                beams: n,
                mean_points: r.summary.icp_mean_points,
                mean_latency_ms: icp.iter().map(|i| i.latency_us).sum::<f64>() / runs * 1e-3,
                mean_iterations: r.summary.icp_mean_iterations,
                rejections: r.summary.icp_rejected,
                runs: icp.len(),
                max_pose_estimation_error_mm: r.summary.max_pose_estimation_error_mm,
                max_pose_estimation_error_deg: r.summary.max_pose_estimation_error_deg,
                max_total_error_mm: r.summary.max_total_error_mm,
            })
        })
        .collect()
}
