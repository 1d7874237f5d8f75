//! The pose filter of §3.3.2: seven second-order low passes (3.23) on the ICP translation
//! and quaternion, discretised by zero-order hold at the controller rate (3.26), with the
//! normalised quaternion (3.24c), its derivative (3.24d) and the angular velocity (3.25c).

use nalgebra::{Isometry3, Quaternion, SVector, Translation3, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::zoh::DiscreteLti;

/// Filter coefficients; defaults are Table 3.2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseFilterParams {
    /// b_f0 (1/s²). Default 400.
    pub b0: f64,
    /// b_f1 (1/s). Default 40.
    pub b1: f64,
    /// Sample time T_R (s). Default 125e-6.
    pub dt: f64,
}

impl Default for PoseFilterParams {
    fn default() -> Self {
        Self {
            b0: 400.0,
            b1: 40.0,
            dt: 125e-6,
        }
    }
}

/// The filtered pose and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilteredPose {
    /// H̄_icp (3.25a).
    pub pose: Isometry3<f64>,
    /// ḋ̄_icp (3.25b) (m/s).
    pub velocity: Vector3<f64>,
    /// ω̄_icp (3.25c) (rad/s), in the frame the quaternions are expressed in.
    pub angular_velocity: Vector3<f64>,
}

/// Seven filters [d; ρ] fed with the held ICP result, stepped every T_R.
#[derive(Debug, Clone)]
pub struct PoseFilter {
    lti: DiscreteLti<2>,
    states: [SVector<f64, 2>; 7],
    input: [f64; 7],
}

impl PoseFilter {
    /// A filter at rest at `initial` (3.23d: state [u, 0]).
    pub fn new(params: &PoseFilterParams, initial: &Isometry3<f64>) -> Self {
        let lti = DiscreteLti::<2>::low_pass([params.b0, params.b1], params.dt);
        let u = Self::to_input(initial, None);
        Self {
            lti,
            states: u.map(|v| SVector::<f64, 2>::new(v, 0.0)),
            input: u,
        }
    }

    /// [d; w x y z], the quaternion in the hemisphere of `reference` so the filter never
    /// averages q and -q.
    fn to_input(pose: &Isometry3<f64>, reference: Option<&[f64; 7]>) -> [f64; 7] {
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        let mut v = [t.x, t.y, t.z, q.w, q.i, q.j, q.k];
        if let Some(r) = reference {
            let dot: f64 = (3..7).map(|i| v[i] * r[i]).sum();
            if dot < 0.0 {
                for x in &mut v[3..] {
                    *x = -*x;
                }
            }
        }
        v
    }

    /// A new ICP result: held as the input until the next one.
    pub fn set_input(&mut self, pose: &Isometry3<f64>) {
        let state_q: [f64; 7] = std::array::from_fn(|i| self.states[i][0]);
        self.input = Self::to_input(pose, Some(&state_q));
    }

    /// One step of T_R (3.26a). Allocates nothing.
    pub fn step(&mut self) {
        for i in 0..7 {
            self.states[i] = self.lti.step(&self.states[i], self.input[i]);
        }
    }

    /// The current output (3.24)-(3.25).
    pub fn output(&self) -> FilteredPose {
        let x = |i: usize| self.states[i][0];
        let xd = |i: usize| self.states[i][1];
        let q = Vector4::new(x(3), x(4), x(5), x(6));
        let qd = Vector4::new(xd(3), xd(4), xd(5), xd(6));
        let norm = q.norm();
        let rho = q / norm; // (3.24c)
        let rho_dot = qd / norm - q * (q.dot(&qd) / norm.powi(3)); // (3.24d)
        let rho_q = Quaternion::new(rho[0], rho[1], rho[2], rho[3]);
        let rho_dot_q = Quaternion::new(rho_dot[0], rho_dot[1], rho_dot[2], rho_dot[3]);
        let omega = (rho_dot_q * rho_q.conjugate()).vector() * 2.0; // (3.25c)
        FilteredPose {
            pose: Isometry3::from_parts(
                Translation3::new(x(0), x(1), x(2)),
                UnitQuaternion::from_quaternion(rho_q),
            ),
            velocity: Vector3::new(xd(0), xd(1), xd(2)),
            angular_velocity: Vector3::new(omega[0], omega[1], omega[2]),
        }
    }
}
