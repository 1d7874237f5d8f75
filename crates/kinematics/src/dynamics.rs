//! Rigid-body dynamics of the chain, written by hand in 3D-vector form:
//! recursive Newton-Euler ([`rnea`]), gravity and nonlinear effects, the composite rigid
//! body algorithm ([`crba`]) and forward dynamics (CRBA + LDLᵀ).
//!
//! The equation of motion is (2.24): `M(q) q̈ + C(q, q̇) q̇ + g(q) = τ`.
//! Every quantity of body `i` is in body `i`'s coordinates; moments are about its origin.

use nalgebra::{DVector, Vector3};

use crate::data::Data;
use crate::error::{KinematicsError, Result};
use crate::kinematics::{check, joint_transforms};
use crate::model::{JointType, Model};

/// Forward pass of RNEA over bodies `0..count`: angular velocity, angular acceleration and
/// linear acceleration of each body origin (`data.omega`, `omega_dot`, `acc`), in body
/// coordinates. `v` / `a` of `None` mean zero; `with_gravity` adds the base acceleration
/// `-g` (gravity as a fictitious upward acceleration). Needs `data.iso_parent_body`.
#[inline]
pub(crate) fn forward_pass(model: &Model, data: &mut Data, v: Option<&[f64]>, a: Option<&[f64]>, with_gravity: bool, count: usize) {
    let mut w_p = Vector3::zeros();
    let mut wd_p = Vector3::zeros();
    let mut a_p = if with_gravity { -model.gravity } else { Vector3::zeros() };
    for i in 0..count {
        let joint = &model.joints[i];
        let iso = &data.iso_parent_body[i];
        let p = iso.translation.vector;
        let rot = iso.rotation.matrix();
        let a_lin = rot.tr_mul(&(a_p + wd_p.cross(&p) + w_p.cross(&w_p.cross(&p))));
        let w_in = rot.tr_mul(&w_p);
        let wd_in = rot.tr_mul(&wd_p);
        let s = joint.axis;
        let qd = v.map_or(0.0, |v| v[i]);
        let qdd = a.map_or(0.0, |a| a[i]);
        let (w, wd, acc) = match joint.kind {
            JointType::Revolute => (w_in + s * qd, wd_in + s * qdd + w_in.cross(&(s * qd)), a_lin),
            JointType::Prismatic => (w_in, wd_in, a_lin + w_in.cross(&(s * qd)) * 2.0 + s * qdd),
        };
        data.omega[i] = w;
        data.omega_dot[i] = wd;
        data.acc[i] = acc;
        (w_p, wd_p, a_p) = (w, wd, acc);
    }
}

/// Body forces from the forward pass and the backward pass; torques into `out`.
#[inline]
fn backward_pass(model: &Model, data: &mut Data, out: &mut DVector<f64>) {
    let n = model.nq();
    for i in 0..n {
        let b = &model.body_origin[i];
        let (w, wd, acc) = (data.omega[i], data.omega_dot[i], data.acc[i]);
        data.force[i] = acc * b.mass + wd.cross(&b.h) + w.cross(&w.cross(&b.h));
        data.moment[i] = b.inertia * wd + w.cross(&(b.inertia * w)) + b.h.cross(&acc);
    }
    for i in (0..n).rev() {
        let s = model.joints[i].axis;
        out[i] = match model.joints[i].kind {
            JointType::Revolute => s.dot(&data.moment[i]),
            JointType::Prismatic => s.dot(&data.force[i]),
        };
        if i > 0 {
            let iso = &data.iso_parent_body[i];
            let f = iso.rotation * data.force[i];
            let m = iso.rotation * data.moment[i] + iso.translation.vector.cross(&f);
            data.force[i - 1] += f;
            data.moment[i - 1] += m;
        }
    }
}

/// Inverse dynamics by recursive Newton-Euler: `τ = M(q) a + C(q, v) v + g(q)` into
/// `data.tau` (length nq). `q`, `v`, `a` have length nq. Allocates nothing.
pub fn rnea<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<&'d DVector<f64>> {
    check(model, data, "q", q)?;
    check(model, data, "v", v)?;
    check(model, data, "a", a)?;
    joint_transforms(model, data, q);
    forward_pass(model, data, Some(v), Some(a), true, model.nq());
    let mut tau = std::mem::take(&mut data.tau);
    backward_pass(model, data, &mut tau);
    data.tau = tau;
    Ok(&data.tau)
}

/// Gravity torques `g(q)` into `data.g`. Allocates nothing.
pub fn gravity<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DVector<f64>> {
    check(model, data, "q", q)?;
    joint_transforms(model, data, q);
    forward_pass(model, data, None, None, true, model.nq());
    let mut g = std::mem::take(&mut data.g);
    backward_pass(model, data, &mut g);
    data.g = g;
    Ok(&data.g)
}

