//! `Robot`: the kinematics and dynamics of an arm.

use std::sync::Arc;

use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;

use scanservo_kinematics as kin;

use crate::conv::*;

/// A serial robot (default: the iiwa 14 of Table 2.1).
#[pyclass(module = "scanservo._native", frozen)]
pub(crate) struct Robot {
    pub(crate) model: Arc<kin::Model>,
}

impl Robot {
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
    /// The KUKA LBR iiwa 14 R820 of the thesis's Table 2.1 (Rust: `Model::iiwa14`).
    #[staticmethod]
    fn iiwa14() -> Self {
        Self {
            model: Arc::new(kin::Model::iiwa14()),
        }
    }
    /// The serial chain from link `base` to link `tip` of a URDF file (Rust:
    /// `Model::from_urdf_file`).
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
        Ok(Self {
            model: Arc::new(model),
        })
    }
    /// A copy with the thesis's model error (2.25): d_y (m) and q_offset (rad) per joint.
    fn with_kinematic_errors(&self, d_y: F1<'_>, q_offset: F1<'_>) -> PyResult<Self> {
        let (dy, dq) = (self.q(&d_y, "d_y")?, self.q(&q_offset, "q_offset")?);
        Ok(Self {
            model: Arc::new(
                self.model
                    .with_kinematic_errors(&dy, &dq)
                    .map_err(kin_err)?,
            ),
        })
    }
    /// A copy with the drives' rotor inertias reflected to the joints (kg m²; Rust:
    /// `Model::with_armature`): on the mass matrix's diagonal and in the inverse dynamics.
    fn with_armature(&self, armature: F1<'_>) -> PyResult<Self> {
        let b = self.q(&armature, "armature")?;
        Ok(Self {
            model: Arc::new(self.model.with_armature(&b).map_err(kin_err)?),
        })
    }
    /// Number of joints.
    #[getter]
    fn nq(&self) -> usize {
        self.model.nq()
    }
    /// Flange pose (4x4) in the base (Rust: `tip_pose`).
    fn fk<'py>(&self, py: Python<'py>, q: F1<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.q(&q, "q")?;
        let iso = self.compute(py, |m, d| kin::tip_pose(m, d, &q))?;
        Ok(matrix4(py, &iso))
    }
    /// Geometric Jacobian (6 x n, rows [linear; angular], base axes) of the flange (Rust:
    /// `frame_jacobian` of the tip, `Reference::BaseAligned`).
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
    /// Joint-space mass matrix M(q) (Rust: `crba`).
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
    /// Coriolis, centrifugal and gravity torques C(q, qd) qd + g(q).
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
    /// Joint positions putting the flange at `pose` (4x4), from `q0` (Rust:
    /// `inverse_kinematics` with the default `IkParams`, null space toward q = 0).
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
