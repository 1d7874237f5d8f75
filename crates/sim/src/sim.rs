//! The closed loop of Fig. 5.1: plant (real model), sensors, estimation, fusion, trajectory,
//! controller, metrics, every 125 µs; scanner and ICP every 50 ms.

use std::time::Instant;

use nalgebra::{DVector, Isometry3, Point3, Vector3};
use rand::SeedableRng;
use scanservo_control::{
    Controller, Desired, FilteredPose, JointState, Path, PoseFilter, Setup, Trajectory,
};
use scanservo_icp::{Status, Target, Workspace, register};
use scanservo_kinematics::{
    Data, IkParams, Inertia, Model, forward_kinematics, frame_pose, inverse_kinematics, rk4_step,
    rk4_step_after_fk,
};
use scanservo_scanner::{LineScanner, Mesh, Profile, ScanTarget};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::mcap_out::{McapRecorder, Transform};
use crate::scenario::Scenario;

/// Frame names of the links in `/tf`.
const LINK_NAMES: [&str; 7] = ["L1", "L2", "L3", "L4", "L5", "L6", "L7"];

/// Everything built once for a run.
pub struct Scene {
    /// The scenario.
    pub scenario: Scenario,
    /// Controller model (nominal).
    pub nominal: Model,
    /// Plant model (real: model error applied when enabled).
    pub real: Model,
    /// The workpiece mesh in O.
    pub mesh: Mesh,
    /// ICP target of the workpiece.
    pub target: Target,
    /// Scan target of the workpiece.
    pub scan_target: ScanTarget,
    /// The path on the workpiece.
    pub path: Path,
    /// Poses of base, tool and sensor in W.
    pub setup: Setup,
    /// Pose of S in W.
    pub iso_w_s: Isometry3<f64>,
    /// The initial joint configuration (IK onto the path start).
    pub q0: Vec<f64>,
}

/// Smooth normals at mesh vertices (area-weighted face normals), for the path's frames.
fn vertex_normals(mesh: &Mesh) -> Vec<Vector3<f64>> {
    let mut n = vec![Vector3::zeros(); mesh.vertices().len()];
    for (t, tri) in mesh.triangles().iter().enumerate() {
        for &v in tri {
            n[v as usize] += mesh.normals()[t] * mesh.areas()[t];
        }
    }
    n.into_iter().map(|v| v.normalize()).collect()
}

