//! The scene a run is built from: the models (nominal and real), the workpiece and its ICP
//! target, the course on its surface, the poses of base, tool and sensor, the initial
//! configuration.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use nalgebra::{Isometry3, Point3, Vector3};
use scanservo_control::{Path, Setup};
use scanservo_estimation::calibrating::identified_compliances;
use scanservo_estimation::{CalibratingEstimator, Calibration, Cell, FilteringEstimator};
use scanservo_icp::Target;
use scanservo_kinematics::{Data, IkParams, Inertia, Model, inverse_kinematics};
use scanservo_scanner::Mesh;

use crate::error::{Result, SimError};
use crate::scenario::{Scenario, WorkpieceConfig};

/// Everything built once for a run.
pub struct Scene {
    /// The scenario.
    pub scenario: Scenario,
    /// Controller model (nominal).
    pub nominal: Model,
    /// Plant model (real: model error applied when enabled).
    pub real: Model,
    /// The workpiece mesh in O, scanned by the scanner and shared with the ICP target.
    pub mesh: Arc<Mesh>,
    /// ICP target of the workpiece (shared by the scenes of a [`Workpieces`] cache).
    pub target: Arc<Target>,
    /// The path on the workpiece.
    pub path: Path,
    /// Poses of base, tool and sensor in W.
    pub setup: Setup,
    /// Pose of S in W.
    pub iso_w_s: Isometry3<f64>,
    /// The initial joint configuration (IK onto the path start).
    pub q0: Vec<f64>,
    /// The calibration the calibrating estimator starts from (`[estimator] start_from`).
    pub calibration: Option<Calibration>,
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

/// The workpieces built so far, by their `[workpiece]` settings: the scenes of a sweep that
/// share a workpiece share its mesh, BVH and ICP target instead of building them per run.
#[derive(Default)]
pub struct Workpieces {
    built: Mutex<HashMap<String, Built>>,
}

/// A workpiece's mesh in O (offset applied) and its ICP target.
type Built = (Arc<Mesh>, Arc<Target>);

impl Workpieces {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// The workpiece of `config`, built on its first request. Concurrent first requests for
    /// the same one may both build it; one of them is kept.
    pub fn get(&self, config: &WorkpieceConfig) -> Result<Built> {
        // Serialising the settings cannot fail (plain numbers and strings).
        let key = serde_json::to_string(config).unwrap_or_default();
        if let Some(b) = self.lock().get(&key) {
            return Ok(b.clone());
        }
        let built = build_workpiece(config)?;
        Ok(self.lock().entry(key).or_insert(built).clone())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Built>> {
        // A panic elsewhere while holding the lock leaves the map intact.
        self.built.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Loads or generates the mesh, moves it into O and builds its ICP target.
fn build_workpiece(config: &WorkpieceConfig) -> Result<Built> {
    let setup_err = |e: &dyn std::fmt::Display| SimError::Setup(e.to_string());
    let mesh = if config.file.is_empty() {
        Mesh::workpiece_with(&config.generator).map_err(|e| setup_err(&e))?
    } else {
        Mesh::load(&config.file, config.scale).map_err(|e| setup_err(&e))?
    };
    let [x, y, z] = config.offset;
    let mesh = Arc::new(mesh.transformed(&Isometry3::translation(x, y, z)));
    // One mesh for scanner and ICP: its BVH (the scanner's, and the exact ICP variants')
    // and the ICP's kd-tree over its topology are independent, built side by side, not
    // inside the first scan or registration of the loop.
    let (target, _) = rayon::join(|| Target::new(mesh.clone()), || mesh.bvh());
    Ok((mesh, Arc::new(target.map_err(|e| setup_err(&e))?)))
}

impl Scene {
    /// Builds models, workpiece, path and the initial configuration.
    pub fn new(scenario: &Scenario) -> Result<Self> {
        Self::with_workpieces(scenario, &Workpieces::new())
    }

    /// As [`Scene::new`], the workpiece taken from (or added to) `workpieces`.
    pub fn with_workpieces(scenario: &Scenario, workpieces: &Workpieces) -> Result<Self> {
        scenario.validate()?;
        let setup_err = |e: &dyn std::fmt::Display| SimError::Setup(e.to_string());
        let r = &scenario.robot;
        let mut nominal = if r.urdf.is_empty() {
            Model::iiwa14()
        } else {
            Model::from_urdf_file(&r.urdf, &r.base_link, &r.tip_link).map_err(|e| setup_err(&e))?
        };
        let nq = nominal.nq();
        if !SUPPORTED_JOINTS.contains(&nq) {
            return Err(SimError::Setup(format!(
                "the task-space controller runs arms of {SUPPORTED_JOINTS:?} joints; the chain \
                 `{}` -> `{}` has {nq}",
                r.base_link, r.tip_link
            )));
        }
        for (key, values) in [
            ("robot.model_error_d_y", &r.model_error_d_y),
            ("robot.model_error_q_deg", &r.model_error_q_deg),
        ] {
            if values.len() != nq {
                return Err(SimError::Config(format!(
                    "`{key}` has {} values, the arm has {nq} joints",
                    values.len()
                )));
            }
        }
        let calibration = match scenario.estimator.start_from.as_str() {
            "" => None,
            path => {
                let c = Calibration::load(path)?;
                let p = &scenario.estimator.calibration;
                c.check(nq + 1, identified_compliances(p, &nominal, nominal.tip()))?;
                Some(c)
            }
        };
        let iso_w_b = scenario.poses.base.isometry("poses.base")?;
        let iso_w_t = scenario.poses.tool.isometry("poses.tool")?;
        let iso_w_s = scenario.poses.sensor.isometry("poses.sensor")?;
        nominal.set_gravity(
            iso_w_b.rotation.inverse()
                * Vector3::new(0.0, 0.0, -scanservo_kinematics::STANDARD_GRAVITY),
        );
        let (mesh, target) = workpieces.get(&scenario.workpiece)?;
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
        // Elastic joints checked for this arm; the controller knows its drives' rotor
        // inertias (the real arm carries them on its motor sides, crate::elastic).
        let e = &scenario.faults.elastic;
        if e.enabled {
            let [_, _, motor_inertia] = e.per_joint(nq)?;
            if e.known_motor_inertia {
                nominal = nominal
                    .with_armature(&motor_inertia)
                    .map_err(|e| setup_err(&e))?;
            }
        }
        // The course: closest points on the mesh, normals interpolated from the vertices.
        let vn = vertex_normals(&mesh);
        let project = |p: &Point3<f64>| {
            let (q, t) = mesh.closest_point(p);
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
            flange: nominal.tip(),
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
                .joints()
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
            let g: Vec<f64> = (0..nq)
                .map(|j| ((k * 7 + j * 3) % 11) as f64 / 10.0 * 2.4 - 1.2)
                .collect();
            let Ok(q) = inverse_kinematics(
                &nominal,
                &mut data,
                nominal.tip(),
                &start,
                &g,
                Some(&vec![0.0; nq]),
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
                    nominal.tip(),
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
            path,
            setup,
            iso_w_s,
            q0,
            calibration,
        })
    }
}

/// The joint counts the loop runs (the controller's matrices are sized at compile time).
pub(crate) const SUPPORTED_JOINTS: [usize; 2] = [6, 7];

impl Scene {
    /// What the scene's cell gives an estimator: the nominal model, the workpiece on the
    /// flange, its ICP target, the scanner's beams.
    pub fn cell(&self) -> Cell<'_> {
        Cell {
            nominal: &self.nominal,
            flange: self.setup.flange,
            iso_e_o: self.setup.iso_e_o,
            target: &self.target,
            profile_points: self.scenario.scanner.beams,
        }
    }

    /// The thesis's estimator with the scenario's `icp` and `filter` settings.
    pub fn filtering_estimator(&self) -> FilteringEstimator<'_> {
        let s = &self.scenario;
        FilteringEstimator::new(&self.target, s.icp, s.filter, s.scanner.beams)
    }

    /// The calibrating estimator with the scenario's `icp` and `estimator` settings, from
    /// the calibration of `[estimator] start_from` if it names one.
    pub fn calibrating_estimator(&self) -> Result<CalibratingEstimator<'_>> {
        let s = &self.scenario;
        let start = self.calibration.as_ref();
        Ok(CalibratingEstimator::new(
            &self.cell(),
            s.icp,
            s.estimator.calibration,
            start,
        )?)
    }
}
