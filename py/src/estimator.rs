//! The estimators as objects a notebook drives from its own data: `Estimator` (the common
//! base: profiles and joint readings in, the estimate out) and its two kinds,
//! `CalibratingEstimator` and `FilteringEstimator` (Rust: `scanservo_estimation`).

use std::sync::Arc;

use nalgebra::Isometry3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use scanservo_estimation as est;
use scanservo_icp as icp;
use scanservo_sim as sim;

use crate::conv::*;
use crate::registration::IcpTarget;
use crate::robot::Robot;
use crate::scan::Mesh;

/// The estimator inside, of either kind.
enum Kind {
    Filtering(Box<est::FilteringEstimator>),
    Calibrating(Box<est::CalibratingEstimator>),
}

impl Kind {
    fn estimator(&mut self) -> &mut dyn est::Estimator {
        match self {
            Kind::Filtering(e) => e.as_mut(),
            Kind::Calibrating(e) => e.as_mut(),
        }
    }
}

/// An estimator with what turns a cell's readings into its input (Rust: `CellFeed`), and
/// the order the readings came in.
struct Driven {
    kind: Kind,
    feed: est::CellFeed,
    nq: usize,
    /// The scanner's frame counter of the last profile (a gap in it is a dropout).
    frame: Option<u64>,
    last_profile: f64,
    last_tick: f64,
    profiles: usize,
    accepted: usize,
    zeros: Vec<f64>,
}

impl Driven {
    fn new(kind: Kind, args: CellArgs) -> Self {
        let nq = args.cell.nominal.nq();
        Self {
            kind,
            feed: est::CellFeed::new(args.cell, args.iso_w_b, args.iso_w_s),
            nq,
            frame: None,
            last_profile: f64::NEG_INFINITY,
            last_tick: f64::NEG_INFINITY,
            profiles: 0,
            accepted: 0,
            zeros: vec![0.0; nq],
        }
    }

    fn measure(
        &mut self,
        frame: u64,
        joints: est::JointReadings<'_>,
        points: &[[f64; 3]],
    ) -> est::Result<est::IcpRecord> {
        let estimator = self.kind.estimator();
        self.feed
            .measure(estimator, frame, joints, points.iter().copied())
    }

    fn tick(&mut self, joints: est::JointReadings<'_>) -> est::Result<est::FedEstimate> {
        self.feed.tick(self.kind.estimator(), joints)
    }
}

/// A pose estimator driven by hand from a cell's readings (Rust: an `Estimator` fed by
/// `CellFeed`): `add_profile` for each profile, `tick` (or `correction`) for each
/// controller period. Build one as `CalibratingEstimator` or `FilteringEstimator`.
#[pyclass(module = "scanservo._native", subclass)]
pub(crate) struct Estimator {
    driven: Driven,
}

/// The cell of the constructors' arguments, the scenario their defaults come from, and the
/// ICP's settings (the scenario's with the `icp` dict on top).
struct CellArgs {
    cell: est::Cell,
    iso_w_b: Isometry3<f64>,
    iso_w_s: Isometry3<f64>,
    scenario: sim::Scenario,
    icp: icp::IcpParams,
}

/// A pose argument: a 4x4 homogeneous matrix, or (7,) `[x, y, z, qx, qy, qz, qw]` as a tf
/// message has it (a quaternion of unit norm within 1e-9 is taken as it is, so a pose read
/// from a bag is the writer's to the bit).
fn pose_arg(a: &Bound<'_, PyAny>, name: &str) -> PyResult<Isometry3<f64>> {
    if let Ok(v) = a.extract::<F1<'_>>() {
        let v = vector(&v, name, 7)?;
        let q = nalgebra::Quaternion::new(v[6], v[3], v[4], v[5]);
        let norm = q.norm();
        if !(norm > 0.5 && norm < 2.0) {
            return Err(value_err(format!(
                "`{name}`: the quaternion [qx, qy, qz, qw] has norm {norm}, not 1"
            )));
        }
        let rotation = if (norm - 1.0).abs() < 1e-9 {
            nalgebra::UnitQuaternion::new_unchecked(q)
        } else {
            nalgebra::UnitQuaternion::from_quaternion(q)
        };
        return Ok(Isometry3::from_parts(
            nalgebra::Translation3::new(v[0], v[1], v[2]),
            rotation,
        ));
    }
    let m: F2<'_> = a.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "`{name}` must be a 4x4 matrix or [x, y, z, qx, qy, qz, qw]"
        ))
    })?;
    isometry(&m, name)
}

