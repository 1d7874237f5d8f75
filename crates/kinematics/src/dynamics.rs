//! Rigid-body dynamics of the chain, written by hand in 3D-vector form:
//! recursive Newton-Euler ([`rnea`]), gravity and nonlinear effects, the composite rigid
//! body algorithm ([`crba`]) and forward dynamics (CRBA + LDLᵀ).
//!
//! The equation of motion is (2.24): `M(q) q̈ + C(q, q̇) q̇ + g(q) = τ`.
//! [`rnea`], [`gravity`] and [`nonlinear_effects`] work in body coordinates (every quantity
//! of body `i` in its own axes, moments about its origin). The mass matrix, and the bias
//! forces where they are needed together with it ([`forward_dynamics`],
//! [`Kinematics::crba_and_nle`]), work in base coordinates about the base origin: every body's
//! inertia is moved there once and shared by both.

use nalgebra::{DVector, Vector3};

use crate::data::Data;
use crate::error::{KinematicsError, Result};
use crate::forward_pass::forward_pass;
use crate::kinematics::{Kinematics, check, check_data, compose_base_poses, joint_transforms};
use crate::model::{JointType, Model};

/// Body forces from the forward pass and the backward pass; torques into `out`.
#[inline(always)]
fn backward_pass(model: &Model, data: &mut Data, out: &mut DVector<f64>) {
    let n = model.nq();
    let (bodies, joints, poses) = (
        &model.body_origin[..n],
        &model.joints[..n],
        &data.iso_parent_body[..n],
    );
    let (omega, omega_dot, acc) = (&data.omega[..n], &data.omega_dot[..n], &data.acc[..n]);
    let (force, moment, out) = (
        &mut data.force[..n],
        &mut data.moment[..n],
        &mut out.as_mut_slice()[..n],
    );
    for i in 0..n {
        let b = &bodies[i];
        let (w, wd, a) = (omega[i], omega_dot[i], acc[i]);
        force[i] = a * b.mass + wd.cross(&b.h) + w.cross(&w.cross(&b.h));
        moment[i] = b.inertia * wd + w.cross(&(b.inertia * w)) + b.h.cross(&a);
    }
    for i in (0..n).rev() {
        let s = joints[i].axis;
        out[i] = match joints[i].kind {
            JointType::Revolute => s.dot(&moment[i]),
            JointType::Prismatic => s.dot(&force[i]),
        };
        if i > 0 {
            let iso = &poses[i];
            let f = iso.rotation * force[i];
            let m = iso.rotation * moment[i] + iso.translation.vector.cross(&f);
            force[i - 1] += f;
            moment[i - 1] += m;
        }
    }
}

/// Inverse dynamics by recursive Newton-Euler: `τ = M(q) a + C(q, v) v + g(q)` into
/// `data.tau` (length nq). `q`, `v`, `a` have length nq. Allocates nothing.
pub fn rnea<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    v: &[f64],
    a: &[f64],
) -> Result<&'d DVector<f64>> {
    check(model, data, "q", q)?;
    check(model, data, "v", v)?;
    check(model, data, "a", a)?;
    joint_transforms(model, data, q);
    forward_pass(model, data, Some(v), Some(a), true, model.nq());
    let mut tau = std::mem::take(&mut data.tau);
    backward_pass(model, data, &mut tau);
    for ((t, b), a) in tau.iter_mut().zip(&model.armature).zip(a) {
        *t += b * a;
    }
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
pub fn nonlinear_effects<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    v: &[f64],
) -> Result<&'d DVector<f64>> {
    check(model, data, "q", q)?;
    check(model, data, "v", v)?;
    joint_transforms(model, data, q);
    Ok(nle_from_joint_transforms(model, data, v))
}