impl Scene {
    /// Builds models, workpiece, path and the initial configuration.
    pub fn new(scenario: &Scenario) -> Result<Self> {
        scenario.validate()?;
        let setup_err = |e: &dyn std::fmt::Display| SimError::Setup(e.to_string());
        let r = &scenario.robot;
        let mut nominal = if r.urdf.is_empty() {
            Model::iiwa14()
        } else {
            Model::from_urdf_file(&r.urdf, &r.base_link, &r.tip_link).map_err(|e| setup_err(&e))?
        };
        if nominal.nq() != 7 {
            return Err(SimError::Setup(format!(
                "the controller is for 7 joints, the URDF chain has {}",
                nominal.nq()
            )));
        }
        let iso_w_b = scenario.poses.base.isometry("poses.base")?;
        let iso_w_t = scenario.poses.tool.isometry("poses.tool")?;
        let iso_w_s = scenario.poses.sensor.isometry("poses.sensor")?;
        nominal.set_gravity(
            iso_w_b.rotation.inverse()
                * Vector3::new(0.0, 0.0, -scanservo_kinematics::STANDARD_GRAVITY),
        );
        let mesh = if scenario.workpiece.file.is_empty() {
            Mesh::workpiece_with(&scenario.workpiece.generator).map_err(|e| setup_err(&e))?
        } else {
            Mesh::load(&scenario.workpiece.file, scenario.workpiece.scale)
                .map_err(|e| setup_err(&e))?
        };
        let mesh = mesh.transformed(&Isometry3::translation(
            scenario.workpiece.offset[0],
            scenario.workpiece.offset[1],
            scenario.workpiece.offset[2],
        ));
        // The workpiece is the payload (O = E).
        let props = mesh
            .mass_properties(r.workpiece_mass)
            .map_err(|e| setup_err(&e))?;
        let payload = Inertia::new(props.mass, props.com.coords, props.inertia_com);
        nominal = nominal.with_payload(payload).map_err(|e| setup_err(&e))?;
        let real = if scenario.run.model_error {
            let dq: Vec<f64> = r.model_error_q_deg.iter().map(|d| d.to_radians()).collect();
            nominal
                .with_kinematic_errors(&r.model_error_d_y, &dq)
                .map_err(|e| setup_err(&e))?
        } else {
            nominal.clone()
        };
        let verts: Vec<[f64; 3]> = mesh.vertices().iter().map(|p| [p.x, p.y, p.z]).collect();
        // The ICP target and the scanner's BVH are independent: built side by side.
        let (target, scan_target) = rayon::join(
            || {
                let target = Target::new(&verts, mesh.triangles())?;
                if scenario.icp.variant.uses_bvh() {
                    // Not inside the first registration of the loop, whose latency is measured.
                    target.prepare_exact();
                }
                Ok::<_, scanservo_icp::IcpError>(target)
            },
            || ScanTarget::new(mesh.clone()),
        );
        let (target, scan_target) = (
            target.map_err(|e| setup_err(&e))?,
            scan_target.map_err(|e| setup_err(&e))?,
        );
        // The course: closest points on the mesh, normals interpolated from the vertices.
        let vn = vertex_normals(&mesh);
        let project = |p: &Point3<f64>| {
            // The scanner's BVH: the ICP target builds its own only for the exact variants.
            let (q, t) = scan_target.closest_point(p);
            let q = q.coords;
            let [a, b, c] = mesh.triangle(t);
            let tri = mesh.triangles()[t];
            // Barycentric weights of q in its triangle.
            let (v0, v1, v2) = (b - a, c - a, q - a.coords);
            let (d00, d01, d11, d20, d21) = (
                v0.dot(&v0),
                v0.dot(&v1),
                v1.dot(&v1),
                v2.dot(&v0),
                v2.dot(&v1),
            );
            let den = d00 * d11 - d01 * d01;
            let (wb, wc) = ((d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den);
            let n = vn[tri[0] as usize] * (1.0 - wb - wc)
                + vn[tri[1] as usize] * wb
                + vn[tri[2] as usize] * wc;
            Some((Point3::from(q), n.normalize()))
        };
        let pc = &scenario.path;
        let path = Path::on_surface(
            &Point3::from(Vector3::from(pc.start)),
            &Vector3::from(pc.direction),
            scenario.trajectory.length,
            pc.spacing,
            project,
        )
        .map_err(|e| setup_err(&e))?;
        let setup = Setup {
            iso_w_b,
            iso_w_t,
            iso_e_o: Isometry3::identity(),
            flange: nominal.tip,
        };
        // Initial configuration: the tool on the path start, null space pulled toward q = 0.
        // The arm's redundancy leaves several branches. Of those that can follow the whole
        // path (each distinct solution is followed by warm-started IK with the null space
        // holding it, as the controller's does) within 95 % of every joint's range, the one
        // farthest from the joint limits at the start is kept.
        let iso_b_e_at = |p: f64| {
            let f = path.frame(p);
            let iso_o_k = Isometry3::from_parts(
                nalgebra::Translation3::from(f.position),
                nalgebra::UnitQuaternion::from_rotation_matrix(
                    &nalgebra::Rotation3::from_matrix_unchecked(f.rotation),
                ),
            );
            iso_w_b.inverse() * iso_w_t * iso_o_k.inverse()
        };
        let margin = |q: &[f64]| {
            nominal
                .joints
                .iter()
                .zip(q)
                .map(|(j, q)| 1.0 - (q / j.upper).abs())
                .fold(f64::INFINITY, f64::min)
        };
        let mut data = Data::new(&nominal);
        let params = IkParams {
            max_iterations: 500,
            ..IkParams::default()
        };
        let start = iso_b_e_at(0.0);
        let mut candidates: Vec<Vec<f64>> = Vec::new();
        for k in 0..48 {
            let g: Vec<f64> = (0..7)
                .map(|j| ((k * 7 + j * 3) % 11) as f64 / 10.0 * 2.4 - 1.2)
                .collect();
            let Ok(q) = inverse_kinematics(
                &nominal,
                &mut data,
                nominal.tip,
                &start,
                &g,
                Some(&[0.0; 7]),
                &params,
            ) else {
                continue;
            };
            let q = q.as_slice().to_vec();
            if candidates.iter().all(|c| {
                c.iter()
                    .zip(&q)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
                    > 1e-3
            }) {
                candidates.push(q);
            }
        }
        if candidates.is_empty() {
            return Err(SimError::Setup(
                "inverse kinematics found no configuration that puts the tool on the path start"
                    .into(),
            ));
        }
        // Flange targets every 5 mm or so along the path, shared by all candidates.
        let length = path.length();
        let samples = ((length / 0.005).ceil() as usize).max(1);
        let targets: Vec<Isometry3<f64>> = (1..=samples)
            .map(|i| iso_b_e_at(length * i as f64 / samples as f64))
            .collect();
        // Largest start margin first (a stable sort keeps the search order among ties): the
        // first branch that follows the path is the one kept, and the rest need no check.
        candidates.sort_by(|a, b| margin(b).total_cmp(&margin(a)));
        let follows = |q_start: &[f64], data: &mut Data| {
            let mut q = q_start.to_vec();
            targets.iter().all(|iso_b_e| {
                match inverse_kinematics(
                    &nominal,
                    data,
                    nominal.tip,
                    iso_b_e,
                    &q,
                    Some(q_start),
                    &params,
                ) {
                    Ok(next) if margin(next.as_slice()) > 0.05 => {
                        q.copy_from_slice(next.as_slice());
                        true
                    }
                    _ => false,
                }
            })
        };
        let q0 = candidates
            .into_iter()
            .find(|q_start| follows(q_start, &mut data))
            .ok_or_else(|| SimError::Setup("no inverse-kinematics branch from the path start follows the whole path within 95 % of the joint ranges".into()))?;
        Ok(Self {
            scenario: scenario.clone(),
            nominal,
            real,
            mesh,
            target,
            scan_target,
            path,
            setup,
            iso_w_s,
            q0,
        })
    }
}

/// Translation (mm) and rotation (deg) between two frames.
fn frame_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm() * 1e3,
        a.rotation.angle_to(&b.rotation).to_degrees(),
    )
}

