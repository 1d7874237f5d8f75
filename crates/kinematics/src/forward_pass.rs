//! The forward pass of the Newton-Euler recursion, shared by the dynamics (RNEA) and the
//! kinematics (a point's bias acceleration J̇ q̇).

use nalgebra::Vector3;

use crate::data::Data;
use crate::model::{JointType, Model};

/// Forward pass of RNEA over bodies `0..count`: angular velocity, angular acceleration and
/// linear acceleration of each body origin (`data.omega`, `omega_dot`, `acc`), in body
/// coordinates. `v` / `a` of `None` mean zero; `with_gravity` adds the base acceleration
/// `-g` (gravity as a fictitious upward acceleration). Needs `data.iso_parent_body`.
#[inline(always)]
pub(crate) fn forward_pass(
    model: &Model,
    data: &mut Data,
    v: Option<&[f64]>,
    a: Option<&[f64]>,
    with_gravity: bool,
    count: usize,
) {
    let (joints, poses) = (&model.joints[..count], &data.iso_parent_body[..count]);
    let (omega, omega_dot, acc) = (
        &mut data.omega[..count],
        &mut data.omega_dot[..count],
        &mut data.acc[..count],
    );
    let (v, a) = (v.map(|v| &v[..count]), a.map(|a| &a[..count]));
    let mut w_p = Vector3::zeros();
    let mut wd_p = Vector3::zeros();
    let mut a_p = if with_gravity {
        -model.gravity
    } else {
        Vector3::zeros()
    };
    for i in 0..count {
        let joint = &joints[i];
        let iso = &poses[i];
        let p = iso.translation.vector;
        let rot = iso.rotation.matrix();
        let a_lin = rot.tr_mul(&(a_p + wd_p.cross(&p) + w_p.cross(&w_p.cross(&p))));
        let w_in = rot.tr_mul(&w_p);
        let wd_in = rot.tr_mul(&wd_p);
        let s = joint.axis;
        let qd = v.map_or(0.0, |v| v[i]);
        let qdd = a.map_or(0.0, |a| a[i]);
        let (w, wd, acc_i) = match joint.kind {
            JointType::Revolute => (
                w_in + s * qd,
                wd_in + s * qdd + w_in.cross(&(s * qd)),
                a_lin,
            ),
            JointType::Prismatic => (w_in, wd_in, a_lin + w_in.cross(&(s * qd)) * 2.0 + s * qdd),
        };
        omega[i] = w;
        omega_dot[i] = wd;
        acc[i] = acc_i;
        (w_p, wd_p, a_p) = (w, wd, acc_i);
    }
}