/// `C(q, v) v + g(q)` into `data.nle` by body-frame Newton-Euler, from the joint transforms
/// already in `data`.
fn nle_from_joint_transforms<'d>(model: &Model, data: &'d mut Data, v: &[f64]) -> &'d DVector<f64> {
    forward_pass(model, data, Some(v), None, true, model.nq());
    let mut nle = std::mem::take(&mut data.nle);
    backward_pass(model, data, &mut nle);
    data.nle = nle;
    &data.nle
}

/// Joint-space mass matrix by the composite rigid body algorithm into `data.mass_matrix`
/// (nq x nq, both triangles filled). Allocates nothing.
pub fn crba<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
) -> Result<&'d nalgebra::DMatrix<f64>> {
    check(model, data, "q", q)?;
    joint_transforms(model, data, q);
    compose_base_poses(data, model.nq());
    crba_from_base_poses(model, data);
    Ok(&data.mass_matrix)
}

impl<'a> Kinematics<'a> {
    /// [`crba`] of this configuration (its body poses are reused), into
    /// `data().mass_matrix`. Allocates nothing.
    pub fn crba(&mut self) -> Result<&nalgebra::DMatrix<f64>> {
        let (model, data) = self.parts();
        check_data(model, data)?;
        crba_from_base_poses(model, data);
        Ok(&data.mass_matrix)
    }

    /// [`nonlinear_effects`] of this configuration at joint velocities `v` (its joint
    /// transforms are reused), into `data().nle`. Allocates nothing.
    pub fn nonlinear_effects(&mut self, v: &[f64]) -> Result<&DVector<f64>> {
        let (model, data) = self.parts();
        check(model, data, "v", v)?;
        Ok(nle_from_joint_transforms(model, data, v))
    }

    /// [`Kinematics::crba`] and [`Kinematics::nonlinear_effects`] together into
    /// `data().mass_matrix` and `data().nle`: both from the body inertias moved to the base
    /// once (cheaper than the two calls; equal to them to rounding). Allocates nothing.
    pub fn crba_and_nle(&mut self, v: &[f64]) -> Result<()> {
        let (model, data) = self.parts();
        check(model, data, "v", v)?;
        match model.nq() {
            7 => mass_matrix_and_bias_sized(model, data, v, 7),
            6 => mass_matrix_and_bias_sized(model, data, v, 6),
            n => mass_matrix_and_bias_sized(model, data, v, n),
        }
        Ok(())
    }

    /// [`rk4_step`] from this configuration: its first stage reuses the joint transforms
    /// and body poses (a plant that needs the real poses every step anyway saves one
    /// seventh of the joint transforms); bit-identical to [`rk4_step`]. `q` must be the
    /// configuration of this FK (an error otherwise). Afterwards `data` holds other poses,
    /// so the `Kinematics` is used up and hands the `Data` back.
    pub fn rk4_step(
        self,
        q: &mut [f64],
        v: &mut [f64],
        tau: &[f64],
        h: f64,
    ) -> Result<&'a mut Data> {
        let (model, data) = self.into_parts();
        if q != data.q_fk.as_slice() {
            return Err(KinematicsError::NotTheFkConfiguration { what: "rk4_step" });
        }
        rk4(model, data, q, v, tau, h, true)?;
        Ok(data)
    }
}

/// Mass matrix and bias forces sharing the body inertias moved to the base once. Needs
/// `data.iso_base_body`.
#[inline(always)]
fn mass_matrix_and_bias_sized(model: &Model, data: &mut Data, v: &[f64], n: usize) {
    body_inertias_in_base(model, data, n);
    let mut nle = std::mem::take(&mut data.nle);
    bias_forces_in_base(model, data, v, nle.as_mut_slice(), n);
    data.nle = nle;
    composite_inertias(data, n);
    mass_matrix_from_composites(model, data, n);
}

