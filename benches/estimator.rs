//! The calibrating estimator's cost per profile (preset `precision`): registration, the
//! keyframe update and the solve, then one controller period's prediction. Profiles of the
//! real workpiece (scanner noise on) along a slow sweep of every joint, 2e-5 rad per
//! profile (about the course's pace at 1 kHz); the estimator locks on over the first 100,
//! the next 1000 are timed, then a fresh estimator starts the sweep again, so the keyframes
//! stay those of one second of a course and the mean covers its relinearisations.
//!
//! And the same per profile once 10, 1,000 and 10,000 keyframes have closed (the joints
//! swept back and forth, 0.02 rad in 400 profiles, so the part stays in view): the
//! window's relinearisation is spread over profiles and older keyframes are folded, so the
//! cost does not grow with them; and an acquisition attempt, the first profile of a fresh
//! estimator. The nominal forward kinematics of a profile is not timed.

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use scanservo::sim::{Scenario, Scene};

#[path = "../tests/support/sweep.rs"]
mod sweep;
use sweep::{Sweep, back_and_forth, profiles};

/// Profiles before the timed ones (the lock-on), and the timed ones of one sweep.
const WARM_UP: usize = 100;
const TIMED: usize = 1000;

fn per_profile(c: &mut Criterion) {
    let scene = Scene::new(&Scenario::preset("precision").unwrap()).unwrap();
    let mut sweep = Sweep::new(&scene, profiles(&scene, WARM_UP + TIMED, 2e-5));
    let fresh = |sweep: &mut Sweep| {
        let mut estimator = scene.calibrating_estimator().unwrap();
        sweep.k = 0;
        while sweep.k < WARM_UP {
            sweep.step(&mut estimator);
        }
        assert!(
            estimator.locked_at().is_some(),
            "locked on before the timed profiles"
        );
        estimator
    };
    let mut estimator = fresh(&mut sweep);
    c.bench_function("calibrating_estimator_per_profile", |b| {
        b.iter_custom(|iters| {
            let mut timed = Duration::ZERO;
            for _ in 0..iters {
                if sweep.k == WARM_UP + TIMED {
                    estimator = fresh(&mut sweep);
                }
                timed += sweep.step(&mut estimator).compute;
            }
            timed
        })
    });
}

fn per_profile_after_keyframes(c: &mut Criterion) {
    let scene = Scene::new(&Scenario::preset("precision").unwrap()).unwrap();
    let mut group = c.benchmark_group("calibrating_estimator_after_keyframes");
    group.sample_size(20);
    let mut sweep = Sweep::new(&scene, back_and_forth(&scene));
    for keyframes in [10, 1000, 10_000] {
        sweep.k = 0;
        let mut estimator = scene.calibrating_estimator().unwrap();
        while estimator.keyframes().0 < keyframes {
            sweep.step(&mut estimator);
        }
        assert!(estimator.locked_at().is_some(), "locked on");
        eprintln!(
            "{keyframes}: {:?} keyframes (closed, folded)",
            estimator.keyframes()
        );
        group.bench_function(BenchmarkId::from_parameter(keyframes), |b| {
            b.iter_custom(|iters| (0..iters).map(|_| sweep.step(&mut estimator).compute).sum())
        });
    }
    group.finish();
    c.bench_function("calibrating_estimator_acquisition_attempt", |b| {
        b.iter_custom(|iters| {
            (0..iters)
                .map(|_| {
                    let mut estimator = scene.calibrating_estimator().unwrap();
                    sweep.k = 0;
                    sweep.step(&mut estimator).compute
                })
                .sum()
        })
    });
}

criterion_group!(benches, per_profile, per_profile_after_keyframes);
criterion_main!(benches);
