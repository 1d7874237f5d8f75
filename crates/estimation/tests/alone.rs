//! The calibrating estimator on its own, as a cell would run it: no simulation, only the
//! kinematics and the scanner crates to make its input. The thesis's cell (Appendix A.1:
//! the iiwa hanging from the ceiling, the sensor beside the tool), the real arm off by Table
//! 5.1's error (2 mm on every link, 0.5-1 deg on the wrist), a profile of the real workpiece
//! every millisecond with the scanner's noise while every joint sweeps slowly: once locked
//! on, the estimated workpiece pose matches the real one to the accuracy the loop claims
//! (0.05 mm / 0.05 deg), and a frame counter with a gap makes the next profile iterate as
//! after a dropout without losing the lock.

use std::sync::Arc;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use scanservo_estimation::calibrating::tracking_icp;
use scanservo_estimation::{
    CalibratingEstimator, CalibrationParams, Cell, Estimator, JointTorques, ProfileMeasurement,
};
use scanservo_icp::{IcpParams, Target};
use scanservo_kinematics::{Data, Model, forward_kinematics};
use scanservo_mesh::{Mesh, WorkpieceParams};
use scanservo_scanner::{LineScanner, ScannerParams};

/// A pose in W from the rows of its rotation and its translation (Appendix A.1).
fn pose(rows: [[f64; 3]; 3], t: [f64; 3]) -> Isometry3<f64> {
    let r = Matrix3::from_fn(|i, j| rows[i][j]);
    let r = Rotation3::from_matrix(&r);
    Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from(r))
}

/// The configuration of the thesis's cell at the start of its course (the simulation's IK).
const Q0: [f64; 7] = [0.5732, -0.8526, -0.8684, 1.8960, -0.4078, 0.9587, -2.2852];

#[test]
fn the_estimator_alone_learns_the_arms_error_from_scanner_profiles() {
    let nominal = Model::iiwa14();
    let d_y = [2e-3; 7];
    let dq = [0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0].map(f64::to_radians);
    let real = nominal.with_kinematic_errors(&d_y, &dq).unwrap();
    let params = WorkpieceParams {
        triangles: 20_000,
        ..WorkpieceParams::default()
    };
    let mesh = Mesh::workpiece_with(&params)
        .unwrap()
        .transformed(&Isometry3::translation(0.0, 0.0, -0.087));
    let target = Target::new(mesh.clone()).unwrap();
    let iso_w_b = pose(
        [[1., 0., 0.], [0., -1., 0.], [0., 0., -1.]],
        [0.0, 0.0, 1.9],
    );
    let iso_w_s = pose(
        [[0., 0.866, 0.5], [-1., 0., 0.], [0., -0.5, 0.866]],
        [-0.8578, 0.0, 1.635],
    );
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let cell = Cell {
        nominal: Arc::new(nominal.clone()),
        flange: nominal.tip(),
        iso_e_o: Isometry3::identity(),
        target: Arc::new(target),
        profile_points: scanner.params().beams,
    };
    let icp = tracking_icp(&IcpParams::default());
    let mut estimator =
        CalibratingEstimator::new(&cell, icp, CalibrationParams::default(), None).unwrap();
    let (mut data_nominal, mut data_real) = (Data::new(&nominal), Data::new(&real));
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(7);
    let torques = [0.0; 7];
    let centre = Point3::new(0.0, 0.0, -0.087);
    let (mut worst_mm, mut worst_deg, mut lock_events) = (0.0f64, 0.0f64, 0);
    for k in 0..1500u64 {
        let time = k as f64 * 1e-3;
        let q: Vec<f64> = Q0.iter().map(|q| q + 2e-5 * k as f64).collect();
        let fk_real = forward_kinematics(&real, &mut data_real, &q).unwrap();
        let iso_b_o_real = fk_real.frame_pose(nominal.tip()).unwrap();
        let profile = scanner
            .scan(
                &mesh,
                &(iso_w_s.inverse() * iso_w_b * iso_b_o_real),
                Some(&mut rng),
            )
            .unwrap();
        let fk = forward_kinematics(&nominal, &mut data_nominal, &q).unwrap();
        let iso_b_o = fk.frame_pose(nominal.tip()).unwrap();
        // Profiles 800-802 never arrive: a gap in the counter.
        if (800..803).contains(&k) {
            continue;
        }
        let record = estimator
            .measure(&ProfileMeasurement {
                time,
                frame: k,
                skipped: 0,
                profile: &profile,
                iso_o_s: (iso_w_b * iso_b_o).inverse() * iso_w_s,
                nominal: &fk,
                joint_torques: &torques,
            })
            .unwrap();
        lock_events += record.event.is_some() as usize;
        let estimate = estimator.tick(
            time,
            &fk,
            JointTorques {
                measured: &torques,
                expected: None,
            },
        );
        if k >= 500 {
            // The real workpiece as the estimate puts it: the nominal pose corrected (3.6).
            let estimated = iso_b_o * estimate.correction.pose.inverse();
            let off = estimated.inverse() * iso_b_o_real;
            worst_mm = worst_mm.max((off * centre - centre).norm() * 1e3);
            worst_deg = worst_deg.max(off.rotation.angle().to_degrees());
        }
    }
    let locked = estimator.locked_at().expect("locked on");
    assert!(locked < 0.1, "locked at {locked} s");
    assert_eq!(lock_events, 1, "one lock-on, never lost");
    assert!(
        worst_mm < 0.05 && worst_deg < 0.05,
        "{worst_mm} mm {worst_deg} deg"
    );
    // The model error it corrects is millimetres.
    let fk = forward_kinematics(&nominal, &mut data_nominal, &Q0).unwrap();
    let fk_real = forward_kinematics(&real, &mut data_real, &Q0).unwrap();
    let model_error = fk.frame_pose(nominal.tip()).unwrap().inverse()
        * fk_real.frame_pose(nominal.tip()).unwrap();
    assert!((model_error * centre - centre).norm() > 5e-3);
}