/// CRBA in base coordinates: every body's inertia is moved once to the base origin, the
/// composite inertias are then plain sums from the tip, and `M_ji = S_jᵀ F_i` is a 6D dot
/// product per pair (no transform is carried down the chain). Needs `data.iso_base_body`.
fn crba_from_base_poses(model: &Model, data: &mut Data) {
    // A constant size for the common arm lets the compiler unroll and drop bounds checks.
    match model.nq() {
        7 => crba_sized(model, data, 7),
        6 => crba_sized(model, data, 6),
        n => crba_sized(model, data, n),
    }
}

#[inline(always)]
fn crba_sized(model: &Model, data: &mut Data, n: usize) {
    body_inertias_in_base(model, data, n);
    composite_inertias(data, n);
    mass_matrix_from_composites(model, data, n);
}

/// Every body's inertia moved once to the base origin, in base axes, into `data.comp_*`
/// (mass, first moment `h = m c`, rotational inertia about the base origin), and the joint
/// motion axes S_j in the base, about the base origin: angular part into `data.omega`,
/// linear part into `data.acc`: (a, o × a) for a revolute joint through o, (0, a) for a
/// prismatic one. Needs `data.iso_base_body`.
#[inline(always)]
fn body_inertias_in_base(model: &Model, data: &mut Data, n: usize) {
    let (bodies, joints) = (&model.body_origin[..n], &model.joints[..n]);
    let poses = &data.iso_base_body[..n];
    let (comp_mass, comp_h, comp_inertia) = (
        &mut data.comp_mass[..n],
        &mut data.comp_h[..n],
        &mut data.comp_inertia[..n],
    );
    let (ang, lin) = (&mut data.omega[..n], &mut data.acc[..n]);
    for i in 0..n {
        let b = &bodies[i];
        let (r, p) = (poses[i].rotation.matrix(), poses[i].translation.vector);
        let h = r * b.h;
        // I_base = R I Rᵀ - (p hᵀ + h pᵀ - 2 (h·p) 1) + m (|p|² 1 - p pᵀ), symmetric: the
        // six distinct entries only.
        let r_i = r * b.inertia;
        let diag = 2.0 * h.dot(&p) + b.mass * p.norm_squared();
        let mut inertia = nalgebra::Matrix3::zeros();
        for (a, c) in [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)] {
            let rir = r_i[(a, 0)] * r[(c, 0)] + r_i[(a, 1)] * r[(c, 1)] + r_i[(a, 2)] * r[(c, 2)];
            let value = rir - (p[a] * h[c] + h[a] * p[c]) - b.mass * p[a] * p[c]
                + if a == c { diag } else { 0.0 };
            inertia[(a, c)] = value;
            inertia[(c, a)] = value;
        }
        comp_mass[i] = b.mass;
        comp_h[i] = h + p * b.mass;
        comp_inertia[i] = inertia;
        let a = poses[i].rotation * joints[i].axis;
        (ang[i], lin[i]) = match joints[i].kind {
            JointType::Revolute => (a, p.cross(&a)),
            JointType::Prismatic => (Vector3::zeros(), a),
        };
    }
}

/// Composite inertias: with every body's inertia about the same point in the same axes
/// (from [`body_inertias_in_base`]), plain sums from the tip, in place.
#[inline(always)]
fn composite_inertias(data: &mut Data, n: usize) {
    let (comp_mass, comp_h, comp_inertia) = (
        &mut data.comp_mass[..n],
        &mut data.comp_h[..n],
        &mut data.comp_inertia[..n],
    );
    for i in (0..n.saturating_sub(1)).rev() {
        comp_mass[i] += comp_mass[i + 1];
        comp_h[i] += comp_h[i + 1];
        comp_inertia[i] += comp_inertia[i + 1];
    }
}

