//! One 125 µs controller step on the iiwa 14 (FK + Jacobian + J̇ q̇ + M + C q̇ + g +
//! pseudo-inverse + null space), with and without sensor fusion; and one trajectory step
//! with the desired pose, twist and acceleration.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use scanservo::control::*;
use scanservo::kinematics::{Data, Model};
use std::hint::black_box;

fn control(c: &mut Criterion) {
    let model = Model::iiwa14();
    let mut data = Data::new(&model);
    let setup = Setup {
        iso_w_b: Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.9),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        ),
        iso_w_t: Isometry3::from_parts(
            Translation3::new(-0.65, 0.0, 1.5),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2),
        ),
        iso_e_o: Isometry3::identity(),
        flange: model.tip(),
    };
    let q = [0.1, 0.6, -0.1, -1.3, 0.2, 0.8, 0.3];
    let qd = [0.01, -0.02, 0.03, 0.01, -0.01, 0.02, 0.04];
    let y = tool_output::<7>(&model, &mut data, &setup, &q, &qd).unwrap();
    let desired = Desired {
        pose: y.pose,
        twist: Vector6::zeros(),
        acceleration: Vector6::zeros(),
        p: 0.0,
        p_dot: 0.0,
        tangent: y.pose.rotation * nalgebra::Vector3::x(),
    };
    let mut ctrl = Controller::<7>::new(ControllerParams::pid()).unwrap();
    let filter = PoseFilter::new(
        &PoseFilterParams::default(),
        &Isometry3::translation(0.001, 0.0, 0.0),
    );
    let estimate = filter.output();
    let mut g = c.benchmark_group("controller");
    g.bench_function("step", |b| {
        b.iter(|| {
            ctrl.step(
                &model,
                &mut data,
                &setup,
                JointState {
                    q: black_box(&q),
                    qd: black_box(&qd),
                },
                &desired,
                None,
            )
            .map(|t| t[0])
            .unwrap()
        })
    });
    g.bench_function("step_with_fusion", |b| {
        b.iter(|| {
            ctrl.step(
                &model,
                &mut data,
                &setup,
                JointState {
                    q: black_box(&q),
                    qd: black_box(&qd),
                },
                &desired,
                Some(&estimate),
            )
            .map(|t| t[0])
            .unwrap()
        })
    });
    let mut f = filter.clone();
    g.bench_function("pose_filter_step", |b| b.iter(|| f.step()));
    let pts: Vec<Point3<f64>> = (0..100)
        .map(|i| Point3::new(i as f64 * 0.002, 0.0, 0.01 * (i as f64 * 0.1).sin()))
        .collect();
    let normals = vec![Vector3::z(); 100];
    let path = Path::new(&pts, &normals).unwrap();
    let mut tr = Trajectory::new(TrajectoryParams::default(), &path).unwrap();
    for _ in 0..20_000 {
        tr.step();
    }
    g.bench_function("trajectory_step_and_desired", |b| {
        b.iter(|| {
            tr.step();
            tr.desired(&path)
        })
    });
    g.finish();
}

criterion_group!(benches, control);
criterion_main!(benches);