/// One ICP run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IcpRecord {
    /// Simulated time (s).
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

/// The series recorded every `record_every` steps (the in-memory recorder).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Recording {
    /// Time (s).
    pub time_s: Vec<f64>,
    /// Model error K̃ vs K (mm, deg).
    pub model_error_mm: Vec<f64>,
    /// Model error rotation (deg).
    pub model_error_deg: Vec<f64>,
    /// Pose-estimation error K̃ vs K̂, filtered (mm).
    pub pose_estimation_error_mm: Vec<f64>,
    /// Pose-estimation error rotation (deg).
    pub pose_estimation_error_deg: Vec<f64>,
    /// Control error K̂ vs T (mm) (K vs T without estimation).
    pub control_error_mm: Vec<f64>,
    /// Control error rotation (deg).
    pub control_error_deg: Vec<f64>,
    /// Total error K̃ vs T (mm).
    pub total_error_mm: Vec<f64>,
    /// Total error rotation (deg).
    pub total_error_deg: Vec<f64>,
    /// Path speed on the real object (mm/s) and the desired one.
    pub path_speed_mm_s: Vec<f64>,
    /// Desired path speed (mm/s).
    pub desired_speed_mm_s: Vec<f64>,
    /// Joint torques (N m), 7 per sample.
    pub torques: Vec<[f64; 7]>,
    /// Joint positions (rad), 7 per sample.
    pub q: Vec<[f64; 7]>,
    /// Per ICP run.
    pub icp: Vec<IcpRecord>,
}

impl Recording {
    /// Room for `samples` recorded steps and `scans` ICP runs (no growth during a run).
    pub fn reserve(&mut self, samples: usize, scans: usize) {
        for series in [
            &mut self.time_s,
            &mut self.model_error_mm,
            &mut self.model_error_deg,
            &mut self.pose_estimation_error_mm,
            &mut self.pose_estimation_error_deg,
            &mut self.control_error_mm,
            &mut self.control_error_deg,
            &mut self.total_error_mm,
            &mut self.total_error_deg,
            &mut self.path_speed_mm_s,
            &mut self.desired_speed_mm_s,
        ] {
            series.reserve(samples);
        }
        self.torques.reserve(samples);
        self.q.reserve(samples);
        self.icp.reserve(scans);
    }
}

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
}

#[derive(Debug, Default)]
struct Stat {
    max_mm: f64,
    max_deg: f64,
    sum_sq: f64,
    n: usize,
}