/// `M_ji = S_jᵀ F_i`, a 6D dot product per pair, from the composite inertias and the axes
/// of [`body_inertias_in_base`] (no transform is carried down the chain).
#[inline(always)]
fn mass_matrix_from_composites(model: &Model, data: &mut Data, n: usize) {
    let (comp_mass, comp_h, comp_inertia) = (
        &data.comp_mass[..n],
        &data.comp_h[..n],
        &data.comp_inertia[..n],
    );
    let (ang, lin) = (&data.omega[..n], &data.acc[..n]);
    let mm = &mut data.mass_matrix.as_mut_slice()[..n * n];
    for i in 0..n {
        // Momentum F_i = I_c S_i of composite i for a unit rate of joint i, about the base origin.
        let (m, h) = (comp_mass[i], comp_h[i]);
        let f = lin[i] * m + ang[i].cross(&h);
        let nm = comp_inertia[i] * ang[i] + h.cross(&lin[i]);
        for j in 0..=i {
            let mji = ang[j].dot(&nm) + lin[j].dot(&f);
            mm[j + i * n] = mji;
            mm[i + j * n] = mji;
        }
        // The drive's rotor inertia (zero unless set: then bit-identical).
        mm[i + i * n] += model.armature[i];
    }
}

/// Nonlinear effects `C(q, v) v + g(q)` into `out` by Newton-Euler in base coordinates
/// (Featherstone's spatial form, every quantity about the base origin in base axes), on the
/// per-body inertias and axes of [`body_inertias_in_base`]: no rotation per body, and the
/// inertias the mass matrix needs anyway are moved to the base only once.
///
/// Forward, with q̈ = 0: `v_i = v_{i-1} + S_i q̇_i`, `a_i = a_{i-1} + v_i ×ₘ S_i q̇_i` from
/// `a_0 = (0, -g)`; body force `f_i = I_i a_i + v_i ×_f I_i v_i`; backward: `τ_i = S_iᵀ Σ_{j≥i} f_j`.
/// The spatial inertia acts on a motion (ω, v) as `(I_o ω + h × v, m v + ω × h)`.
#[inline(always)]
fn bias_forces_in_base(model: &Model, data: &mut Data, v: &[f64], out: &mut [f64], n: usize) {
    let (comp_mass, comp_h, comp_inertia) = (
        &data.comp_mass[..n],
        &data.comp_h[..n],
        &data.comp_inertia[..n],
    );
    let (ang, lin) = (&data.omega[..n], &data.acc[..n]);
    let (force, moment) = (&mut data.force[..n], &mut data.moment[..n]);
    let (v, out) = (&v[..n], &mut out[..n]);
    let (mut w, mut vl) = (Vector3::zeros(), Vector3::zeros());
    let (mut aw, mut al) = (Vector3::zeros(), -model.gravity);
    for i in 0..n {
        let (ja, jl) = (ang[i] * v[i], lin[i] * v[i]);
        w += ja;
        vl += jl;
        aw += w.cross(&ja);
        al += w.cross(&jl) + vl.cross(&ja);
        let (m, h, inertia) = (comp_mass[i], comp_h[i], &comp_inertia[i]);
        let (n_a, f_a) = (inertia * aw + h.cross(&al), al * m + aw.cross(&h));
        let (n_v, f_v) = (inertia * w + h.cross(&vl), vl * m + w.cross(&h));
        moment[i] = n_a + w.cross(&n_v) + vl.cross(&f_v);
        force[i] = f_a + w.cross(&f_v);
    }
    let (mut nn, mut ff) = (Vector3::zeros(), Vector3::zeros());
    for i in (0..n).rev() {
        nn += moment[i];
        ff += force[i];
        out[i] = ang[i].dot(&nn) + lin[i].dot(&ff);
    }
}

/// Forward dynamics `q̈ = M(q)⁻¹ (τ - C(q, v) v - g(q))` into `data.qdd`, by CRBA,
/// nonlinear effects and an in-place LDLᵀ solve. Also leaves `data.mass_matrix` and
/// `data.nle` current. Allocates nothing.
pub fn forward_dynamics<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
) -> Result<&'d DVector<f64>> {
    check(model, data, "q", q)?;
    check(model, data, "v", v)?;
    check(model, data, "tau", tau)?;
    // The whole chain with the size as a constant for the common arms (the plant calls this
    // four times per RK4 step): unrolled loops, no bounds checks.
    forward_dynamics_unchecked(model, data, q, v, tau, false)?;
    Ok(&data.qdd)
}

