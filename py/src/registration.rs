//! `IcpTarget` and its `Registration`.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use scanservo_icp as icp;
use scanservo_scanner as sc;

use crate::conv::*;
use crate::scan::Mesh;

/// The result of `IcpTarget.register` (Rust `icp::Registration`). Picklable.
#[pyclass(module = "scanservo._native", frozen, get_all)]
pub(crate) struct Registration {
    /// H_icp (4x4): maps the points onto the model (3.6). The initial guess unless the status
    /// is "converged" or "max_iterations".
    pub(crate) transform: Py<PyArray2<f64>>,
    /// Iterations run.
    pub(crate) iterations: usize,
    /// How it ended: one of `ICP_STATUSES` (Rust `Status::name`).
    pub(crate) status: &'static str,
    /// RMS point-to-plane residual (m) at the end.
    pub(crate) rms: f64,
    /// Point-to-plane pairs in the last iteration.
    pub(crate) num_correspondences: usize,
    /// The 6 eigenvalues of the scaled normal matrix, ascending.
    pub(crate) eigenvalues: Py<PyArray1<f64>>,
    /// The status is "degenerate": a direction the profile leaves unconstrained.
    pub(crate) degenerate: bool,
    /// The weakly constrained directions, e.g. "rotation about x (...)".
    pub(crate) weak_directions: Vec<String>,
    /// Rows of `points` left out for a NaN or infinite coordinate (`drop_nonfinite`).
    pub(crate) points_dropped: usize,
}

#[pymethods]
impl Registration {
    fn __repr__(&self) -> String {
        format!(
            "Registration(status={:?}, iterations={}, rms={:.3e})",
            self.status, self.iterations, self.rms
        )
    }
    /// Pickling: its fields.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py, (Bound<'py, PyAny>,)>> {
        let (py, r) = (slf.py(), slf.get());
        let fields = (
            r.transform.clone_ref(py),
            r.iterations,
            r.status,
            r.rms,
            r.num_correspondences,
            r.eigenvalues.clone_ref(py),
            r.weak_directions.clone(),
            r.points_dropped,
        );
        Ok((
            slf.get_type().getattr("_unpickle")?,
            (fields.into_pyobject(py)?.into_any(),),
        ))
    }
    /// The inverse of `__reduce__`.
    #[staticmethod]
    #[allow(clippy::type_complexity)]
    fn _unpickle(
        py: Python<'_>,
        fields: (
            F2<'_>,
            usize,
            String,
            f64,
            usize,
            F1<'_>,
            Vec<String>,
            usize,
        ),
    ) -> PyResult<Self> {
        let (transform, iterations, status, rms, num_correspondences, eigenvalues, weak, dropped) =
            fields;
        let status = icp::Status::from_name(&status)
            .ok_or_else(|| value_err(format!("a pickled Registration with status `{status}`")))?;
        Ok(Self {
            transform: transform.as_array().to_owned().into_pyarray(py).unbind(),
            iterations,
            status: status.name(),
            rms,
            num_correspondences,
            eigenvalues: eigenvalues.as_array().to_owned().into_pyarray(py).unbind(),
            degenerate: status == icp::Status::Degenerate,
            weak_directions: weak,
            points_dropped: dropped,
        })
    }
}

/// The keywords `params` with a `robust` kernel given by its name (`"huber"`) as that
/// kernel with its usual threshold (`RobustKernel::named`).
fn robust_by_name<'py>(
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    let Some(params) = params else {
        return Ok(None);
    };
    let Some(name) = params
        .get_item("robust")?
        .and_then(|r| r.extract::<String>().ok())
    else {
        return Ok(Some(params.clone()));
    };
    let kernel = icp::RobustKernel::named(&name).ok_or_else(|| {
        value_err(format!(
            "register(): `robust` = {name:?}: expected one of {} or a dict such as \
             {{\"kind\": \"huber\", \"k\": 1e-4}}",
            icp::RobustKernel::NAMES.join(", ")
        ))
    })?;
    let copy = params.copy()?;
    copy.set_item("robust", pythonize::pythonize(params.py(), &kernel)?)?;
    Ok(Some(copy))
}

