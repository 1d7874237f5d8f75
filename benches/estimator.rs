//! The calibrating estimator's cost per profile (preset `precision`): registration, the
//! keyframe update and the solve, then one controller period's prediction. Profiles of the
//! real workpiece (scanner noise on) along a slow sweep of every joint, 2e-5 rad per
//! profile, back and forth; the estimator is locked on and has seen 100 profiles before
//! the timed ones.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;
use rand::SeedableRng;
use scanservo::kinematics::{Data, forward_kinematics};
use scanservo::scanner::{LineScanner, Profile};
use scanservo::sim::{CalibratingEstimator, Estimator, ProfileMeasurement, Scenario, Scene};

/// The sweep's configurations and the real workpiece's profile at each.
fn profiles(scene: &Scene, count: usize) -> Vec<(Vec<f64>, Profile)> {
    let scanner = LineScanner::new(scene.scenario.scanner).unwrap();
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(1);
    let mut real = Data::new(&scene.real);
    (0..count)
        .map(|k| {
            let q: Vec<f64> = scene.q0.iter().map(|q| q + 2e-5 * k as f64).collect();
            let fk = forward_kinematics(&scene.real, &mut real, &q).unwrap();
            let iso_w_o = scene.setup.iso_w_b * fk.frame_pose(scene.setup.flange).unwrap();
            let iso_s_o = scene.iso_w_s.inverse() * iso_w_o;
            let profile = scanner.scan(&scene.mesh, &iso_s_o, Some(&mut rng)).unwrap();
            (q, profile)
        })
        .collect()
}

fn per_profile(c: &mut Criterion) {
    let scene = Scene::new(&Scenario::preset("precision").unwrap()).unwrap();
    let sweep = profiles(&scene, 200);
    let mut estimator = CalibratingEstimator::new(&scene);
    let mut nominal = Data::new(&scene.nominal);
    let mut step = |estimator: &mut CalibratingEstimator<'_>, k: usize, time: f64| {
        let (q, profile) = &sweep[k];
        let fk = forward_kinematics(&scene.nominal, &mut nominal, q).unwrap();
        let iso_w_o: Isometry3<f64> =
            scene.setup.iso_w_b * fk.frame_pose(scene.setup.flange).unwrap();
        let m = ProfileMeasurement {
            time,
            profile,
            iso_o_s: iso_w_o.inverse() * scene.iso_w_s,
            nominal: &fk,
        };
        let record = estimator.measure(&m).unwrap();
        estimator.tick(time, &fk);
        record.status
    };
    for k in 0..100 {
        step(&mut estimator, k, k as f64 * 1e-3);
    }
    assert!(
        estimator.locked_at().is_some(),
        "locked on before the timed profiles"
    );
    let mut n = 100usize;
    c.bench_function("calibrating_estimator_per_profile", |b| {
        b.iter(|| {
            // Back and forth over profiles 100-199.
            let phase = n % 200;
            let k = 100 + if phase < 100 { phase } else { 199 - phase };
            n += 1;
            step(&mut estimator, k, n as f64 * 1e-3)
        })
    });
}

criterion_group!(benches, per_profile);
criterion_main!(benches);