/// Forward dynamics into `data.qdd` without the size checks; with `after_fk` the joint
/// transforms and body poses of a [`crate::forward_kinematics`] at `q` are reused.
fn forward_dynamics_unchecked(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
    after_fk: bool,
) -> Result<()> {
    let solved = match model.nq() {
        7 => forward_dynamics_sized(model, data, q, v, tau, 7, after_fk),
        6 => forward_dynamics_sized(model, data, q, v, tau, 6, after_fk),
        n => forward_dynamics_sized(model, data, q, v, tau, n, after_fk),
    };
    if solved {
        Ok(())
    } else {
        Err(KinematicsError::SingularMassMatrix)
    }
}

#[inline(always)]
fn forward_dynamics_sized(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
    n: usize,
    after_fk: bool,
) -> bool {
    if !after_fk {
        joint_transforms(model, data, &q[..n]);
        compose_base_poses(data, n);
    }
    mass_matrix_and_bias_sized(model, data, v, n);
    let (m, chol, rhs) = (
        &data.mass_matrix.as_slice()[..n * n],
        &mut data.chol.as_mut_slice()[..n * n],
        &mut data.rhs.as_mut_slice()[..n],
    );
    chol.copy_from_slice(m);
    for i in 0..n {
        rhs[i] = tau[i] - data.nle[i];
    }
    if !ldlt_sized(chol, rhs, n) {
        return false;
    }
    data.qdd.as_mut_slice()[..n].copy_from_slice(rhs);
    true
}

/// One classical Runge-Kutta (RK4) step of length `h` of the free motion
/// `q̈ = M(q)⁻¹ (τ - C(q, q̇) q̇ - g(q))` with the torque held, in place on `q` and `v`
/// (four [`forward_dynamics`]). Allocates nothing; on an error `q` and `v` are unchanged.
pub fn rk4_step(
    model: &Model,
    data: &mut Data,
    q: &mut [f64],
    v: &mut [f64],
    tau: &[f64],
    h: f64,
) -> Result<()> {
    rk4(model, data, q, v, tau, h, false)
}

fn rk4(
    model: &Model,
    data: &mut Data,
    q: &mut [f64],
    v: &mut [f64],
    tau: &[f64],
    h: f64,
    after_fk: bool,
) -> Result<()> {
    check(model, data, "q", q)?;
    check(model, data, "v", v)?;
    check(model, data, "tau", tau)?;
    let mut buf = std::mem::take(&mut data.rk4);
    let result = rk4_stages(model, data, &mut buf, q, v, tau, h, after_fk);
    data.rk4 = buf;
    result
}