impl Stat {
    fn add(&mut self, (mm, deg): (f64, f64)) {
        self.max_mm = self.max_mm.max(mm);
        self.max_deg = self.max_deg.max(deg);
        self.sum_sq += mm * mm;
        self.n += 1;
    }
    fn rms(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }
    /// (max mm, max deg, RMS mm).
    fn summary(&self) -> (f64, f64, f64) {
        (self.max_mm, self.max_deg, self.rms())
    }
}

/// The statistics of the four errors of §5.1.3 over t >= T_init.
#[derive(Debug, Default)]
struct ErrorStats {
    model: Stat,
    estimation: Stat,
    control: Stat,
    total: Stat,
}

/// The result of a run: summary and recording (kept when the run fails: see `error`).
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The summary numbers.
    pub summary: Summary,
    /// The recorded series.
    pub recording: Recording,
    /// Why the run stopped early, if it did.
    pub error: Option<String>,
}

/// Runs the scenario. `progress` is called now and then with the simulated fraction done and
/// may return false to interrupt the run.
pub fn simulate(scene: &Scene, progress: impl FnMut(f64) -> bool) -> RunResult {
    simulate_with(scene, None, progress)
}

/// As [`simulate`], also writing an MCAP file through `mcap` (finished even if the run
/// fails, so it stays readable).
pub fn simulate_with(
    scene: &Scene,
    mut mcap: Option<&mut McapRecorder>,
    mut progress: impl FnMut(f64) -> bool,
) -> RunResult {
    let s = &scene.scenario;
    let start_wall = Instant::now();
    let mut rec = Recording::default();
    let mut summary = Summary {
        preset: s.preset.clone(),
        seed: s.seed,
        ..Summary::default()
    };
    let mut error = run_loop(
        scene,
        &mut rec,
        &mut summary,
        mcap.as_deref_mut(),
        &mut progress,
    )
    .err()
    .map(|e| e.to_string());
    if let Some(m) = mcap
        && let Err(e) = m.finish()
    {
        error.get_or_insert_with(|| e.to_string());
    }
    summary.wall_time_s = start_wall.elapsed().as_secs_f64();
    summary.realtime_factor = summary.sim_time_s / summary.wall_time_s.max(1e-9);
    RunResult {
        summary,
        recording: rec,
        error,
    }
}

