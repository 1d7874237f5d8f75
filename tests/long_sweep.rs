//! The calibrating estimator alone over a long, fast back-and-forth sweep of every joint
//! (0.02 rad in 400 profiles and back, the profiles of the real workpiece with the
//! scanner's noise): with a window of 512 keyframes it folds four times, and its window is
//! relinearised over profiles after every fold as before the first. It keeps its lock and
//! its micrometres throughout: with the solves free to move far from the equations they use
//! while a pass rebuilds them, it lost the lock soon after the first fold (docs/estimation.md).

use nalgebra::Isometry3;
use rand::SeedableRng;
use scanservo::estimation::{Estimator, EstimatorEvent, JointTorques, ProfileMeasurement};
use scanservo::kinematics::{Data, forward_kinematics};
use scanservo::scanner::{LineScanner, Profile};
use scanservo::sim::{Scenario, Scene};

/// One way of the sweep: every joint from the scene's start by `step` per profile.
fn ramp(scene: &Scene, count: usize, step: f64) -> Vec<(Vec<f64>, Profile)> {
    let scanner = LineScanner::new(scene.scenario().scanner).unwrap();
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(1);
    let mut real = Data::new(scene.real());
    (0..count)
        .map(|k| {
            let q: Vec<f64> = scene.q0().iter().map(|q| q + step * k as f64).collect();
            let iso_w_o = object(scene, &mut real, true, &q);
            let iso_s_o = scene.iso_w_s().inverse() * iso_w_o;
            let profile = scanner
                .scan(scene.mesh(), &iso_s_o, Some(&mut rng))
                .unwrap();
            (q, profile)
        })
        .collect()
}

/// The object's pose in W at `q`, on the real arm or the nominal one.
fn object(scene: &Scene, data: &mut Data, real: bool, q: &[f64]) -> Isometry3<f64> {
    let model = if real { scene.real() } else { scene.nominal() };
    let fk = forward_kinematics(model, data, q).unwrap();
    let setup = scene.setup();
    setup.iso_w_b * fk.frame_pose(setup.flange).unwrap() * setup.iso_e_o
}

#[test]
fn keeps_its_lock_and_micrometres_through_folds_with_the_window_relinearised_over_profiles() {
    let mut scenario = Scenario::preset("precision").unwrap();
    scenario.estimator.calibration.keyframes.window = 512;
    let scene = Scene::new(&scenario).unwrap();
    let way = ramp(&scene, 400, 0.02 / 400.0);
    let cycle: Vec<_> = way.iter().chain(way.iter().rev()).collect();
    let mut estimator = scene.calibrating_estimator().unwrap();
    let (mut nominal, mut real) = (Data::new(scene.nominal()), Data::new(scene.real()));
    let (mut worst, mut losses) = (0.0f64, 0);
    for k in 0..16_000 {
        let (q, profile) = cycle[k % cycle.len()];
        let time = k as f64 * 1e-3;
        let iso_w_o = object(&scene, &mut nominal, false, q);
        let fk = forward_kinematics(scene.nominal(), &mut nominal, q).unwrap();
        let m = ProfileMeasurement {
            time,
            frame: k as u64,
            skipped: 0,
            profile,
            iso_o_s: iso_w_o.inverse() * scene.iso_w_s(),
            nominal: &fk,
            joint_torques: &[0.0; 7],
        };
        let record = estimator.measure(&m).unwrap();
        losses += usize::from(matches!(
            record.event,
            Some(EstimatorEvent::LockLost { .. })
        ));
        let torques = JointTorques {
            measured: &[0.0; 7],
            expected: None,
        };
        let estimate = estimator.tick(time, &fk, torques);
        // The estimated object K̂ = Ô: the nominal one corrected (Frames in the sim).
        let estimated = iso_w_o * estimate.correction.pose.inverse();
        let truth = object(&scene, &mut real, true, q);
        if k >= 200 {
            worst = worst.max((truth.translation.vector - estimated.translation.vector).norm());
        }
    }
    let (closed, folded) = estimator.keyframes();
    assert!(folded >= 256, "{closed} closed, {folded} folded");
    assert_eq!(losses, 0, "lock losses");
    // At once it keeps 0.01 mm; 0.026 mm is the largest seen spread over profiles.
    assert!(worst < 0.05e-3, "worst object error {:.4} mm", worst * 1e3);
}