/// The stages in `buf` (`data.rk4`, 8 nq long: [`Data::new`] sizes it from the same joint
/// count that [`check`] compares, so the splits below always fit).
// The stage buffers are split borrows of `data.rk4` taken out of `data`: a struct for them
// would only rename the same eight arguments.
#[allow(clippy::too_many_arguments)]
fn rk4_stages(
    model: &Model,
    data: &mut Data,
    buf: &mut [f64],
    q: &mut [f64],
    v: &mut [f64],
    tau: &[f64],
    h: f64,
    after_fk: bool,
) -> Result<()> {
    let n = model.nq();
    let (qs, rest) = buf.split_at_mut(n);
    let (a1, rest) = rest.split_at_mut(n);
    let (a2, rest) = rest.split_at_mut(n);
    let (a3, rest) = rest.split_at_mut(n);
    let (a4, rest) = rest.split_at_mut(n);
    let (v2, rest) = rest.split_at_mut(n);
    let (v3, v4) = rest.split_at_mut(n);
    let accel =
        |qs: &[f64], vs: &[f64], out: &mut [f64], data: &mut Data, after_fk: bool| -> Result<()> {
            forward_dynamics_unchecked(model, data, qs, vs, tau, after_fk)?;
            out.copy_from_slice(&data.qdd.as_slice()[..n]);
            Ok(())
        };
    accel(q, v, a1, data, after_fk)?;
    for i in 0..n {
        (qs[i], v2[i]) = (q[i] + v[i] * (h / 2.0), v[i] + a1[i] * (h / 2.0));
    }
    accel(qs, v2, a2, data, false)?;
    for i in 0..n {
        (qs[i], v3[i]) = (q[i] + v2[i] * (h / 2.0), v[i] + a2[i] * (h / 2.0));
    }
    accel(qs, v3, a3, data, false)?;
    for i in 0..n {
        (qs[i], v4[i]) = (q[i] + v3[i] * h, v[i] + a3[i] * h);
    }
    accel(qs, v4, a4, data, false)?;
    for i in 0..n {
        q[i] += h / 6.0 * (v[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]);
        v[i] += h / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
    }
    Ok(())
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
///
/// On a column-major `n x n` slice; inlined into each call site so that a constant `n`
/// specialises it.
#[inline(always)]
fn ldlt_sized(a: &mut [f64], b: &mut [f64], n: usize) -> bool {
    let (a, b) = (&mut a[..n * n], &mut b[..n]);
    for j in 0..n {
        let d = a[j + j * n];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let inv = 1.0 / d;
        // a[i, j] (i > j) holds d l_ij here: the trailing update uses it before the scaling.
        for k in j + 1..n {
            let f = a[k + j * n] * inv;
            for i in k..n {
                a[i + k * n] -= a[i + j * n] * f;
            }
        }
        for i in j + 1..n {
            a[i + j * n] *= inv;
        }
    }
    // L z = b, column by column; then D y = z; then Lᵀ x = y (row i of Lᵀ is column i of L).
    for j in 0..n {
        let z = b[j];
        for i in j + 1..n {
            b[i] -= a[i + j * n] * z;
        }
    }
    for j in 0..n {
        b[j] /= a[j + j * n];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k + i * n] * b[k];
        }
        b[i] = s;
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

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DVector};

    use super::ldlt_sized;

    fn solve(a: &mut DMatrix<f64>, b: &mut DVector<f64>) -> bool {
        let n = a.nrows();
        assert!(a.ncols() == n && b.len() == n);
        ldlt_sized(a.as_mut_slice(), b.as_mut_slice(), n)
    }

    #[test]
    fn ldlt_rejects_indefinite_matrices() {
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        let mut b = DVector::from_column_slice(&[1.0, 1.0]);
        assert!(!solve(&mut a, &mut b));
    }

    #[test]
    fn ldlt_solves_a_known_system() {
        // A = L Lᵀ with a known L; x known, b = A x.
        #[rustfmt::skip]
        let l = DMatrix::from_row_slice(4, 4, &[
            2.0, 0.0, 0.0, 0.0,
            0.5, 1.5, 0.0, 0.0,
            -1.0, 0.25, 3.0, 0.0,
            0.3, -0.7, 0.2, 0.9,
        ]);
        let a0 = &l * l.transpose();
        let x = DVector::from_column_slice(&[1.0, -2.0, 0.5, 3.0]);
        let mut a = a0.clone();
        let mut b = &a0 * &x;
        assert!(solve(&mut a, &mut b));
        assert!((b - x).amax() < 1e-13);
        // L D Lᵀ from the overwritten matrix reproduces A.
        let d = DMatrix::from_diagonal(&a.diagonal());
        let unit_l = a.lower_triangle() - &d + DMatrix::identity(4, 4);
        assert!((&unit_l * d * unit_l.transpose() - a0).amax() < 1e-12);
    }
}