fn cell_args(
    robot: &Robot,
    target: &Bound<'_, PyAny>,
    sensor: &Bound<'_, PyAny>,
    poses: [Option<&Bound<'_, PyAny>>; 2],
    preset: &str,
    icp: Option<&Bound<'_, PyDict>>,
) -> PyResult<CellArgs> {
    let target: Arc<icp::Target> = if let Ok(t) = target.cast::<IcpTarget>() {
        t.get().target.clone()
    } else if let Ok(m) = target.cast::<Mesh>() {
        let mesh = m.get().mesh.clone();
        let t = target
            .py()
            .detach(|| icp::Target::new(mesh))
            .map_err(value_err)?;
        Arc::new(t)
    } else {
        return Err(PyTypeError::new_err(
            "`target` must be an IcpTarget or a Mesh (the workpiece in its frame O, metres)",
        ));
    };
    let scenario = sim::Scenario::preset(preset).map_err(value_err)?;
    let icp: icp::IcpParams = merged("icp", &scenario.icp, icp)?;
    icp.validate().map_err(value_err)?;
    let [base, object] = poses;
    let pose = |a: Option<&Bound<'_, PyAny>>, name| match a {
        Some(a) => pose_arg(a, name),
        None => Ok(Isometry3::identity()),
    };
    let model = robot.model.clone();
    Ok(CellArgs {
        cell: est::Cell {
            flange: model.tip(),
            nominal: model,
            iso_e_o: pose(object, "object_pose")?,
            target,
            profile_points: scenario.scanner.beams,
        },
        iso_w_b: pose(base, "base_pose")?,
        iso_w_s: pose_arg(sensor, "sensor_pose")?,
        scenario,
        icp,
    })
}