fn run_loop(
    scene: &Scene,
    rec: &mut Recording,
    summary: &mut Summary,
    mut mcap: Option<&mut McapRecorder>,
    progress: &mut impl FnMut(f64) -> bool,
) -> Result<()> {
    let s = &scene.scenario;
    let dt = s.run.controller_dt;
    let steps = (s.duration() / dt).round() as usize;
    let scan_every = ((s.run.scan_period / dt).round() as usize).max(1);
    let (nominal, real) = (&scene.nominal, &scene.real);
    let (mut dn, mut dr) = (Data::new(nominal), Data::new(real));
    let mut ctrl =
        Controller::<7>::new(s.controller).map_err(|e| SimError::Setup(e.to_string()))?;
    if s.run.null_space_to_initial {
        ctrl.set_null_space_target(&scene.q0)
            .map_err(|e| SimError::Setup(e.to_string()))?;
    }
    let mut traj =
        Trajectory::new(s.trajectory, &scene.path).map_err(|e| SimError::Setup(e.to_string()))?;
    let mut filter = PoseFilter::new(&s.filter, &Isometry3::identity());
    let scanner = LineScanner::new(s.scanner).map_err(|e| SimError::Setup(e.to_string()))?;
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(s.seed);
    let mut ws = Workspace::with_capacity(s.scanner.beams);
    let mut profile = Profile::default();
    let mut points: Vec<Point3<f64>> = Vec::with_capacity(s.scanner.beams);
    let mut h_icp = Isometry3::identity();
    let mut pending: Option<(f64, Isometry3<f64>)> = None;
    let mut filter_started = false;
    // (3.23d): the filter starts at rest at its first input; later inputs are steps.
    let apply = |filter: &mut PoseFilter, started: &mut bool, pose: &Isometry3<f64>| {
        if *started {
            filter.set_input(pose);
        } else {
            *filter = PoseFilter::new(&s.filter, pose);
            *started = true;
        }
    };
    let mut q = DVector::from_column_slice(&scene.q0);
    let mut v = DVector::zeros(7);
    let limits: Vec<f64> = nominal.joints.iter().map(|j| j.effort_limit).collect();
    let mut stats = ErrorStats::default();
    let mut latencies = Vec::with_capacity(steps / scan_every + 1);
    rec.reserve(steps / s.run.record_every + 1, steps / scan_every + 1);
    let mut ap = 0.0f64;
    let mut tau = [0.0; 7];
    let flange = nominal.tip;
    let iso_w_b = scene.setup.iso_w_b;
    let mut last_contact: Option<Vector3<f64>> = None;
    if let Some(m) = mcap.as_deref_mut() {
        let mut stl = Vec::new();
        scene
            .mesh
            .write_stl(&mut stl, 1.0)
            .map_err(|e| SimError::Io {
                path: "workpiece".into(),
                message: e.to_string(),
            })?;
        m.workpiece(0.0, "O_real", &stl)?;
    }
    let mut scan_points_s: Vec<Point3<f64>> = Vec::with_capacity(s.scanner.beams);
    // Recording buffers, reused.
    let mut tf: Vec<Transform> = Vec::with_capacity(8 + LINK_NAMES.len());
    let mut origins: Vec<Point3<f64>> = Vec::with_capacity(LINK_NAMES.len() + 2);
    for k in 0..steps {
        let t = k as f64 * dt;
        // Sensors: real and nominal flange poses from the joint readings.
        forward_kinematics(real, &mut dr, q.as_slice()).map_err(|e| fail(t, e))?;
        let iso_w_o_real = iso_w_b * frame_pose(real, &dr, flange).map_err(|e| fail(t, e))?;
        // The nominal FK also serves the controller below (`step_after_fk`); nothing in
        // between touches `dn`.
        forward_kinematics(nominal, &mut dn, q.as_slice()).map_err(|e| fail(t, e))?;
        let iso_w_o_nom = iso_w_b * frame_pose(nominal, &dn, flange).map_err(|e| fail(t, e))?;
        // Scanner and ICP every 50 ms (3.22, 3.27-3.28).
        if s.run.estimation && k % scan_every == 0 {
            let iso_s_o = scene.iso_w_s.inverse() * iso_w_o_real;
            let scene_targets = [(&scene.scan_target, iso_s_o)];
            let noise = if s.run.noise { Some(&mut rng) } else { None };
            scanner
                .scan_into(&scene_targets, noise, &mut profile)
                .map_err(|e| fail(t, e))?;
            let iso_o_s_nom = iso_w_o_nom.inverse() * scene.iso_w_s;
            points.clear();
            points.extend(profile.valid_points().map(|p| iso_o_s_nom * p));
            let started = Instant::now();
            let reg = register(&scene.target, &points, &h_icp, &s.icp, &mut ws)
                .map_err(|e| fail(t, e))?;
            let latency = started.elapsed().as_secs_f64() * 1e6;
            latencies.push(latency);
            let record = IcpRecord {
                time_s: t,
                points: points.len(),
                iterations: reg.iterations,
                status: reg.status,
                latency_us: latency,
            };
            if let Some(m) = mcap.as_deref_mut() {
                scan_points_s.clear();
                scan_points_s.extend(profile.valid_points());
                m.scan(t, &scan_points_s)?;
                m.json(
                    "/icp",
                    t,
                    &serde_json::to_value(&record).unwrap_or_default(),
                )?;
            }
            rec.icp.push(record);
            if reg.status.has_estimate() {
                h_icp = reg.transform;
                // A result still waiting (latency longer than the scan period) goes in first.
                if let Some((_, older)) = pending.take() {
                    apply(&mut filter, &mut filter_started, &older);
                }
                let delay = s.run.icp_latency
                    + if s.run.icp_latency_measured {
                        latency * 1e-6
                    } else {
                        0.0
                    };
                pending = Some((t + delay, reg.transform));
            } else if matches!(
                reg.status,
                Status::Rejected(_) | Status::Degenerate | Status::TooFewPoints
            ) {
                summary.icp_rejected += 1;
            }
        }
        if let Some((when, pose)) = pending
            && t >= when
        {
            apply(&mut filter, &mut filter_started, &pose);
            pending = None;
        }
        filter.step();
        let estimate: FilteredPose = filter.output();
        // Trajectory and controller (nominal model, readings q).
        traj.step();
        let desired: Desired = traj.desired(&scene.path);
        let out = ctrl
            .step_after_fk(
                nominal,
                &mut dn,
                &scene.setup,
                JointState {
                    q: q.as_slice(),
                    qd: v.as_slice(),
                },
                &desired,
                s.run.estimation.then_some(&estimate),
            )
            .map_err(|e| fail(t, e))?;
        let mut clamped = false;
        for i in 0..7 {
            tau[i] = out[i].clamp(-limits[i], limits[i]);
            clamped |= tau[i] != out[i];
        }
        summary.torque_clamped_steps += clamped as usize;
        // Metrics (5.1)-(5.2): K on the nominal, real and estimated object; T fixed.
        let iso_o_k = desired.pose;
        let k_nom = iso_w_o_nom * iso_o_k;
        let k_real = iso_w_o_real * iso_o_k;
        let k_est = iso_w_o_nom * estimate.pose.inverse() * iso_o_k;
        let t_w = scene.setup.iso_w_t;
        let e_model = frame_error(&k_real, &k_nom);
        let e_est = frame_error(&k_real, &k_est);
        let e_ctrl = if s.run.estimation {
            frame_error(&k_est, &t_w)
        } else {
            frame_error(&k_nom, &t_w)
        };
        let e_total = frame_error(&k_real, &t_w);
        // The maxima and RMS cover the motion and the final rest (t >= T_init): the rest
        // before it is where the controller pulls the tool from the nominal start onto the
        // estimated path.
        if t >= s.trajectory.t_init {
            stats.model.add(e_model);
            if s.run.estimation {
                stats.estimation.add(e_est);
            }
            stats.control.add(e_ctrl);
            stats.total.add(e_total);
        }
        let moving = desired.p_dot > 0.5 * s.trajectory.speed;
        if moving {
            // Across the path: remove the component along the path tangent.
            let d = k_real.translation.vector - t_w.translation.vector;
            let tangent = k_real.rotation * Vector3::x();
            ap = ap.max((d - tangent * tangent.dot(&d)).norm() * 1e3);
        }
        if k % s.run.record_every == 0 {
            let contact = k_real.translation.vector;
            let speed = last_contact.map_or(0.0, |c| {
                (contact - c).norm() / (dt * s.run.record_every as f64) * 1e3
            });
            last_contact = Some(contact);
            rec.time_s.push(t);
            rec.model_error_mm.push(e_model.0);
            rec.model_error_deg.push(e_model.1);
            rec.pose_estimation_error_mm
                .push(if s.run.estimation { e_est.0 } else { f64::NAN });
            rec.pose_estimation_error_deg
                .push(if s.run.estimation { e_est.1 } else { f64::NAN });
            rec.control_error_mm.push(e_ctrl.0);
            rec.control_error_deg.push(e_ctrl.1);
            rec.total_error_mm.push(e_total.0);
            rec.total_error_deg.push(e_total.1);
            rec.path_speed_mm_s.push(speed);
            rec.desired_speed_mm_s.push(desired.p_dot * 1e3);
            rec.torques.push(tau);
            rec.q.push(std::array::from_fn(|i| q[i]));
            if let Some(m) = mcap.as_deref_mut() {
                let iso_b_e_real = iso_w_b.inverse() * iso_w_o_real;
                tf.clear();
                tf.extend([
                    Transform {
                        parent: "W",
                        child: "B",
                        iso: iso_w_b,
                    },
                    Transform {
                        parent: "B",
                        child: "E",
                        iso: iso_b_e_real,
                    },
                    Transform {
                        parent: "E",
                        child: "O_real",
                        iso: scene.setup.iso_e_o,
                    },
                    Transform {
                        parent: "W",
                        child: "O",
                        iso: iso_w_o_nom,
                    },
                    Transform {
                        parent: "O",
                        child: "O_est",
                        iso: estimate.pose.inverse(),
                    },
                    Transform {
                        parent: "O_real",
                        child: "K",
                        iso: iso_o_k,
                    },
                    Transform {
                        parent: "W",
                        child: "T",
                        iso: t_w,
                    },
                    Transform {
                        parent: "W",
                        child: "S",
                        iso: scene.iso_w_s,
                    },
                ]);
                origins.clear();
                origins.push(Point3::origin());
                for (i, name) in LINK_NAMES.iter().enumerate() {
                    let iso = scanservo_kinematics::to_isometry(&dr.iso_base_body[i]);
                    origins.push(Point3::from(iso.translation.vector));
                    tf.push(Transform {
                        parent: "B",
                        child: name,
                        iso,
                    });
                }
                origins.push(Point3::from(iso_b_e_real.translation.vector));
                m.transforms(t, &tf)?;
                m.robot(t, &origins)?;
                let values = [
                    ("time_s", t),
                    ("model_error_mm", e_model.0),
                    ("model_error_deg", e_model.1),
                    ("pose_estimation_error_mm", e_est.0),
                    ("pose_estimation_error_deg", e_est.1),
                    ("control_error_mm", e_ctrl.0),
                    ("control_error_deg", e_ctrl.1),
                    ("total_error_mm", e_total.0),
                    ("total_error_deg", e_total.1),
                    ("path_speed_mm_s", speed),
                    ("desired_speed_mm_s", desired.p_dot * 1e3),
                ];
                m.metrics(t, &values, &[("torques_nm", &tau)])?;
            }
            if !progress(k as f64 / steps as f64) {
                summary.sim_time_s = t;
                finish(summary, &stats, &rec.icp, &mut latencies, ap, k);
                return Err(SimError::Interrupted(t));
            }
        }
        // Plant: the real model, RK4 with the torque held (sub-steps configurable).
        // The first sub-step reuses the real FK of this step's start (only read since).
        let h = dt / s.run.plant_substeps as f64;
        rk4_step_after_fk(real, &mut dr, q.as_mut_slice(), v.as_mut_slice(), &tau, h)
            .map_err(|e| fail(t, e))?;
        for _ in 1..s.run.plant_substeps {
            rk4_step(real, &mut dr, q.as_mut_slice(), v.as_mut_slice(), &tau, h)
                .map_err(|e| fail(t, e))?;
        }
        if !q.iter().chain(v.iter()).all(|x| x.is_finite()) {
            return Err(fail(t, "the joint state became non-finite"));
        }
        for (i, j) in real.joints.iter().enumerate() {
            if q[i] < j.lower || q[i] > j.upper {
                summary.sim_time_s = t;
                finish(summary, &stats, &rec.icp, &mut latencies, ap, k);
                return Err(fail(
                    t,
                    format!("joint {} left its limits: {:.3} rad", i + 1, q[i]),
                ));
            }
        }
        if e_ctrl.0 > 100.0 {
            summary.sim_time_s = t;
            finish(summary, &stats, &rec.icp, &mut latencies, ap, k);
            return Err(fail(
                t,
                format!("the controller diverged: control error {:.1} mm", e_ctrl.0),
            ));
        }
    }
    summary.sim_time_s = steps as f64 * dt;
    finish(summary, &stats, &rec.icp, &mut latencies, ap, steps);
    Ok(())
}

