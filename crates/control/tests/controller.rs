//! The controller on the iiwa in closed loop (RK4, torque held over each 125 µs): the error
//! decays as the (s + 30)³ poles predict; with a model error in the plant PID removes the
//! static error and PD keeps one (§5.4); the null-space torque adds no task acceleration;
//! the output Jacobian and J̇ q̇ match finite differences of the output.

use nalgebra::{
    DVector, Isometry3, Matrix3, Rotation3, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};
use scanservo_control::*;
use scanservo_kinematics::{Data, Model, rk4_step};

fn setup(model: &Model) -> Setup {
    let rot = |rows: [[f64; 3]; 3]| {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            Matrix3::from_row_slice(&rows.concat()),
        ))
    };
    Setup {
        iso_w_b: Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.9),
            rot([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
        ),
        iso_w_t: Isometry3::from_parts(
            Translation3::new(-0.65, 0.0, 1.5),
            rot([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
        ),
        iso_e_o: Isometry3::identity(),
        flange: model.tip(),
    }
}

fn gravity_down_in_base(model: &mut Model, s: &Setup) {
    model.set_gravity(s.iso_w_b.rotation.inverse() * Vector3::new(0.0, 0.0, -9.81));
}

const Q0: [f64; 7] = [0.1, 0.6, -0.1, -1.3, 0.2, 0.8, 0.3];

fn hold(pose: Isometry3<f64>) -> Desired {
    Desired {
        pose,
        twist: Vector6::zeros(),
        acceleration: Vector6::zeros(),
        p: 0.0,
        p_dot: 0.0,
        tangent: pose.rotation * Vector3::x(),
    }
}

/// Closed loop: returns the translation error history (every controller step).
fn run(
    plant: &Model,
    nominal: &Model,
    params: ControllerParams,
    desired: &Desired,
    seconds: f64,
) -> Vec<Vector3<f64>> {
    let s = setup(nominal);
    let mut ctrl = Controller::<7>::new(params).unwrap();
    let (mut dn, mut dp) = (Data::new(nominal), Data::new(plant));
    let mut q = DVector::from_column_slice(&Q0);
    let mut v = DVector::zeros(7);
    let dt = params.dt;
    let mut errors = Vec::new();
    for _ in 0..(seconds / dt) as usize {
        let tau = *ctrl
            .step(
                nominal,
                &mut dn,
                &s,
                JointState {
                    q: q.as_slice(),
                    qd: v.as_slice(),
                },
                desired,
                None,
            )
            .unwrap();
        errors.push(ctrl.errors().translation);
        rk4_step(
            plant,
            &mut dp,
            q.as_mut_slice(),
            v.as_mut_slice(),
            tau.as_slice(),
            dt,
        )
        .unwrap();
    }
    errors
}

fn nominal_model() -> Model {
    let mut m = Model::iiwa14();
    let s = setup(&m);
    gravity_down_in_base(&mut m, &s);
    m
}

#[test]
fn pid_error_decays_like_the_triple_pole_at_minus_30() {
    let m = nominal_model();
    let mut d = Data::new(&m);
    let y0 = tool_output::<7>(&m, &mut d, &setup(&m), &Q0, &[0.0; 7]).unwrap();
    let e0 = 1e-4;
    let desired = hold(Translation3::new(-e0, 0.0, 0.0) * y0.pose);
    let errors = run(&m, &m, ControllerParams::pid(), &desired, 0.4);
    for (k, e) in errors.iter().enumerate().step_by(40) {
        let t = k as f64 * 125e-6;
        // e(t) = e0 (1 + 30 t - 900 t²) e^{-30 t} for e(0) = e0, ė(0) = 0, ∫e(0) = 0.
        let exact = e0 * (1.0 + 30.0 * t - 900.0 * t * t) * (-30.0 * t).exp();
        assert!((e.x - exact).abs() < 0.02 * e0, "t {t}: {} vs {exact}", e.x);
        assert!(e.y.abs() < 0.01 * e0 && e.z.abs() < 0.01 * e0);
    }
}

#[test]
fn with_a_model_error_pid_removes_the_static_error_and_pd_does_not() {
    let m = nominal_model();
    let plant = m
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
    let mut d = Data::new(&m);
    let y0 = tool_output::<7>(&m, &mut d, &setup(&m), &Q0, &[0.0; 7]).unwrap();
    let desired = hold(y0.pose);
    let pid = run(&plant, &m, ControllerParams::pid(), &desired, 3.0);
    let pd = run(&plant, &m, ControllerParams::pd(), &desired, 3.0);
    let (e_pid, e_pd) = (pid[pid.len() - 1].norm(), pd[pd.len() - 1].norm());
    assert!(e_pid < 1e-7, "PID static error {e_pid}");
    assert!(e_pd > 1e-5, "PD residual {e_pd}");
}

#[test]
fn null_space_torque_adds_no_task_acceleration() {
    let m = nominal_model();
    let s = setup(&m);
    let mut d = Data::new(&m);
    let q = [0.3, 0.5, -0.4, -1.1, 0.6, 0.9, -0.2];
    let qd = [0.1, -0.2, 0.3, 0.1, -0.1, 0.2, 0.4];
    let y = tool_output::<7>(&m, &mut d, &s, &q, &qd).unwrap();
    let desired = hold(Translation3::new(0.001, 0.0, 0.0) * y.pose);
    let with = *Controller::<7>::new(ControllerParams::pid())
        .unwrap()
        .step(
            &m,
            &mut d,
            &s,
            JointState { q: &q, qd: &qd },
            &desired,
            None,
        )
        .unwrap();
    let without = *Controller::<7>::new(ControllerParams {
        null_kd: 0.0,
        null_kp: 0.0,
        ..ControllerParams::pid()
    })
    .unwrap()
    .step(
        &m,
        &mut d,
        &s,
        JointState { q: &q, qd: &qd },
        &desired,
        None,
    )
    .unwrap();
    let tau_n = with - without;
    assert!(tau_n.norm() > 1.0, "{tau_n}");
    let mm = scanservo_kinematics::crba(&m, &mut d, &q).unwrap();
    let mm = nalgebra::SMatrix::<f64, 7, 7>::from_fn(|i, j| mm[(i, j)]);
    let acc: SVector<f64, 7> = mm.cholesky().unwrap().solve(&tau_n);
    let task = y.jacobian * acc;
    assert!(task.norm() < 1e-10 * acc.norm(), "task acceleration {task}");
}

#[test]
fn output_jacobian_and_bias_match_finite_differences() {
    let m = nominal_model();
    let s = setup(&m);
    let mut d = Data::new(&m);
    let q = [0.3, 0.5, -0.4, -1.1, 0.6, 0.9, -0.2];
    let qd = [0.1, -0.2, 0.3, 0.1, -0.1, 0.2, 0.4];
    let y = tool_output::<7>(&m, &mut d, &s, &q, &qd).unwrap();
    let h = 1e-6;
    let at = |t: f64, d: &mut Data| {
        let qs: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + t * b).collect();
        tool_output::<7>(&m, d, &s, &qs, &qd).unwrap()
    };
    let (a, b) = (at(-h, &mut d), at(h, &mut d));
    // ḋ = d/dt of the position; ω from the rotation change; both against J q̇.
    let dp = (b.pose.translation.vector - a.pose.translation.vector) / (2.0 * h);
    let dr = (b.pose.rotation * a.pose.rotation.inverse()).scaled_axis() / (2.0 * h);
    let tw = y.twist;
    assert!(
        (dp - Vector3::new(tw[0], tw[1], tw[2])).norm() < 1e-7,
        "{dp} vs {tw}"
    );
    assert!((dr - Vector3::new(tw[3], tw[4], tw[5])).norm() < 1e-7);
    // J̇ q̇ = d/dt (J q̇) at fixed q̇.
    let bias = (b.twist - a.twist) / (2.0 * h);
    assert!((bias - y.bias).norm() < 1e-6, "{bias} vs {}", y.bias);
}

