//! The arm's error state: the error transforms, the joints' compliances and the last slip,
//! with its chart (a twist on the right of each error).

use nalgebra::{DVector, Isometry3, Vector6};
use scanservo_kinematics::{JointType, Model};

use super::twist::{difference, exp_small, log_small};

/// What the calibration estimates: the error transforms Eᵢ = exp(θᵢ) (base first), the
/// identified joints' compliances cⱼ (none unless `compliance.prior` > 0) and the last
/// slip of the workpiece in its holder `slip` (d: every correction before it was d⁻¹ C
/// of the correction C the errors give now; the identity before a slip). Its chart: a
/// twist on the right of each error, the compliances' differences, then a twist on the
/// right of the slip ([`ArmState::slip_row`]).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ArmState {
    pub(super) errors: Vec<Isometry3<f64>>,
    pub(super) compliance: Vec<f64>,
    pub(super) slip: Isometry3<f64>,
}

impl ArmState {
    /// The state without a slip.
    pub(super) fn new(errors: Vec<Isometry3<f64>>, compliance: Vec<f64>) -> Self {
        Self {
            errors,
            compliance,
            slip: Isometry3::identity(),
        }
    }

    /// The first row of the slip's twist in the chart (its dimension is 6 more).
    pub(super) fn slip_row(&self) -> usize {
        6 * self.errors.len() + self.compliance.len()
    }

    /// `self ⊖ from` into `out`.
    pub(super) fn difference(&self, from: &Self, out: &mut DVector<f64>) {
        difference(&self.errors, &from.errors, out);
        let c0 = 6 * self.errors.len();
        for (j, (c, c_from)) in self.compliance.iter().zip(&from.compliance).enumerate() {
            out[c0 + j] = c - c_from;
        }
        out.fixed_rows_mut::<6>(self.slip_row())
            .copy_from(&log_small(&(from.slip.inverse() * self.slip)));
    }

    /// `self ⊕ scale d`.
    pub(super) fn step(&mut self, d: &DVector<f64>, scale: f64) {
        for (i, e) in self.errors.iter_mut().enumerate() {
            *e *= exp_small(&(d.fixed_rows::<6>(6 * i).into_owned() * scale));
        }
        let c0 = 6 * self.errors.len();
        for (j, c) in self.compliance.iter_mut().enumerate() {
            *c += d[c0 + j] * scale;
        }
        let s0 = self.slip_row();
        self.slip *= exp_small(&(d.fixed_rows::<6>(s0).into_owned() * scale));
    }

    pub(super) fn copy_from(&mut self, other: &Self) {
        self.errors.copy_from_slice(&other.errors);
        self.compliance.copy_from_slice(&other.compliance);
        self.slip = other.slip;
    }

    /// The error transforms with each identified joint's deflection at the torque readings
    /// `torques`, into `out`: Eⱼ₊₁' = exp(-sⱼ cⱼ τⱼ) Eⱼ₊₁, sⱼ the joint's unit twist in its
    /// frame (`joint_twists`): the link lags its reading by cⱼ τⱼ (the spring of an
    /// elastic joint carries τⱼ = K (θ - q)), a motion before the error after it.
    pub(super) fn deflected(
        &self,
        joint_twists: &[Vector6<f64>],
        torques: &[f64],
        out: &mut [Isometry3<f64>],
    ) {
        out.copy_from_slice(&self.errors);
        for (j, ((c, s), tau)) in self
            .compliance
            .iter()
            .zip(joint_twists)
            .zip(torques)
            .enumerate()
        {
            out[j + 1] = exp_small(&(s * (-c * tau))) * self.errors[j + 1];
        }
    }
}

/// The unit twists [ω; v] of the first `count` joints in their frames: [axis; 0] for a
/// revolute joint, [0; axis] for a prismatic one.
pub(super) fn joint_twists(model: &Model, count: usize) -> Vec<Vector6<f64>> {
    let twist = |j: &scanservo_kinematics::Joint| {
        let a = j.axis();
        match j.kind {
            JointType::Revolute => Vector6::new(a.x, a.y, a.z, 0.0, 0.0, 0.0),
            JointType::Prismatic => Vector6::new(0.0, 0.0, 0.0, a.x, a.y, a.z),
        }
    };
    model.joints().iter().take(count).map(twist).collect()
}
