//! [`Data`]: every buffer the algorithms need for one model, allocated once.

use nalgebra::{DMatrix, DVector, IsometryMatrix3, Matrix3, Matrix6xX, Vector3};

use crate::model::Model;

/// Scratch and results of the algorithms for one [`Model`] (Pinocchio's `Data`).
///
/// Create it once with [`Data::new`]; no algorithm allocates afterwards. One `Data` per
/// thread. Results stay in the fields after a call (`tau`, `mass_matrix`, poses ...).
#[derive(Debug, Clone)]
pub struct Data {
    /// Pose of body `i` in its parent body (or the base), from the last call.
    pub iso_parent_body: Vec<IsometryMatrix3<f64>>,
    /// Pose of body `i` in the base, from the last [`crate::forward_kinematics`] (or
    /// [`crate::crba`], which computes it too).
    pub iso_base_body: Vec<IsometryMatrix3<f64>>,
    /// Pose of every model frame in the base, from the last [`crate::forward_kinematics`].
    pub iso_base_frame: Vec<IsometryMatrix3<f64>>,
    /// Joint torques from [`crate::rnea`] (N m or N), length nq.
    pub tau: DVector<f64>,
    /// Gravity torques g(q) from [`crate::gravity`], length nq.
    pub g: DVector<f64>,
    /// Nonlinear effects C(q, v) v + g(q) from [`crate::nonlinear_effects`], length nq.
    pub nle: DVector<f64>,
    /// Joint-space mass matrix M(q) from [`crate::crba`], nq x nq, symmetric.
    pub mass_matrix: DMatrix<f64>,
    /// Joint accelerations from [`crate::forward_dynamics`], length nq.
    pub qdd: DVector<f64>,
    /// Jacobian from [`crate::frame_jacobian`], 6 x nq, rows `[linear; angular]`.
    pub jacobian: Matrix6xX<f64>,
    // Recursion scratch, per body, in body coordinates.
    pub(crate) omega: Vec<Vector3<f64>>,
    pub(crate) omega_dot: Vec<Vector3<f64>>,
    pub(crate) acc: Vec<Vector3<f64>>,
    pub(crate) force: Vec<Vector3<f64>>,
    pub(crate) moment: Vec<Vector3<f64>>,
    pub(crate) comp_mass: Vec<f64>,
    pub(crate) comp_h: Vec<Vector3<f64>>,
    pub(crate) comp_inertia: Vec<Matrix3<f64>>,
    pub(crate) chol: DMatrix<f64>,
    pub(crate) rhs: DVector<f64>,
    /// Stages of [`crate::rk4_step`]: 8 vectors of length nq.
    pub(crate) rk4: Vec<f64>,
    /// The configuration of the last [`crate::forward_kinematics`].
    pub(crate) q_fk: Vec<f64>,
}

impl Data {
    /// Allocates every buffer for `model`.
    pub fn new(model: &Model) -> Self {
        let n = model.nq();
        let iso = IsometryMatrix3::identity();
        let v = Vector3::zeros();
        Self {
            iso_parent_body: vec![iso; n],
            iso_base_body: vec![iso; n],
            iso_base_frame: vec![iso; model.frames.len()],
            tau: DVector::zeros(n),
            g: DVector::zeros(n),
            nle: DVector::zeros(n),
            mass_matrix: DMatrix::zeros(n, n),
            qdd: DVector::zeros(n),
            jacobian: Matrix6xX::zeros(n),
            omega: vec![v; n],
            omega_dot: vec![v; n],
            acc: vec![v; n],
            force: vec![v; n],
            moment: vec![v; n],
            comp_mass: vec![0.0; n],
            comp_h: vec![v; n],
            comp_inertia: vec![Matrix3::zeros(); n],
            chol: DMatrix::zeros(n, n),
            rhs: DVector::zeros(n),
            rk4: vec![0.0; 8 * n],
            q_fk: vec![0.0; n],
        }
    }

    /// Makes room for frames added to the model after this `Data` was created.
    pub(crate) fn fit_frames(&mut self, model: &Model) {
        if self.iso_base_frame.len() != model.frames.len() {
            self.iso_base_frame
                .resize(model.frames.len(), IsometryMatrix3::identity());
        }
    }
}
