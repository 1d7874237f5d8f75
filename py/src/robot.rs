//! `Robot`: the kinematics and dynamics of an arm.

use std::sync::Arc;

use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;

use scanservo_kinematics as kin;

use crate::conv::*;

/// A serial arm (Rust `Model`). Every method takes joint vectors of length `nq` and
/// releases the GIL while it computes. Picklable (the URDF's text and each `with_*` since,
/// built again on loading), so process pools, Dask and Ray workers can take one.
#[pyclass(module = "scanservo._native", frozen)]
pub(crate) struct Robot {
    pub(crate) model: Arc<kin::Model>,
    /// How it was built, to build it again in another process (pickling).
    recipe: Arc<Recipe>,
}

/// How a `Robot` was made: its source, then each `with_*` in turn.
#[derive(Clone, Debug)]
struct Recipe {
    /// The URDF's text with the chain's base and tip links; None: the bundled iiwa 14.
    urdf: Option<(String, String, String)>,
    steps: Vec<Step>,
}

#[derive(Clone, Debug)]
enum Step {
    KinematicErrors(Vec<f64>, Vec<f64>),
    Armature(Vec<f64>),
}

impl Recipe {
    fn build(&self) -> kin::Result<kin::Model> {
        let mut model = match &self.urdf {
            None => kin::Model::iiwa14(),
            Some((text, base, tip)) => kin::Model::from_urdf_str(text, base, tip)?,
        };
        for step in &self.steps {
            model = match step {
                Step::KinematicErrors(d_y, dq) => model.with_kinematic_errors(d_y, dq)?,
                Step::Armature(a) => model.with_armature(a)?,
            };
        }
        Ok(model)
    }

    fn then(&self, step: Step) -> Self {
        let mut next = self.clone();
        next.steps.push(step);
        next
    }
}

impl Robot {
    fn built(model: kin::Model, recipe: Recipe) -> Self {
        Self {
            model: Arc::new(model),
            recipe: Arc::new(recipe),
        }
    }
    pub(crate) fn q(&self, a: &F1<'_>, name: &str) -> PyResult<Vec<f64>> {
        vector(a, name, self.model.nq())
    }
    /// Runs `f` on a fresh `Data` with the GIL released.
    pub(crate) fn compute<R: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&kin::Model, &mut kin::Data) -> kin::Result<R> + Send,
    ) -> PyResult<R> {
        let model = &*self.model;
        py.detach(|| f(model, &mut kin::Data::new(model)))
            .map_err(kin_err)
    }
}

