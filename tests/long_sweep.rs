//! The calibrating estimator alone over a long, fast back-and-forth sweep of every joint
//! (0.02 rad in 400 profiles and back, the profiles of the real workpiece with the
//! scanner's noise): with a window of 512 keyframes it folds four times, and its window is
//! relinearised over profiles after every fold as before the first. It keeps its lock and
//! its micrometres throughout: with the solves free to move far from the equations they use
//! while a pass rebuilds them, it lost the lock soon after the first fold (docs/estimation.md).

#[path = "support/sweep.rs"]
mod sweep;

use scanservo::estimation::EstimatorEvent;
use scanservo::kinematics::Data;
use scanservo::sim::{Scenario, Scene};
use sweep::{Sweep, back_and_forth, object};

#[test]
fn keeps_its_lock_and_micrometres_through_folds_with_the_window_relinearised_over_profiles() {
    let mut scenario = Scenario::preset("precision").unwrap();
    scenario.estimator.calibration.keyframes.window = 512;
    let scene = Scene::new(&scenario).unwrap();
    let mut sweep = Sweep::new(&scene, back_and_forth(&scene));
    let mut estimator = scene.calibrating_estimator().unwrap();
    let (mut nominal_fk, mut real_fk) = (Data::new(scene.nominal()), Data::new(scene.real()));
    let (mut worst, mut losses) = (0.0f64, 0);
    for k in 0..16_000 {
        let step = sweep.step(&mut estimator);
        losses += usize::from(matches!(
            step.record.event,
            Some(EstimatorEvent::LockLost { .. })
        ));
        // The estimated object Ô: the nominal one corrected (as `Frames` in the sim has it).
        let q = sweep.configuration(step.index);
        let nominal = object(&scene, &mut nominal_fk, false, q);
        let estimated = nominal * step.estimate.correction.pose.inverse();
        let truth = object(&scene, &mut real_fk, true, q);
        if k >= 200 {
            worst = worst.max((truth.translation.vector - estimated.translation.vector).norm());
        }
    }
    let (closed, folded) = estimator.keyframes();
    assert!(folded >= 256, "{closed} closed, {folded} folded");
    assert_eq!(losses, 0, "lock losses");
    // Five times what the window rebuilt at once keeps on this sweep (0.01 mm).
    assert!(worst < 0.05e-3, "worst object error {:.4} mm", worst * 1e3);
}
