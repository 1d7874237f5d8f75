//! Twists [ω; v] (rotation first) and the small-transform charts of the calibration, and
//! the adjoint.

use nalgebra::{DVector, Isometry3, Matrix3, Matrix6, Point3, Vector3, Vector6};
use scanservo_icp::Registration;

/// The twist `[ω; v]` of an error transform, as the calibration stores it.
pub fn twist_of(e: &Isometry3<f64>) -> [f64; 6] {
    let w = e.rotation.scaled_axis();
    let v = e.translation.vector;
    [w.x, w.y, w.z, v.x, v.y, v.z]
}

/// The error transform of a stored twist.
pub fn transform_of(t: &[f64; 6]) -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(t[3], t[4], t[5]),
        Vector3::new(t[0], t[1], t[2]),
    )
}

/// The skew matrix [a]× with [a]× b = a × b.
pub(super) fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// The adjoint of `t` on twists [ω; v]: [R ω; p × R ω + R v].
pub(super) fn adjoint(t: &Isometry3<f64>) -> Matrix6<f64> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let p = skew(&t.translation.vector) * r;
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(3, 0).copy_from(&p);
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    ad
}

/// The twist [ω; v] of a small transform (first order: `p ↦ p + ω × p + v`).
pub(super) fn log_small(t: &Isometry3<f64>) -> Vector6<f64> {
    let w = t.rotation.scaled_axis();
    let v = t.translation.vector;
    Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

/// A covariance of a left twist in the chart about `centroid` (rotation about it, the
/// patch's own translation) as one about the origin: Σ_o = M Σ_c Mᵀ, M = [1 0; [c]× 1],
/// the inverse of the map in [`information_at_origin`].
pub(super) fn covariance_at_origin(sigma: &Matrix6<f64>, centroid: &Point3<f64>) -> Matrix6<f64> {
    let mut m = Matrix6::identity();
    m.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&skew(&centroid.coords));
    m * sigma * m.transpose()
}

/// The registration's information about a left correction of its transform, as a twist
/// about the origin: the ICP's chart turns about the centroid c, `v = t + c × ω`.
pub(super) fn information_at_origin(reg: &Registration, sigma: f64) -> Matrix6<f64> {
    let mut m_inv = Matrix6::identity();
    m_inv
        .fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-skew(&reg.centroid.coords)));
    m_inv.transpose() * reg.normal_matrix * m_inv / (sigma * sigma)
}

/// `out` = θ ⊖ θ₀: per twist the right difference log(E₀⁻¹ E) (first order).
pub(super) fn difference(
    errors: &[Isometry3<f64>],
    from: &[Isometry3<f64>],
    out: &mut DVector<f64>,
) {
    for (i, (e, e0)) in errors.iter().zip(from).enumerate() {
        out.fixed_rows_mut::<6>(6 * i)
            .copy_from(&log_small(&(e0.inverse() * e)));
    }
}

/// The small transform of a twist [ω; v] (the inverse of [`log_small`] to first order).
pub(super) fn exp_small(d: &Vector6<f64>) -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(d[3], d[4], d[5]),
        Vector3::new(d[0], d[1], d[2]),
    )
}