#[pymethods]
impl Robot {
    /// The KUKA LBR iiwa 14 R820 of the thesis's Table 2.1.
    #[staticmethod]
    fn iiwa14() -> Self {
        Self::built(
            kin::Model::iiwa14(),
            Recipe {
                urdf: None,
                steps: Vec::new(),
            },
        )
    }
    /// The serial chain from link `base` to link `tip` of a URDF file (fixed joints
    /// merged). A malformed file raises ValueError naming the element.
    #[staticmethod]
    fn from_urdf(
        py: Python<'_>,
        path: std::path::PathBuf,
        base: &str,
        tip: &str,
    ) -> PyResult<Self> {
        let model = py
            .detach(|| kin::Model::from_urdf_file(&path, base, tip))
            .map_err(kin_err)?;
        // The file as it was read (the model is built from its text alone).
        let text = std::fs::read_to_string(&path).map_err(|e| {
            pyo3::exceptions::PyOSError::new_err(format!("{}: {e}", path.display()))
        })?;
        let recipe = Recipe {
            urdf: Some((text, base.into(), tip.into())),
            steps: Vec::new(),
        };
        Ok(Self::built(model, recipe))
    }
    /// As `from_urdf`, from the URDF's text.
    #[staticmethod]
    fn from_urdf_str(py: Python<'_>, text: String, base: &str, tip: &str) -> PyResult<Self> {
        let recipe = Recipe {
            urdf: Some((text, base.into(), tip.into())),
            steps: Vec::new(),
        };
        let model = py.detach(|| recipe.build()).map_err(kin_err)?;
        Ok(Self::built(model, recipe))
    }
    /// A copy with the thesis's model error (2.25): per joint an offset `d_y` (m) along
    /// y of the joint frame and a joint-angle offset `q_offset` (rad).
    fn with_kinematic_errors(&self, d_y: F1<'_>, q_offset: F1<'_>) -> PyResult<Self> {
        let (dy, dq) = (self.q(&d_y, "d_y")?, self.q(&q_offset, "q_offset")?);
        let model = self
            .model
            .with_kinematic_errors(&dy, &dq)
            .map_err(kin_err)?;
        Ok(Self::built(
            model,
            self.recipe.then(Step::KinematicErrors(dy, dq)),
        ))
    }
    /// A copy with the drives' rotor inertias reflected to the joints (kg m², one per
    /// joint, >= 0): on the mass matrix's diagonal and in the inverse dynamics.
    fn with_armature(&self, armature: F1<'_>) -> PyResult<Self> {
        let b = self.q(&armature, "armature")?;
        let model = self.model.with_armature(&b).map_err(kin_err)?;
        Ok(Self::built(model, self.recipe.then(Step::Armature(b))))
    }
    /// Pickling: the URDF's text (or the bundled iiwa) and each `with_*` applied since;
    /// built again on loading, to the same model.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py, (Bound<'py, PyAny>,)>> {
        let py = slf.py();
        let r = &slf.get().recipe;
        let steps: Vec<(String, Vec<f64>, Vec<f64>)> = r
            .steps
            .iter()
            .map(|s| match s {
                Step::KinematicErrors(a, b) => {
                    ("kinematic_errors".to_string(), a.clone(), b.clone())
                }
                Step::Armature(a) => ("armature".to_string(), a.clone(), Vec::new()),
            })
            .collect();
        let state = (r.urdf.clone(), steps).into_pyobject(py)?.into_any();
        Ok((slf.get_type().getattr("_unpickle")?, (state,)))
    }
    /// The inverse of `__reduce__`.
    #[staticmethod]
    #[allow(clippy::type_complexity)]
    fn _unpickle(
        py: Python<'_>,
        state: (
            Option<(String, String, String)>,
            Vec<(String, Vec<f64>, Vec<f64>)>,
        ),
    ) -> PyResult<Self> {
        let (urdf, steps) = state;
        let steps = steps
            .into_iter()
            .map(|(kind, a, b)| match kind.as_str() {
                "kinematic_errors" => Ok(Step::KinematicErrors(a, b)),
                "armature" => Ok(Step::Armature(a)),
                other => Err(value_err(format!(
                    "a pickled Robot with an unknown step `{other}`"
                ))),
            })
            .collect::<PyResult<Vec<_>>>()?;
        let recipe = Recipe { urdf, steps };
        let model = py.detach(|| recipe.build()).map_err(kin_err)?;
        Ok(Self::built(model, recipe))
    }
    fn __repr__(&self) -> String {
        let m = &*self.model;
        let frames = m.frames();
        let limits: Vec<String> = m
            .joints()
            .iter()
            .map(|j| format!("{:.0}..{:.0}", j.lower.to_degrees(), j.upper.to_degrees()))
            .collect();
        format!(
            "Robot({:?}, nq={}, {} -> {}, joint limits (deg) [{}])",
            m.name,
            m.nq(),
            frames[0].name,
            frames[m.tip()].name,
            limits.join(", ")
        )
    }
    /// Number of joints.
    #[getter]
    fn nq(&self) -> usize {
        self.model.nq()
    }
    /// Flange pose (4x4) in the base.
    fn fk<'py>(&self, py: Python<'py>, q: F1<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.q(&q, "q")?;
        let iso = self.compute(py, |m, d| kin::tip_pose(m, d, &q))?;
        Ok(matrix4(py, &iso))
    }
    /// Geometric Jacobian of the flange (6 x nq, rows [linear; angular], base axes).
    fn jacobian<'py>(&self, py: Python<'py>, q: F1<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.q(&q, "q")?;
        let j = self.compute(py, |m, d| {
            kin::frame_jacobian(m, d, &q, m.tip(), kin::Reference::BaseAligned)?;
            Ok(d.jacobian.clone())
        })?;
        Ok(matrix_out(py, &j))
    }
    /// Inverse dynamics: the torques for accelerations `qdd` at (q, qd).
    fn rnea<'py>(
        &self,
        py: Python<'py>,
        q: F1<'py>,
        qd: F1<'py>,
        qdd: F1<'py>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, qd, qdd) = (self.q(&q, "q")?, self.q(&qd, "qd")?, self.q(&qdd, "qdd")?);
        let tau = self.compute(py, |m, d| kin::rnea(m, d, &q, &qd, &qdd).cloned())?;
        Ok(vector_out(py, &tau))
    }
    /// Joint-space mass matrix M(q) (nq x nq).
    fn mass_matrix<'py>(&self, py: Python<'py>, q: F1<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.q(&q, "q")?;
        let mass = self.compute(py, |m, d| kin::crba(m, d, &q).cloned())?;
        Ok(matrix_out(py, &mass))
    }
    /// Gravity torques g(q).
    fn gravity<'py>(&self, py: Python<'py>, q: F1<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.q(&q, "q")?;
        let g = self.compute(py, |m, d| kin::gravity(m, d, &q).cloned())?;
        Ok(vector_out(py, &g))
    }
    /// C(q, qd) qd + g(q).
    fn nonlinear_effects<'py>(
        &self,
        py: Python<'py>,
        q: F1<'py>,
        qd: F1<'py>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, qd) = (self.q(&q, "q")?, self.q(&qd, "qd")?);
        let h = self.compute(py, |m, d| kin::nonlinear_effects(m, d, &q, &qd).cloned())?;
        Ok(vector_out(py, &h))
    }
    /// Joint accelerations for torques `tau` at (q, qd).
    fn forward_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: F1<'py>,
        qd: F1<'py>,
        tau: F1<'py>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, qd, tau) = (self.q(&q, "q")?, self.q(&qd, "qd")?, self.q(&tau, "tau")?);
        let qdd = self.compute(py, |m, d| {
            kin::forward_dynamics(m, d, &q, &qd, &tau).cloned()
        })?;
        Ok(vector_out(py, &qdd))
    }
    /// Joint positions that put the flange at `pose` (4x4), from `q0` (damped least
    /// squares within the joint limits, null space toward q = 0). ValueError if it does not
    /// converge.
    fn ik<'py>(
        &self,
        py: Python<'py>,
        pose: F2<'py>,
        q0: F1<'py>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let target = isometry(&pose, "pose")?;
        let q0 = self.q(&q0, "q0")?;
        let q = self.compute(py, |m, d| {
            kin::inverse_kinematics(m, d, m.tip(), &target, &q0, None, &kin::IkParams::default())
        })?;
        Ok(vector_out(py, &q))
    }
}
