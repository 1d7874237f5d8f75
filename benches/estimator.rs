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

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;
use rand::SeedableRng;
use scanservo::estimation::{CalibratingEstimator, Estimator, JointTorques, ProfileMeasurement};
use scanservo::kinematics::{Data, forward_kinematics};
use scanservo::scanner::{LineScanner, Profile};
use scanservo::sim::{Scenario, Scene};

/// The sweep's configurations and the real workpiece's profile at each.
fn profiles(scene: &Scene, count: usize, step: f64) -> Vec<(Vec<f64>, Profile)> {
    let scanner = LineScanner::new(scene.scenario().scanner).unwrap();
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(1);
    let mut real = Data::new(scene.real());
    (0..count)
        .map(|k| {
            let q: Vec<f64> = scene.q0().iter().map(|q| q + step * k as f64).collect();
            let fk = forward_kinematics(scene.real(), &mut real, &q).unwrap();
            let iso_w_o = scene.setup().iso_w_b * fk.frame_pose(scene.setup().flange).unwrap();
            let iso_s_o = scene.iso_w_s().inverse() * iso_w_o;
            let profile = scanner
                .scan(scene.mesh(), &iso_s_o, Some(&mut rng))
                .unwrap();
            (q, profile)
        })
        .collect()
}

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
                timed += sweep.step(&mut estimator);
            }
            timed
        })
    });
}

/// Configurations and their profiles, scanned once, registered one after the other and
/// taken again from the first after the last, each time at a later capture time.
struct Sweep<'s> {
    scene: &'s Scene,
    cycle: Vec<(Vec<f64>, Profile)>,
    nominal: Data,
    k: usize,
}

impl<'s> Sweep<'s> {
    fn new(scene: &'s Scene, cycle: Vec<(Vec<f64>, Profile)>) -> Self {
        Self {
            scene,
            cycle,
            nominal: Data::new(scene.nominal()),
            k: 0,
        }
    }

    /// The next profile, measured and ticked: the compute time of both.
    fn step(&mut self, estimator: &mut CalibratingEstimator) -> Duration {
        let (scene, k) = (self.scene, self.k);
        self.k += 1;
        let (q, profile) = &self.cycle[k % self.cycle.len()];
        let time = k as f64 * 1e-3;
        let fk = forward_kinematics(scene.nominal(), &mut self.nominal, q).unwrap();
        let iso_w_o: Isometry3<f64> =
            scene.setup().iso_w_b * fk.frame_pose(scene.setup().flange).unwrap();
        let m = ProfileMeasurement {
            time,
            frame: k as u64,
            skipped: 0,
            profile,
            iso_o_s: iso_w_o.inverse() * scene.iso_w_s(),
            nominal: &fk,
            joint_torques: &[0.0; 7],
        };
        let torques = JointTorques {
            measured: &[0.0; 7],
            expected: None,
        };
        let started = Instant::now();
        black_box(estimator.measure(&m).unwrap());
        estimator.tick(time, &fk, torques);
        started.elapsed()
    }
}

/// The profiles of one way of the back-and-forth sweep of every joint, 0.02 rad.
const RAMP: usize = 400;

/// One cycle of the back-and-forth sweep.
fn back_and_forth(scene: &Scene) -> Vec<(Vec<f64>, Profile)> {
    let ramp = profiles(scene, RAMP, 0.02 / RAMP as f64);
    ramp.iter().chain(ramp.iter().rev()).cloned().collect()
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
            b.iter_custom(|iters| (0..iters).map(|_| sweep.step(&mut estimator)).sum())
        });
    }
    group.finish();
    c.bench_function("calibrating_estimator_acquisition_attempt", |b| {
        b.iter_custom(|iters| {
            (0..iters)
                .map(|_| {
                    let mut estimator = scene.calibrating_estimator().unwrap();
                    sweep.k = 0;
                    sweep.step(&mut estimator)
                })
                .sum()
        })
    });
}

criterion_group!(benches, per_profile, per_profile_after_keyframes);
criterion_main!(benches);
