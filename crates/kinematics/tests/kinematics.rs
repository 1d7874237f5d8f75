//! Forward kinematics against the thesis's Table 2.1 by hand, the model-error displacement
//! of Table 5.1, and Jacobians / bias accelerations against finite differences of FK.

mod common;
use common::*;
use nalgebra::{Isometry3, Matrix3, Vector3, Vector6};
use scanservo_kinematics::*;
use std::f64::consts::FRAC_PI_2;

fn flange(model: &Model, q: &[f64]) -> Isometry3<f64> {
    let mut data = Data::new(model);
    tip_pose(model, &mut data, q).unwrap()
}

fn assert_pose(iso: &Isometry3<f64>, p: [f64; 3], r: Matrix3<f64>, tol: f64) {
    let dp = (iso.translation.vector - Vector3::from(p)).norm();
    let dr = (iso.rotation.to_rotation_matrix().matrix() - r).abs().max();
    assert!(
        dp < tol && dr < tol,
        "pose {iso} expected {p:?} / {r}: dp {dp:e} dr {dr:e}"
    );
}

fn ry(a: f64) -> Matrix3<f64> {
    *nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), a).matrix()
}

#[test]
fn flange_at_q0_is_1332_mm_above_base_with_identity_orientation() {
    let m = Model::iiwa14();
    assert_eq!(m.nq(), 7);
    assert_pose(
        &flange(&m, &[0.0; 7]),
        [0.0, 0.0, 1.332],
        Matrix3::identity(),
        1e-12,
    );
}

#[test]
fn table_2_1_frames_at_q0() {
    // Origins of L1..L7 in B at q = 0, accumulated by hand from Table 2.1.
    let expected = [
        [0.0, 0.0, 0.1525],
        [0.0, -0.013, 0.36],
        [0.0, 0.0, 0.5925],
        [0.0, 0.011, 0.78],
        [0.0, 0.0, 0.9925],
        [0.0, -0.062, 1.18],
        [0.0, 0.0, 1.2596],
    ];
    // Axes: L2, L4 and L6 are turned by Rx(-90), Rx(90), Rx(-90); the others are aligned.
    let rx = |a: f64| *nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), a).matrix();
    let rots = [
        Matrix3::identity(),
        rx(-FRAC_PI_2),
        Matrix3::identity(),
        rx(FRAC_PI_2),
        Matrix3::identity(),
        rx(-FRAC_PI_2),
        Matrix3::identity(),
    ];
    let m = Model::iiwa14();
    let mut d = Data::new(&m);
    forward_kinematics(&m, &mut d, &[0.0; 7]).unwrap();
    for i in 0..7 {
        assert_pose(
            &to_isometry(&d.iso_base_body[i]),
            expected[i],
            rots[i],
            1e-12,
        );
    }
}

#[test]
fn hand_computed_configurations() {
    let m = Model::iiwa14();
    let deg = |x: f64| x.to_radians();
    // q2 = 90 deg: the arm above joint 2 (0.972 m) swings about +y onto +x.
    assert_pose(
        &flange(&m, &[0.0, deg(90.0), 0.0, 0.0, 0.0, 0.0, 0.0]),
        [0.972, 0.0, 0.36],
        ry(FRAC_PI_2),
        1e-12,
    );
    // q4 = 90 deg: joint 4's axis is -y at 0.78 m; the 0.552 m above it swings onto -x.
    assert_pose(
        &flange(&m, &[0.0, 0.0, 0.0, deg(90.0), 0.0, 0.0, 0.0]),
        [-0.552, 0.0, 0.78],
        ry(-FRAC_PI_2),
        1e-12,
    );
    // q1 = 90 deg then q2 = 90 deg: the swing of the first case turned onto +y.
    let rz = *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2).matrix();
    assert_pose(
        &flange(&m, &[deg(90.0), deg(90.0), 0.0, 0.0, 0.0, 0.0, 0.0]),
        [0.0, 0.972, 0.36],
        rz * ry(FRAC_PI_2),
        1e-12,
    );
    // q7 only turns the flange about its own z.
    let rz30 = *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), deg(30.0)).matrix();
    assert_pose(
        &flange(&m, &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, deg(30.0)]),
        [0.0, 0.0, 1.332],
        rz30,
        1e-12,
    );
}

#[test]
fn table_5_1_model_error_displaces_flange_by_8_59_mm_at_q0() {
    let nominal = Model::iiwa14();
    let real = nominal
        .with_kinematic_errors(
            &[0.002; 7],
            &[
                0.0,
                0.0,
                0.0,
                0.5f64.to_radians(),
                1f64.to_radians(),
                1f64.to_radians(),
                1f64.to_radians(),
            ],
        )
        .unwrap();
    let d = (flange(&real, &[0.0; 7]).translation.vector
        - flange(&nominal, &[0.0; 7]).translation.vector)
        .norm();
    assert!(
        (d * 1e3 - 8.59).abs() < 0.005,
        "displacement {} mm",
        d * 1e3
    );
}