/// `params` (`T`'s fields; nested sections as dicts, each key optional) on top of `base`:
/// an unknown key is a TypeError naming it and the known ones, a bad value a ValueError.
fn merged<T>(what: &str, base: &T, params: Option<&Bound<'_, PyDict>>) -> PyResult<T>
where
    T: Clone + serde::Serialize + serde::de::DeserializeOwned,
{
    let Some(params) = params else {
        return Ok(base.clone());
    };
    let known = pythonize::pythonize(params.py(), base)?;
    let known = known.cast::<PyDict>()?;
    merge_into(what, known, params)?;
    pythonize::depythonize(known.as_any()).map_err(|e| value_err(format!("{what}: {e}")))
}

fn merge_into(what: &str, known: &Bound<'_, PyDict>, params: &Bound<'_, PyDict>) -> PyResult<()> {
    for (key, value) in params.iter() {
        let Some(old) = known.get_item(&key)? else {
            return Err(PyTypeError::new_err(format!(
                "{what}: unknown key {key}; the keys are {}",
                known.keys()
            )));
        };
        match (old.cast::<PyDict>(), value.cast::<PyDict>()) {
            (Ok(old), Ok(new)) => merge_into(&format!("{what}.{key}"), old, new)?,
            _ => known.set_item(&key, value)?,
        }
    }
    Ok(())
}

#[pymethods]
impl Estimator {
    /// Registers a profile captured at `t` (s, after the last profile's): `points`
    /// (N, 3) in the sensor frame S (m; a row that is not finite is a beam without a
    /// point), `q` the joint positions then (rad, m; length nq), `tau` the joint torques
    /// then (N m, N; zeros if None), `frame` the scanner's frame counter (default one more
    /// than the last; a gap is a dropout). In effect from the next `tick`. Returns the
    /// registration's record: `time_s`, `points`, `iterations`, `rms_m`, `status`,
    /// `accepted`, `event` (None or a dict with `kind`, e.g. "locked_on"), `mode`
    /// ("acquisition", "tracking", ...), `work`, `cost_us`, `latency_us`.
    #[pyo3(signature = (t, points, q, tau = None, frame = None))]
    fn add_profile<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        points: F2<'py>,
        q: F1<'py>,
        tau: Option<F1<'py>>,
        frame: Option<Whole<u64>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let frame = frame.map(|f| f.get("frame")).transpose()?;
        let d = &mut self.driven;
        if !t.is_finite() || t <= d.last_profile {
            return Err(value_err(format!(
                "`t` = {t}: a profile's time must be finite and after the last one's ({})",
                d.last_profile
            )));
        }
        let frame = frame.unwrap_or(d.frame.map_or(0, |f| f + 1));
        if d.frame.is_some_and(|last| frame <= last) {
            return Err(value_err(format!(
                "`frame` = {frame}: the frame counter must grow (last {})",
                d.frame.unwrap_or(0)
            )));
        }
        let q = vector(&q, "q", d.nq)?;
        let tau = match &tau {
            Some(a) => vector(a, "tau", d.nq)?,
            None => d.zeros.clone(),
        };
        // A row not finite is a beam without a point: the feed leaves it out.
        let (points_s, _) = rows(&points, "points", NonFinite::Keep)?;
        let joints = est::JointReadings {
            time: t,
            q: &q,
            torques: &tau,
        };
        let record = py
            .detach(|| d.measure(frame, joints, &points_s))
            .map_err(value_err)?;
        d.frame = Some(frame);
        d.last_profile = t;
        d.profiles += 1;
        d.accepted += usize::from(record.accepted);
        Ok(pythonize::pythonize(py, &record)?)
    }

    /// One controller period at `t` (s, not before the last tick's) with the joint
    /// readings then. Returns `correction` (4x4, H̄_icp: maps the nominal object frame O
    /// onto the measured one, thesis (3.6)), `workpiece` (4x4, the estimated pose of O in
    /// W = `nominal` @ inv(`correction`)), `nominal` (4x4, O in W from the nominal
    /// kinematics of `q`), `covariance` (6x6 of the correction: translation m², then
    /// rotation rad²; None where the estimator has none).
    #[pyo3(signature = (t, q, tau = None))]
    fn tick<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        q: F1<'py>,
        tau: Option<F1<'py>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let fed = self.tick_at(t, &q, tau.as_ref())?;
        let out = PyDict::new(py);
        out.set_item("correction", matrix4(py, &fed.estimate.correction.pose))?;
        out.set_item("workpiece", matrix4(py, &fed.iso_w_o))?;
        out.set_item("nominal", matrix4(py, &fed.iso_w_o_nominal))?;
        let covariance = fed.estimate.covariance.map(|c| matrix_out(py, &c));
        out.set_item("covariance", covariance)?;
        Ok(out)
    }

    /// The correction H̄_icp (4x4) for the joint readings `q`: one `tick` at `t`
    /// (default: the time of the last profile or tick).
    #[pyo3(signature = (q, t = None, tau = None))]
    fn correction<'py>(
        &mut self,
        py: Python<'py>,
        q: F1<'py>,
        t: Option<f64>,
        tau: Option<F1<'py>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let d = &self.driven;
        let t = t.unwrap_or(d.last_profile.max(d.last_tick).max(0.0));
        let fed = self.tick_at(t, &q, tau.as_ref())?;
        Ok(matrix4(py, &fed.estimate.correction.pose))
    }

    /// Profiles given so far.
    #[getter]
    fn profiles(&self) -> usize {
        self.driven.profiles
    }

    /// Of them, those whose registration the estimator used.
    #[getter]
    fn accepted(&self) -> usize {
        self.driven.accepted
    }

    fn __repr__(&self) -> String {
        let d = &self.driven;
        let kind = match d.kind {
            Kind::Filtering(_) => "FilteringEstimator",
            Kind::Calibrating(_) => "CalibratingEstimator",
        };
        format!(
            "{kind}(profiles={}, accepted={}, last profile at {})",
            d.profiles,
            d.accepted,
            if d.profiles == 0 {
                "none".to_string()
            } else {
                format!("{:.4} s", d.last_profile)
            }
        )
    }
}

