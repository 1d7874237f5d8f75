//! Inverse kinematics reaches reachable flange poses to 1e-9 and reports unreachable ones.

mod common;
use common::*;
use scanservo_kinematics::*;

#[test]
fn ik_reaches_random_reachable_poses() {
    let m = Model::iiwa14();
    let mut d = Data::new(&m);
    let mut r = rng(7);
    let params = IkParams::default();
    for _ in 0..30 {
        let q_true = random_q(&m, &mut r);
        let target = tip_pose(&m, &mut d, &q_true).unwrap();
        // Start some way off the answer.
        let q0: Vec<f64> = q_true
            .iter()
            .zip(random_vec(7, 0.3, &mut r))
            .map(|(a, b)| a + b)
            .collect();
        let q = inverse_kinematics(&m, &mut d, m.tip(), &target, &q0, None, &params).unwrap();
        let got = tip_pose(&m, &mut d, q.as_slice()).unwrap();
        let dp = (got.translation.vector - target.translation.vector).norm();
        let dr = got.rotation.angle_to(&target.rotation);
        assert!(dp < 1e-9 && dr < 1e-9, "dp {dp:e} dr {dr:e}");
        for (qi, j) in q.iter().zip(m.joints()) {
            assert!(*qi >= j.lower && *qi <= j.upper);
        }
    }
}

#[test]
fn ik_reports_unreachable_poses() {
    let m = Model::iiwa14();
    let mut d = Data::new(&m);
    let far = nalgebra::Isometry3::translation(2.0, 0.0, 0.5);
    let e = inverse_kinematics(
        &m,
        &mut d,
        m.tip(),
        &far,
        &[0.0; 7],
        None,
        &IkParams::default(),
    )
    .unwrap_err();
    assert!(
        matches!(e, KinematicsError::IkNotConverged { position_error, .. } if position_error > 0.5)
    );
    assert!(matches!(
        inverse_kinematics(
            &m,
            &mut d,
            m.tip(),
            &far,
            &[0.0; 5],
            None,
            &IkParams::default()
        ),
        Err(KinematicsError::SizeMismatch { .. })
    ));
}