#[test]
fn kinematic_errors_reject_wrong_sizes_and_nan() {
    let m = Model::iiwa14();
    assert!(matches!(
        m.with_kinematic_errors(&[0.0; 6], &[0.0; 7]),
        Err(KinematicsError::SizeMismatch { .. })
    ));
    assert!(matches!(
        m.with_kinematic_errors(&[0.0; 7], &[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]),
        Err(KinematicsError::NonFinite { .. })
    ));
    let mut d = Data::new(&m);
    assert!(matches!(
        forward_kinematics(&m, &mut d, &[0.0; 3]),
        Err(KinematicsError::SizeMismatch { .. })
    ));
    assert!(matches!(
        rnea(&m, &mut d, &[0.0; 7], &[f64::INFINITY; 7], &[0.0; 7]),
        Err(KinematicsError::NonFinite { .. })
    ));
}

/// Twist of a pose change as [dp; log(R1 R0ᵀ)] in base axes.
fn pose_delta(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Vector6<f64> {
    let dp = b.translation.vector - a.translation.vector;
    let dr = (b.rotation * a.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

#[test]
fn jacobian_matches_central_differences_of_fk() {
    let m = Model::iiwa14();
    let mut d = Data::new(&m);
    let mut r = rng(1);
    let offset = Vector3::new(0.03, -0.02, 0.1);
    let o = m.tip();
    for _ in 0..20 {
        let q = random_q(&m, &mut r);
        point_jacobian(&m, &mut d, &q, o, &offset, Reference::BaseAligned).unwrap();
        let j = d.jacobian.clone();
        point_jacobian(&m, &mut d, &q, o, &offset, Reference::Local).unwrap();
        let j_local = d.jacobian.clone();
        let h = 1e-6;
        let point = |q: &[f64], d: &mut Data| {
            let iso = tip_pose(&m, d, q).unwrap();
            Isometry3::from_parts(
                (iso * nalgebra::Point3::from(offset)).coords.into(),
                iso.rotation,
            )
        };
        let rot = tip_pose(&m, &mut d, &q).unwrap().rotation;
        for i in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[i] += h;
            qm[i] -= h;
            let fd = pose_delta(&point(&qm, &mut d), &point(&qp, &mut d)) / (2.0 * h);
            let col = j.column(i).into_owned();
            assert!((fd - col).amax() < 1e-8, "column {i}: fd {fd} vs {col}");
            let lin_local = rot.inverse() * Vector3::new(col[0], col[1], col[2]);
            let ang_local = rot.inverse() * Vector3::new(col[3], col[4], col[5]);
            let jl = j_local.column(i);
            assert!((Vector3::new(jl[0], jl[1], jl[2]) - lin_local).amax() < 1e-12);
            assert!((Vector3::new(jl[3], jl[4], jl[5]) - ang_local).amax() < 1e-12);
        }
    }
}

#[test]
fn bias_acceleration_matches_finite_differences_of_jacobian() {
    let m = Model::iiwa14();
    let mut d = Data::new(&m);
    let mut r = rng(2);
    let offset = Vector3::new(0.05, 0.01, 0.12);
    for _ in 0..20 {
        let q = random_q(&m, &mut r);
        let v = random_vec(7, 1.0, &mut r);
        let bias = point_bias_acceleration(&m, &mut d, &q, &v, m.tip(), &offset).unwrap();
        // d/dt (J(q) v) at fixed v = (J(q + h v) - J(q - h v)) v / 2h
        let h = 1e-6;
        let jv = |s: f64, d: &mut Data| {
            let qs: Vec<f64> = q.iter().zip(&v).map(|(q, v)| q + s * v).collect();
            point_velocity(&m, d, &qs, &v, m.tip(), &offset).unwrap()
        };
        let fd = (jv(h, &mut d) - jv(-h, &mut d)) / (2.0 * h);
        assert!((fd - bias).amax() < 1e-7, "fd {fd} vs bias {bias}");
    }
}

#[test]
fn added_frame_moves_with_its_body() {
    let mut m = Model::iiwa14();
    let place = nalgebra::IsometryMatrix3::translation(0.0, 0.0, 0.1);
    let o = m.add_frame("O", m.tip(), place).unwrap();
    let mut d = Data::new(&m);
    forward_kinematics(&m, &mut d, &[0.3, -0.5, 0.2, 1.0, -0.4, 0.7, 0.1]).unwrap();
    let expected = d.iso_base_frame[m.tip()] * place;
    assert!((d.iso_base_frame[o].translation.vector - expected.translation.vector).norm() < 1e-15);
    assert_eq!(m.frame_id("O").unwrap(), o);
    assert!(matches!(
        m.frame_id("nope"),
        Err(KinematicsError::UnknownFrame(_))
    ));
}
