//! Zero-order hold against analytic continuous responses, unit DC gain, and the pose filter:
//! unit quaternions, hemisphere handling and the angular velocity of a constant-rate turn.

use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector3};
use scanservo_control::*;

#[test]
fn zoh_matches_the_continuous_step_response_at_the_samples() {
    // ẍ = b0 (u - x) - b1 ẋ with b0 = 400, b1 = 40: a double pole at -20.
    let lti = DiscreteLti::<2>::low_pass([400.0, 40.0], 125e-6);
    let mut x = SVector::<f64, 2>::zeros();
    for k in 1..=4000 {
        x = lti.step(&x, 1.0);
        let t = k as f64 * 125e-6;
        // Step response of 400 / (s + 20)²: 1 - (1 + 20 t) e^{-20 t}.
        let exact = 1.0 - (1.0 + 20.0 * t) * (-20.0 * t).exp();
        let exact_rate = 400.0 * t * (-20.0 * t).exp();
        assert!(
            (x[0] - exact).abs() < 1e-9 && (x[1] - exact_rate).abs() < 1e-9,
            "t {t}: {} vs {exact}",
            x[0]
        );
    }
    for _ in 0..40_000 {
        x = lti.step(&x, 1.0);
    }
    assert!(
        (x[0] - 1.0).abs() < 1e-12 && x[1].abs() < 1e-10,
        "DC gain {}",
        x[0]
    );
}

#[test]
fn third_order_path_filter_has_unit_dc_gain_and_a_triple_pole_at_minus_10() {
    let lti = DiscreteLti::<3>::low_pass([1000.0, 300.0, 30.0], 125e-6);
    let mut x = SVector::<f64, 3>::zeros();
    for k in 1..=16000 {
        x = lti.step(&x, 1.0);
        let t = k as f64 * 125e-6;
        // 1000 / (s + 10)³ step response: 1 - e^{-10t} (1 + 10 t + 50 t²).
        let exact = 1.0 - (-10.0 * t).exp() * (1.0 + 10.0 * t + 50.0 * t * t);
        assert!((x[0] - exact).abs() < 1e-9);
    }
    assert!((x[0] - 1.0).abs() < 1e-6);
}

#[test]
fn pose_filter_tracks_a_constant_rate_turn_with_unit_quaternions() {
    let params = PoseFilterParams::default();
    let rate = Vector3::new(0.1, -0.2, 0.3); // rad/s, in the fixed frame
    let mut f = PoseFilter::new(&params, &Isometry3::identity());
    let dt = params.dt;
    let (mut mean_rate, mut mean_vz) = (Vector3::zeros(), 0.0);
    for k in 1..=40_000 {
        let t = k as f64 * dt;
        // The input is held for 50 ms like an ICP result.
        let t_held = (t / 0.05).floor() * 0.05;
        let q = UnitQuaternion::from_scaled_axis(rate * t_held);
        f.set_input(&Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.001 * t_held),
            q,
        ));
        f.step();
        let out = f.output();
        assert!((out.pose.rotation.quaternion().norm() - 1.0).abs() < 1e-12);
        if k > 40_000 - 400 {
            mean_rate += out.angular_velocity / 400.0;
            mean_vz += out.velocity.z / 400.0;
        }
    }
    // After 5 s the filter tracks the staircase ramp: over one hold period its mean rate is
    // the true one.
    assert!(
        (mean_rate - rate).norm() < 1e-3 * rate.norm(),
        "{mean_rate}"
    );
    assert!((mean_vz - 0.001).abs() < 1e-6, "{mean_vz}");
}

#[test]
fn pose_filter_keeps_the_quaternion_hemisphere() {
    let mut f = PoseFilter::new(&PoseFilterParams::default(), &Isometry3::identity());
    // The same small rotation given as -q must not send the filter through zero.
    let q = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.01));
    let neg = UnitQuaternion::new_unchecked(-q.into_inner());
    f.set_input(&Isometry3::from_parts(Translation3::identity(), neg));
    for _ in 0..8000 {
        f.step();
        assert!(f.output().pose.rotation.angle() < 0.0101);
    }
    assert!((f.output().pose.rotation.angle_to(&q)).abs() < 1e-6);
}