/// Nonlinear effects `C(q, v) v + g(q)` into `data.nle`. Allocates nothing.
pub fn nonlinear_effects<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64]) -> Result<&'d DVector<f64>> {
    check(model, data, "q", q)?;
    check(model, data, "v", v)?;
    joint_transforms(model, data, q);
    forward_pass(model, data, Some(v), None, true, model.nq());
    let mut nle = std::mem::take(&mut data.nle);
    backward_pass(model, data, &mut nle);
    data.nle = nle;
    Ok(&data.nle)
}

/// Joint-space mass matrix by the composite rigid body algorithm into `data.mass_matrix`
/// (nq x nq, both triangles filled). Allocates nothing.
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d nalgebra::DMatrix<f64>> {
    check(model, data, "q", q)?;
    joint_transforms(model, data, q);
    compose_base_poses(model, data);
    crba_from_base_poses(model, data);
    Ok(&data.mass_matrix)
}

/// [`crba`] at the configuration of the last [`crate::forward_kinematics`] (its body poses
/// are reused). Allocates nothing.
pub fn crba_after_fk<'d>(model: &Model, data: &'d mut Data) -> Result<&'d nalgebra::DMatrix<f64>> {
    if data.tau.len() != model.nq() {
        return Err(KinematicsError::SizeMismatch { what: "data (made for another model)".into(), got: data.tau.len(), expected: model.nq() });
    }
    crba_from_base_poses(model, data);
    Ok(&data.mass_matrix)
}

/// [`nonlinear_effects`] at the configuration of the last [`crate::forward_kinematics`] (its
/// joint transforms are reused). Allocates nothing.
pub fn nonlinear_effects_after_fk<'d>(model: &Model, data: &'d mut Data, v: &[f64]) -> Result<&'d DVector<f64>> {
    check(model, data, "v", v)?;
    forward_pass(model, data, Some(v), None, true, model.nq());
    let mut nle = std::mem::take(&mut data.nle);
    backward_pass(model, data, &mut nle);
    data.nle = nle;
    Ok(&data.nle)
}

/// `data.iso_base_body` from `data.iso_parent_body`.
#[inline]
fn compose_base_poses(model: &Model, data: &mut Data) {
    for i in 0..model.nq() {
        data.iso_base_body[i] = if i == 0 { data.iso_parent_body[0] } else { data.iso_base_body[i - 1] * data.iso_parent_body[i] };
    }
}

/// CRBA in base coordinates: every body's inertia is moved once to the base origin, the
/// composite inertias are then plain sums from the tip, and `M_ji = S_jᵀ F_i` is a 6D dot
/// product per pair (no transform is carried down the chain). Needs `data.iso_base_body`.
fn crba_from_base_poses(model: &Model, data: &mut Data) {
    let n = model.nq();
    for i in (0..n).rev() {
        let b = &model.body_origin[i];
        let iso = &data.iso_base_body[i];
        let (r, p) = (iso.rotation.matrix(), iso.translation.vector);
        let h = r * b.h;
        // I_base = R I Rᵀ - (p hᵀ + h pᵀ - 2 (h·p) 1) + m (|p|² 1 - p pᵀ)
        let mut inertia = r * b.inertia * r.transpose() - (p * h.transpose() + h * p.transpose()) - p * p.transpose() * b.mass;
        let diag = 2.0 * h.dot(&p) + b.mass * p.norm_squared();
        inertia[(0, 0)] += diag;
        inertia[(1, 1)] += diag;
        inertia[(2, 2)] += diag;
        let (mut m, mut hc) = (b.mass, h + p * b.mass);
        if i + 1 < n {
            m += data.comp_mass[i + 1];
            hc += data.comp_h[i + 1];
            inertia += data.comp_inertia[i + 1];
        }
        data.comp_mass[i] = m;
        data.comp_h[i] = hc;
        data.comp_inertia[i] = inertia;
    }
    // Joint motion axes S_j in the base, about the base origin: angular part (data.omega) and
    // linear part (data.acc): (a, o × a) for a revolute joint through o, (0, a) for a
    // prismatic one.
    for i in 0..n {
        let iso = &data.iso_base_body[i];
        let a = iso.rotation * model.joints[i].axis;
        (data.omega[i], data.acc[i]) = match model.joints[i].kind {
            JointType::Revolute => (a, iso.translation.vector.cross(&a)),
            JointType::Prismatic => (Vector3::zeros(), a),
        };
    }
    let mm = data.mass_matrix.as_mut_slice();
    for i in 0..n {
        let (ang, lin) = (data.omega[i], data.acc[i]);
        let (m, h, inertia) = (data.comp_mass[i], data.comp_h[i], &data.comp_inertia[i]);
        // Momentum F_i = I_c S_i of composite i for a unit rate of joint i, about the base origin.
        let f = lin * m + ang.cross(&h);
        let nm = inertia * ang + h.cross(&lin);
        for j in 0..=i {
            let mji = data.omega[j].dot(&nm) + data.acc[j].dot(&f);
            mm[j + i * n] = mji;
            mm[i + j * n] = mji;
        }
    }
}