impl Estimator {
    fn tick_at(&mut self, t: f64, q: &F1<'_>, tau: Option<&F1<'_>>) -> PyResult<est::FedEstimate> {
        let d = &mut self.driven;
        if !t.is_finite() || t < d.last_tick {
            return Err(value_err(format!(
                "`t` = {t}: a tick's time must be finite and not before the last one's ({})",
                d.last_tick
            )));
        }
        let q = vector(q, "q", d.nq)?;
        let tau = match tau {
            Some(a) => vector(a, "tau", d.nq)?,
            None => d.zeros.clone(),
        };
        let joints = est::JointReadings {
            time: t,
            q: &q,
            torques: &tau,
        };
        let fed = d.tick(joints).map_err(value_err)?;
        d.last_tick = t;
        Ok(fed)
    }
}

/// The calibrating estimator: learns the arm's kinematic error (and, with
/// `compliance={"prior": ...}`, its joints' compliances) online from the profiles, and
/// predicts the correction from the joint readings (docs/estimation.md).
///
/// `robot`: the arm's nominal model; `target`: the workpiece (in its frame O, m),
/// held at `object_pose` (O on the robot's tip; default identity); `sensor_pose`: the
/// sensor frame S in the world W; `base_pose`: the robot base in W (default
/// identity). A pose is a 4x4 matrix or `[x, y, z, qx, qy, qz, qw]` as a tf message
/// has it (a unit quaternion is taken to the bit, e.g. from a bag's /tf_static). Every setting defaults to the scenario
/// `preset`'s: `icp` (IcpParams fields, the tracking ICP), `budget_us` (µs of modelled
/// compute per profile; None: the preset's, one scan period: 1,000), `start` (a
/// `calibration()` dict of an earlier run), and `params`: sections of
/// `[estimator.calibration]` as dicts (`prior`, `keyframes`, `solve`, `acquisition`,
/// `tracking`, `output`, `compliance`), each key optional. An unknown key raises
/// TypeError naming it, a bad value ValueError.
#[pyclass(module = "scanservo._native", extends = Estimator)]
pub(crate) struct CalibratingEstimator;

