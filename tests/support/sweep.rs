//! Sweeps of every joint with the real workpiece's profiles (scanner noise on), fed to a
//! calibrating estimator one profile per millisecond: shared by `benches/estimator.rs` and
//! `tests/long_sweep.rs` (each uses part of it, hence the allowance below).
#![allow(dead_code)]

use std::hint::black_box;
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use rand::SeedableRng;
use scanservo::estimation::{
    CalibratingEstimator, Estimate, Estimator, IcpRecord, JointTorques, ProfileMeasurement,
};
use scanservo::kinematics::{Data, Kinematics, forward_kinematics};
use scanservo::scanner::{LineScanner, Profile};
use scanservo::sim::Scene;

/// `count` configurations, every joint from the scene's start by `step` (rad) a profile,
/// and the real workpiece's profile at each.
pub fn profiles(scene: &Scene, count: usize, step: f64) -> Vec<(Vec<f64>, Profile)> {
    let scanner = LineScanner::new(scene.scenario().scanner).unwrap();
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(1);
    let mut real = Data::new(scene.real());
    (0..count)
        .map(|k| {
            let q: Vec<f64> = scene.q0().iter().map(|q| q + step * k as f64).collect();
            let iso_s_o = scene.iso_w_s().inverse() * object(scene, &mut real, true, &q);
            let profile = scanner
                .scan(scene.mesh(), &iso_s_o, Some(&mut rng))
                .unwrap();
            (q, profile)
        })
        .collect()
}

/// The profiles of one way of the back-and-forth sweep of every joint, 0.02 rad.
pub const RAMP: usize = 400;

/// One cycle of the back-and-forth sweep (0.02 rad in 0.4 s and back).
pub fn back_and_forth(scene: &Scene) -> Vec<(Vec<f64>, Profile)> {
    let ramp = profiles(scene, RAMP, 0.02 / RAMP as f64);
    ramp.iter().chain(ramp.iter().rev()).cloned().collect()
}

/// The object's pose in W at `q`, on the real arm or the nominal one.
pub fn object(scene: &Scene, data: &mut Data, real: bool, q: &[f64]) -> Isometry3<f64> {
    let model = if real { scene.real() } else { scene.nominal() };
    object_at(scene, &forward_kinematics(model, data, q).unwrap())
}

/// The object's pose in W of the kinematics `fk`.
pub fn object_at(scene: &Scene, fk: &Kinematics<'_>) -> Isometry3<f64> {
    let setup = scene.setup();
    setup.iso_w_b * fk.frame_pose(setup.flange).unwrap() * setup.iso_e_o
}

/// Configurations and their profiles, scanned once, registered one after the other and
/// taken again from the first after the last, each time at a later capture time.
pub struct Sweep<'s> {
    scene: &'s Scene,
    cycle: Vec<(Vec<f64>, Profile)>,
    nominal: Data,
    pub k: usize,
}

/// What one profile of a sweep gave: the compute time of its measurement and tick, its
/// record, the period's estimate, and its configuration's index in the cycle.
pub struct Step {
    pub compute: Duration,
    pub record: IcpRecord,
    pub estimate: Estimate,
    pub index: usize,
}

impl<'s> Sweep<'s> {
    pub fn new(scene: &'s Scene, cycle: Vec<(Vec<f64>, Profile)>) -> Self {
        Self {
            scene,
            cycle,
            nominal: Data::new(scene.nominal()),
            k: 0,
        }
    }

    /// The configuration of the cycle's `index`-th profile.
    pub fn configuration(&self, index: usize) -> &[f64] {
        &self.cycle[index].0
    }

    /// The next profile, measured and ticked (the nominal kinematics not timed).
    pub fn step(&mut self, estimator: &mut CalibratingEstimator) -> Step {
        let (scene, k) = (self.scene, self.k);
        self.k += 1;
        let index = k % self.cycle.len();
        let (q, profile) = &self.cycle[index];
        let time = k as f64 * 1e-3;
        let fk = forward_kinematics(scene.nominal(), &mut self.nominal, q).unwrap();
        let iso_w_o = object_at(scene, &fk);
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
        let record = black_box(estimator.measure(&m).unwrap());
        let estimate = estimator.tick(time, &fk, torques);
        let compute = started.elapsed();
        Step {
            compute,
            record,
            estimate,
            index,
        }
    }
}