/// Forward dynamics `q̈ = M(q)⁻¹ (τ - C(q, v) v - g(q))` into `data.qdd`, by CRBA,
/// nonlinear effects and an in-place LDLᵀ solve. Also leaves `data.mass_matrix` and
/// `data.nle` current. Allocates nothing.
pub fn forward_dynamics<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], tau: &[f64]) -> Result<&'d DVector<f64>> {
    check(model, data, "tau", tau)?;
    nonlinear_effects(model, data, q, v)?;
    compose_base_poses(model, data);
    crba_from_base_poses(model, data);
    data.chol.copy_from(&data.mass_matrix);
    for i in 0..model.nq() {
        data.rhs[i] = tau[i] - data.nle[i];
    }
    if !ldlt_solve_in_place(&mut data.chol, &mut data.rhs) {
        return Err(KinematicsError::SingularMassMatrix);
    }
    data.qdd.copy_from(&data.rhs);
    Ok(&data.qdd)
}

/// Solves `A x = b` for symmetric positive definite `A` in place by `A = L D Lᵀ`: `A`'s
/// strict lower triangle is overwritten by the unit lower triangular `L`, its diagonal by
/// `D`, `b` by `x`; the upper triangle is left alone. Returns false if `A` is not positive
/// definite or the sizes do not match. Allocates nothing.
///
/// LDLᵀ needs no square root, and the right-looking (outer-product) order keeps the chain
/// of dependent operations per column at one division and one multiply-add: for the 7 x 7
/// mass matrix it is latency, not arithmetic, that costs (about 1.7x faster than a
/// left-looking Cholesky here).
pub fn ldlt_solve_in_place(a: &mut nalgebra::DMatrix<f64>, b: &mut DVector<f64>) -> bool {
    let n = a.nrows();
    if a.ncols() != n || b.len() != n {
        return false;
    }
    let a = a.as_mut_slice(); // column-major: a[i + j n]
    let b = b.as_mut_slice();
    for j in 0..n {
        let d = a[j + j * n];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let inv = 1.0 / d;
        let (left, right) = a.split_at_mut((j + 1) * n);
        let col_j = &mut left[j * n..];
        // col_j[i > j] holds d l_ij here: the trailing update uses it before the scaling.
        for (k, col_k) in right.chunks_exact_mut(n).enumerate() {
            let k = j + 1 + k;
            let f = col_j[k] * inv;
            for (x, a_ij) in col_k[k..].iter_mut().zip(&col_j[k..]) {
                *x -= a_ij * f;
            }
        }
        for x in &mut col_j[j + 1..] {
            *x *= inv;
        }
    }
    // L z = b, column by column; then D y = z; then Lᵀ x = y (row i of Lᵀ is column i of L).
    for (j, col) in a.chunks_exact(n).enumerate() {
        let z = b[j];
        for (bi, l) in b[j + 1..].iter_mut().zip(&col[j + 1..]) {
            *bi -= l * z;
        }
    }
    for (j, col) in a.chunks_exact(n).enumerate() {
        b[j] /= col[j];
    }
    for i in (0..n).rev() {
        let col = &a[i * n..(i + 1) * n];
        b[i] -= col[i + 1..].iter().zip(&b[i + 1..]).map(|(l, x)| l * x).sum::<f64>();
    }
    true
}

/// Kinetic energy `½ vᵀ M(q) v` (J). Runs [`crba`].
pub fn kinetic_energy(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) -> Result<f64> {
    check(model, data, "v", v)?;
    crba(model, data, q)?;
    let n = model.nq();
    let mut e = 0.0;
    for i in 0..n {
        for j in 0..n {
            e += v[i] * data.mass_matrix[(i, j)] * v[j];
        }
    }
    Ok(0.5 * e)
}

/// Potential energy `-Σ mᵢ gᵀ cᵢ` of all bodies in the base (J). Runs forward kinematics.
pub fn potential_energy(model: &Model, data: &mut Data, q: &[f64]) -> Result<f64> {
    crate::kinematics::forward_kinematics(model, data, q)?;
    let mut e = 0.0;
    for (i, b) in model.inertias().iter().enumerate() {
        let c = data.iso_base_body[i] * nalgebra::Point3::from(b.com);
        e -= b.mass * model.gravity.dot(&c.coords);
    }
    Ok(e)
}