#[pymethods]
impl CalibratingEstimator {
    #[new]
    #[pyo3(signature = (robot, target, sensor_pose, base_pose = None, object_pose = None,
        preset = "precision", icp = None, budget_us = None, start = None, **params))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot: PyRef<'_, Robot>,
        target: &Bound<'_, PyAny>,
        sensor_pose: &Bound<'_, PyAny>,
        base_pose: Option<&Bound<'_, PyAny>>,
        object_pose: Option<&Bound<'_, PyAny>>,
        preset: &str,
        icp: Option<&Bound<'_, PyDict>>,
        budget_us: Option<f64>,
        start: Option<&Bound<'_, PyAny>>,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let args = cell_args(
            &robot,
            target,
            sensor_pose,
            [base_pose, object_pose],
            preset,
            icp,
        )?;
        let (s, icp) = (&args.scenario, args.icp);
        let calibration: est::CalibrationParams =
            merged("CalibratingEstimator", &s.estimator.calibration, params)?;
        let start: Option<est::Calibration> = match start {
            Some(c) => Some(
                pythonize::depythonize(c)
                    .map_err(|e| value_err(format!("`start`: not a calibration ({e})")))?,
            ),
            None => None,
        };
        let mut budget = s.estimator.budget(&s.run);
        if let Some(us) = budget_us {
            budget.us = us;
        }
        let mut e = est::CalibratingEstimator::new(&args.cell, icp, calibration, start.as_ref())
            .map_err(value_err)?;
        e.set_budget(budget).map_err(value_err)?;
        let driven = Driven::new(Kind::Calibrating(Box::new(e)), args);
        Ok(PyClassInitializer::from(Estimator { driven }).add_subclass(Self))
    }

    /// What it learnt, as `calibration.json` holds it (`start=` of a later one).
    fn calibration<'py>(slf: PyRef<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let py = slf.py();
        let base = slf.as_super();
        let Kind::Calibrating(e) = &base.driven.kind else {
            unreachable!("a CalibratingEstimator holds the calibrating kind")
        };
        Ok(pythonize::pythonize(py, &e.calibration())?)
    }

    /// When the estimate first locked on (s), or None.
    #[getter]
    fn locked_at(slf: PyRef<'_, Self>) -> Option<f64> {
        let base = slf.as_super();
        match &base.driven.kind {
            Kind::Calibrating(e) => e.locked_at(),
            Kind::Filtering(_) => None,
        }
    }

    /// The identified error twists [ω; v] (rad, m), the base's first then one per joint
    /// (nq + 1, 6), and their standard deviations (nq + 1, 6).
    fn identified<'py>(
        slf: PyRef<'py, Self>,
    ) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>) {
        let py = slf.py();
        let base = slf.as_super();
        let Kind::Calibrating(e) = &base.driven.kind else {
            unreachable!("a CalibratingEstimator holds the calibrating kind")
        };
        let (twists, sd) = e.identified();
        let array = |rows: &[[f64; 6]]| {
            Array2::from_shape_fn((rows.len(), 6), |(i, j)| rows[i][j]).into_pyarray(py)
        };
        (array(&twists), array(&sd))
    }
}

/// The thesis's estimator: each profile registered from the last result (3.27)-(3.28),
/// the pose filter of Table 3.2 (3.23)-(3.26) on the results.
///
/// Arguments as `CalibratingEstimator`'s; `params` are the pose filter's (`b0`
/// 1/s², `b1` 1/s, `dt` s: the period `tick` is called at), defaults the preset's.
#[pyclass(module = "scanservo._native", extends = Estimator)]
pub(crate) struct FilteringEstimator;

#[pymethods]
impl FilteringEstimator {
    #[new]
    #[pyo3(signature = (robot, target, sensor_pose, base_pose = None, object_pose = None,
        preset = "estimation", icp = None, **params))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot: PyRef<'_, Robot>,
        target: &Bound<'_, PyAny>,
        sensor_pose: &Bound<'_, PyAny>,
        base_pose: Option<&Bound<'_, PyAny>>,
        object_pose: Option<&Bound<'_, PyAny>>,
        preset: &str,
        icp: Option<&Bound<'_, PyDict>>,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let args = cell_args(
            &robot,
            target,
            sensor_pose,
            [base_pose, object_pose],
            preset,
            icp,
        )?;
        let (s, icp) = (&args.scenario, args.icp);
        let filter: scanservo_control::PoseFilterParams =
            merged("FilteringEstimator", &s.filter, params)?;
        for (name, v) in [("b0", filter.b0), ("b1", filter.b1), ("dt", filter.dt)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(value_err(format!("`{name}` must be positive, got {v}")));
            }
        }
        let mut e = est::FilteringEstimator::new(
            args.cell.target.clone(),
            icp,
            filter,
            args.cell.profile_points,
        );
        e.set_cost_model(s.estimator.cost);
        let driven = Driven::new(Kind::Filtering(Box::new(e)), args);
        Ok(PyClassInitializer::from(Estimator { driven }).add_subclass(Self))
    }
}