fn fail(time: f64, e: impl std::fmt::Display) -> SimError {
    SimError::Failed {
        time,
        reason: e.to_string(),
    }
}

fn finish(
    summary: &mut Summary,
    stats: &ErrorStats,
    icp: &[IcpRecord],
    latencies: &mut [f64],
    ap: f64,
    steps: usize,
) {
    summary.controller_steps = steps;
    summary.icp_runs = icp.len();
    if !icp.is_empty() {
        summary.icp_mean_iterations =
            icp.iter().map(|r| r.iterations as f64).sum::<f64>() / icp.len() as f64;
        summary.icp_mean_points =
            icp.iter().map(|r| r.points as f64).sum::<f64>() / icp.len() as f64;
        latencies.sort_by(f64::total_cmp);
        summary.icp_median_latency_us = latencies[latencies.len() / 2];
    }
    (
        summary.max_model_error_mm,
        summary.max_model_error_deg,
        summary.rms_model_error_mm,
    ) = stats.model.summary();
    (
        summary.max_pose_estimation_error_mm,
        summary.max_pose_estimation_error_deg,
        summary.rms_pose_estimation_error_mm,
    ) = stats.estimation.summary();
    (
        summary.max_control_error_mm,
        summary.max_control_error_deg,
        summary.rms_control_error_mm,
    ) = stats.control.summary();
    (
        summary.max_total_error_mm,
        summary.max_total_error_deg,
        summary.rms_total_error_mm,
    ) = stats.total.summary();
    summary.path_accuracy_mm = ap;
}
