//! Inverse kinematics by damped least squares with a null-space pull.

use nalgebra::{DVector, Isometry3, Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::data::Data;
use crate::error::{KinematicsError, Result};
use crate::kinematics::{Reference, frame_jacobian, to_isometry};
use crate::model::{FrameId, Model};

/// Parameters of [`inverse_kinematics`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IkParams {
    /// Maximum iterations. Default 200.
    pub max_iterations: usize,
    /// Position tolerance (m). Default 1e-10.
    pub position_tolerance: f64,
    /// Rotation tolerance (rad). Default 1e-10.
    pub rotation_tolerance: f64,
    /// Damping λ of the least-squares step `Jᵀ (J Jᵀ + λ² 1)⁻¹ e`. Default 1e-4.
    pub damping: f64,
    /// Gain of the null-space pull toward the preferred configuration (per iteration,
    /// 0..1). Default 0.1.
    pub null_space_gain: f64,
    /// Largest joint step per iteration (rad or m). Default 0.3.
    pub max_step: f64,
}

impl Default for IkParams {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            position_tolerance: 1e-10,
            rotation_tolerance: 1e-10,
            damping: 1e-4,
            null_space_gain: 0.1,
            max_step: 0.3,
        }
    }
}

/// Pose error `[p_t - p; log(R_t Rᵀ)]` in base axes.
fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Joint positions that put `frame` at `target` (pose in the base), starting from `q0`
/// and pulled in the null space toward `q_preferred` (or `q0`). Joint limits are enforced
/// by clamping every iterate. Returns an error with the remaining error when it does not
/// converge (unreachable target, or one the limits forbid).
///
/// The null-space pull can steer the iterate into a singular configuration whose remaining
/// error the arm cannot reduce; then the solve is repeated once from `q0` without the pull.
pub fn inverse_kinematics(
    model: &Model,
    data: &mut Data,
    frame: FrameId,
    target: &Isometry3<f64>,
    q0: &[f64],
    q_preferred: Option<&[f64]>,
    params: &IkParams,
) -> Result<DVector<f64>> {
    match solve(model, data, frame, target, q0, q_preferred, params) {
        Err(KinematicsError::IkNotConverged { .. }) if params.null_space_gain != 0.0 => solve(
            model,
            data,
            frame,
            target,
            q0,
            q_preferred,
            &IkParams {
                null_space_gain: 0.0,
                ..*params
            },
        ),
        other => other,
    }
}

fn solve(
    model: &Model,
    data: &mut Data,
    frame: FrameId,
    target: &Isometry3<f64>,
    q0: &[f64],
    q_preferred: Option<&[f64]>,
    params: &IkParams,
) -> Result<DVector<f64>> {
    model.check_vector("q0", q0)?;
    if let Some(qp) = q_preferred {
        model.check_vector("q_preferred", qp)?;
    }
    let t = target.translation.vector;
    if !(t.iter().all(|v| v.is_finite()) && target.rotation.coords.iter().all(|v| v.is_finite())) {
        return Err(KinematicsError::NonFinite {
            what: "IK target pose".into(),
        });
    }
    let mut q = DVector::from_column_slice(q0);
    model.clamp_to_limits(q.as_mut_slice());
    let q_pref = DVector::from_column_slice(q_preferred.unwrap_or(q0));
    let mut err = Vector6::zeros();
    let lambda2 = params.damping * params.damping;
    for it in 0..params.max_iterations {
        frame_jacobian(model, data, q.as_slice(), frame, Reference::BaseAligned)?;
        let current = to_isometry(&data.iso_base_frame[frame]);
        err = pose_error(target, &current);
        let (ep, er) = (
            Vector3::new(err[0], err[1], err[2]).norm(),
            Vector3::new(err[3], err[4], err[5]).norm(),
        );
        if ep <= params.position_tolerance && er <= params.rotation_tolerance {
            return Ok(q);
        }
        let j = &data.jacobian;
        // J Jᵀ as a sum of column outer products: a fixed-size 6x6, where `j * j.transpose()`
        // of the dynamic-width Jacobian would go through a general matrix product.
        let mut jjt = Matrix6::<f64>::zeros();
        for c in j.column_iter() {
            let c = Vector6::new(c[0], c[1], c[2], c[3], c[4], c[5]);
            jjt += c * c.transpose();
        }
        // Damping shrinks as the error does, so the last steps are Gauss-Newton steps.
        let a: Matrix6<f64> = jjt + Matrix6::identity() * (lambda2 * (ep + er).min(1.0));
        let Some(chol) = a.cholesky() else {
            return Err(KinematicsError::IkNotConverged {
                iterations: it,
                position_error: ep,
                rotation_error: er,
            });
        };
        let mut dq = j.transpose() * chol.solve(&err);
        // Null space: z - J⁺ J z pulls toward the preferred posture without moving the frame.
        // The projector uses the undamped pseudo-inverse where J has full rank, so the pull
        // leaves the task error untouched to first order.
        let z = (&q_pref - &q) * params.null_space_gain;
        let jz: Vector6<f64> = j * &z;
        let exact = jjt.cholesky();
        let back = match &exact {
            Some(c) => c.solve(&jz),
            None => chol.solve(&jz),
        };
        dq += z - j.transpose() * back;
        let largest = dq.amax();
        if largest > params.max_step {
            dq *= params.max_step / largest;
        }
        q += dq;
        model.clamp_to_limits(q.as_mut_slice());
    }
    Err(KinematicsError::IkNotConverged {
        iterations: params.max_iterations,
        position_error: Vector3::new(err[0], err[1], err[2]).norm(),
        rotation_error: Vector3::new(err[3], err[4], err[5]).norm(),
    })
}