/// The feedforward torques are (4.12) of the desired motion alone: on the model they
/// give the tool exactly the desired acceleration, whatever the error (no feedback, no
/// null-space torque in them), and the torques commanded differ from them by the feedback.
#[test]
fn feedforward_torques_give_the_tool_the_desired_acceleration() {
    let m = nominal_model();
    let s = setup(&m);
    let mut d = Data::new(&m);
    let q = [0.3, 0.5, -0.4, -1.1, 0.6, 0.9, -0.2];
    let qd = [0.1, -0.2, 0.3, 0.1, -0.1, 0.2, 0.4];
    let y = tool_output::<7>(&m, &mut d, &s, &q, &qd).unwrap();
    let acceleration = Vector6::new(0.3, -0.2, 0.1, 0.5, -0.4, 0.2);
    let desired = Desired {
        acceleration,
        ..hold(Translation3::new(0.001, 0.0, 0.0) * y.pose)
    };
    let mut ctrl = Controller::<7>::new(ControllerParams::pid()).unwrap();
    assert_eq!(ctrl.feedforward_torques().norm(), 0.0);
    let tau = *ctrl
        .step(
            &m,
            &mut d,
            &s,
            JointState { q: &q, qd: &qd },
            &desired,
            None,
        )
        .unwrap();
    let ff = *ctrl.feedforward_torques();
    assert!(
        (tau - ff).norm() > 1.0,
        "the feedback is missing: {tau} vs {ff}"
    );
    let qdd = scanservo_kinematics::forward_dynamics(&m, &mut d, &q, &qd, ff.as_slice())
        .unwrap()
        .clone();
    let qdd = SVector::<f64, 7>::from_fn(|i, _| qdd[i]);
    let task = y.jacobian * qdd + y.bias;
    assert!(
        (task - acceleration).norm() < 1e-9,
        "{task} vs {acceleration}"
    );
}