/// A mesh prepared for model-based ICP (Rust `icp::Target`: a kd-tree over the centroids on top of the
/// Mesh's normals and 1-rings). Made from a `Mesh`, it shares that mesh with the scanner: one BVH (built on
/// the first scan or exact registration) serves both. Picklable (its mesh, prepared again on
/// loading).
///
/// `IcpTarget(mesh)` or `IcpTarget(vertices (N, 3), faces (M, 3))`.
#[pyclass(module = "scanservo._native", frozen)]
pub(crate) struct IcpTarget {
    pub(crate) target: Arc<icp::Target>,
}

#[pymethods]
impl IcpTarget {
    /// IcpTarget(mesh) or IcpTarget(vertices (N, 3), faces (M, 3)). From a `Mesh` it shares
    /// that mesh (and its BVH, built on the first scan or exact registration) with scans.
    #[new]
    #[pyo3(signature = (mesh_or_vertices, faces = None))]
    fn new(
        py: Python<'_>,
        mesh_or_vertices: &Bound<'_, PyAny>,
        faces: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let mesh: Arc<sc::Mesh> = match (mesh_or_vertices.cast::<Mesh>(), faces) {
            (Ok(m), None) => m.get().mesh.clone(),
            (_, Some(f)) => {
                let v: F2 = mesh_or_vertices.extract()?;
                let f: F2 = f.extract()?;
                Mesh::new(v, f)?.mesh
            }
            (Err(_), None) => {
                return Err(pyo3::exceptions::PyTypeError::new_err(
                    "IcpTarget(mesh) needs a Mesh, or pass IcpTarget(vertices, faces)",
                ));
            }
        };
        let target = py.detach(|| icp::Target::new(mesh)).map_err(value_err)?;
        Ok(Self {
            target: Arc::new(target),
        })
    }

    /// Pickling: its mesh (prepared again on loading: the kd-tree and the 1-rings).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py, (Bound<'py, PyAny>,)>> {
        let mesh = Mesh {
            mesh: slf.get().target.mesh().clone(),
        };
        let mesh = Bound::new(slf.py(), mesh)?.into_any();
        Ok((slf.get_type().into_any(), (mesh,)))
    }
    fn __repr__(&self) -> String {
        let mesh = self.target.mesh();
        format!(
            "IcpTarget({} triangles, {:.4} m² of surface)",
            mesh.triangles().len(),
            mesh.surface_area()
        )
    }

    /// Registers `points` (N, 3), given in the object's nominal frame, to the mesh,
    /// starting from `initial` (4x4, default identity). With `sensor_origin` (3,), where
    /// the scanner's beams start in the points' frame, each point's lever arm is taken
    /// where its beam meets the tangent plane (Rust `register_from`): noise along the beams
    /// then does not bias the rotation; `variant="projective_point_to_plane"` (which needs
    /// it) pairs each point with where its beam meets the model. Rows with a NaN or
    /// infinite coordinate (a scanner's missing beams) are left out and counted
    /// (`points_dropped`); `drop_nonfinite=False` makes one a ValueError. A registration
    /// that fails on points whose extent is far from the mesh's warns of a unit mismatch
    /// (UserWarning). A bad keyword is a ValueError naming it, what it takes and its
    /// default; an unknown one a TypeError listing every argument. The keywords are the
    /// fields of the Rust `IcpParams` with their names and units (angles in radians); each
    /// one left out keeps the Rust default, which `icp_defaults()` lists (thesis Table
    /// 3.3). The scenario's ICP is `register(points, initial, **default_config()["icp"])`. Releases
    /// the GIL; each thread keeps its own workspace.
    ///
    /// Keywords (default):
    /// - `variant` ("approx_point_to_plane", ApPzE): correspondences and metric, one of
    ///   `Variant`'s names (docs/icp.md).
    /// - `max_iterations` (6): k_max (3.20).
    /// - `min_step_translation` (1e-4 m), `min_step_rotation` (0.1 deg in rad): a step
    ///   below both ends the iteration as converged (3.19).
    /// - `max_translation` (0.05 m), `max_rotation` (5 deg in rad): a total correction
    ///   beyond either is rejected (3.21).
    /// - `max_correspondence_distance` (inf, m): pairs farther apart are dropped.
    /// - `robust` ("none"): down-weighting of large residuals, a `RobustKernel` dict or a
    ///   kind's name.
    /// - `min_points` (6): fewer usable pairs give "too_few_points".
    /// - `weak_ratio` (1e-4): a direction whose eigenvalue over the largest is below this
    ///   is reported in `weak_directions` (§5.5.1).
    /// - `degenerate_ratio` (1e-10): below it the registration stops as "degenerate".
    /// - `damping` (3): Levenberg-Marquardt-style damping `damping · (rms / L)² · tr(A)`
    ///   of each step (L the points' spread); 0: the thesis's Gauss-Newton step.
    /// - `prior` (0): weight of a pull of the total correction toward `initial`, which
    ///   keeps directions a profile barely constrains near the guess.
    /// - `parallel_min_points` (2048): correspondences searched with threads from this
    ///   many points on (the same result either way).
    #[pyo3(signature = (points, initial = None, sensor_origin = None, *, drop_nonfinite = true, **params))]
    fn register(
        &self,
        py: Python<'_>,
        points: F2<'_>,
        initial: Option<F2<'_>>,
        sensor_origin: Option<F1<'_>>,
        drop_nonfinite: bool,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Registration> {
        // Rows not finite are a scanner's missing beams, left out unless refused.
        let nonfinite = if drop_nonfinite {
            NonFinite::Drop
        } else {
            NonFinite::Refuse(" (drop_nonfinite=True leaves such rows out)")
        };
        let (pts, points_dropped) = rows(&points, "points", nonfinite)?;
        let pts: Vec<Point3<f64>> = pts.into_iter().map(Point3::from).collect();
        let init = match &initial {
            Some(a) => isometry(a, "initial")?,
            None => Isometry3::identity(),
        };
        let origin = match &sensor_origin {
            Some(a) => Some(Point3::from_slice(&vector(a, "sensor_origin", 3)?)),
            None => None,
        };
        let params = robust_by_name(params)?;
        let params: icp::IcpParams = params_from_kwargs(
            "register",
            params.as_ref(),
            &["points", "initial", "sensor_origin", "drop_nonfinite"],
        )?;
        params.validate().map_err(value_err)?;
        let target = self.target.clone();
        // One workspace per calling thread, reused: no allocation per call once warm, and
        // threads registering at once never wait for each other.
        thread_local! {
            static WORKSPACE: std::cell::RefCell<icp::Workspace> = std::cell::RefCell::new(icp::Workspace::new());
        }
        let r = py
            .detach(|| {
                WORKSPACE.with(|ws| {
                    let ws = &mut ws.borrow_mut();
                    match &origin {
                        Some(o) => icp::register_from(&target, &pts, o, &init, &params, ws),
                        None => icp::register(&target, &pts, &init, &params, ws),
                    }
                })
            })
            .map_err(value_err)?;
        if !matches!(
            r.status,
            icp::Status::Converged | icp::Status::MaxIterations
        ) {
            warn_of_units(py, &pts, &self.target)?;
        }
        Ok(Registration {
            transform: matrix4(py, &r.transform).unbind(),
            iterations: r.iterations,
            status: r.status.name(),
            rms: r.rms,
            num_correspondences: r.num_correspondences,
            eigenvalues: r.eigenvalues.to_vec().into_pyarray(py).unbind(),
            degenerate: r.status == icp::Status::Degenerate,
            weak_directions: r.weak_directions().map(|d| d.to_string()).collect(),
            points_dropped,
        })
    }
}

/// A registration that failed on points whose extent is far from the mesh's, by more
/// than a part and a profile differ: a UserWarning naming the likely unit mismatch (points
/// in mm against a mesh in m, or the other way).
fn warn_of_units(py: Python<'_>, points: &[Point3<f64>], target: &icp::Target) -> PyResult<()> {
    let Some(first) = points.first() else {
        return Ok(());
    };
    let (lo, hi) = points
        .iter()
        .fold((*first, *first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    let (mesh_lo, mesh_hi) = target.mesh().bounding_box();
    let (span, mesh_span) = ((hi - lo).norm(), (mesh_hi - mesh_lo).norm());
    let ratio = span / mesh_span;
    let hint = if ratio > 30.0 {
        "are the points in mm and the mesh in m? (multiply the points by 1e-3)"
    } else if ratio < 1.0 / 300.0 && span > 0.0 {
        "is the mesh in mm and the points in m? (Mesh.load(path, scale=1e-3))"
    } else {
        return Ok(());
    };
    let message = format!(
        "register(): the points span {span:.3e}, the mesh {mesh_span:.3e} (in the same units): {hint}"
    );
    let message = std::ffi::CString::new(message).expect("no NUL in the message");
    PyErr::warn(
        py,
        &py.get_type::<pyo3::exceptions::PyUserWarning>(),
        &message,
        1,
    )
}
