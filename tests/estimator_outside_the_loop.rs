//! The calibrating estimator outside the loop gives the loop's estimates: the profiles,
//! joint readings and torques a `precision` run gave its estimator (recorded through its
//! halves), handed to a fresh estimator built from the cell's parts alone (no scene) with
//! each update applied 2 ms after its capture as the loop's scheduler does, give every
//! period the same correction, rates, covariance and residual, to the bit.

use std::collections::VecDeque;
use std::sync::Arc;

use nalgebra::Isometry3;
use scanservo::estimation::{
    CalibratingEstimator, Cell, Estimate, IcpRecord, JointTorques, Output, ProfileMeasurement,
    Registrar, Split,
};
use scanservo::kinematics::{Data, Kinematics, Model, forward_kinematics};
use scanservo::scanner::Profile;
use scanservo::sim::{Scenario, Scene, run_halves};

/// A profile as the registrar got it.
struct Taken {
    time: f64,
    frame: u64,
    skipped: u64,
    profile: Profile,
    iso_o_s: Isometry3<f64>,
    q: Vec<f64>,
    torques: Vec<f64>,
}

/// A period as the output saw it, and what it gave.
struct Period {
    time: f64,
    q: Vec<f64>,
    measured: Vec<f64>,
    expected: Option<Vec<f64>>,
    estimate: Estimate,
}

struct Recording<'h, H: ?Sized, T> {
    inner: &'h mut H,
    seen: Vec<T>,
}

impl<U> Registrar<U> for Recording<'_, dyn Registrar<U> + '_, Taken> {
    fn register(
        &mut self,
        m: &ProfileMeasurement<'_>,
        update: &mut U,
    ) -> scanservo::estimation::Result<IcpRecord> {
        self.seen.push(Taken {
            time: m.time,
            frame: m.frame,
            skipped: m.skipped,
            profile: m.profile.clone(),
            iso_o_s: m.iso_o_s,
            q: m.nominal.q().to_vec(),
            torques: m.joint_torques.to_vec(),
        });
        self.inner.register(m, update)
    }
}

impl<U> Output<U> for Recording<'_, dyn Output<U> + '_, Period> {
    fn new_update(&self) -> U {
        self.inner.new_update()
    }
    fn apply(&mut self, update: &U) {
        self.inner.apply(update);
    }
    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>, torques: JointTorques<'_>) -> Estimate {
        let estimate = self.inner.tick(time, nominal, torques);
        self.seen.push(Period {
            time,
            q: nominal.q().to_vec(),
            measured: torques.measured.to_vec(),
            expected: torques.expected.map(<[f64]>::to_vec),
            estimate,
        });
        estimate
    }
    fn calibrated_model(&self) -> Option<&Model> {
        self.inner.calibrated_model()
    }
}

#[test]
fn the_estimator_fed_the_loops_inputs_gives_the_loops_estimates() {
    let scenario = Scenario::from_toml("[trajectory]\nlength = 0.01\n", "precision").unwrap();
    let scene = Scene::new(&scenario).unwrap();
    let (taken, periods) = {
        let mut estimator = scene.calibrating_estimator().unwrap();
        let (registrar, output) = estimator.halves();
        let mut registrar = Recording {
            inner: registrar,
            seen: Vec::new(),
        };
        let mut output = Recording {
            inner: output,
            seen: Vec::new(),
        };
        let r = run_halves(&scene, &mut registrar, &mut output, None, |_| true);
        assert!(r.error.is_none(), "{:?}", r.error);
        (registrar.seen, output.seen)
    };
    assert!(taken.len() > 1000 && periods.len() > 8 * taken.len() - 100);

    // A fresh estimator from the cell's parts, its halves driven by hand.
    let nominal = scene.nominal().clone();
    let cell = Cell {
        nominal: Arc::new(nominal.clone()),
        flange: nominal.tip(),
        iso_e_o: Isometry3::identity(),
        target: scene.target().clone(),
        profile_points: 640,
    };
    let s = &scene.scenario();
    let mut estimator =
        CalibratingEstimator::new(&cell, s.icp, s.estimator.calibration, None).unwrap();
    estimator.set_budget(s.estimator.budget(&s.run)).unwrap();
    let (registrar, output) = estimator.halves();
    let latency = s.run.icp_latency;
    let mut data = Data::new(&nominal);
    let mut due = VecDeque::new();
    let mut next = taken.iter().peekable();
    for (k, period) in periods.iter().enumerate() {
        while let Some(t) = next.next_if(|t| t.time <= period.time) {
            let fk = forward_kinematics(&nominal, &mut data, &t.q).unwrap();
            let mut update = output.new_update();
            let record = registrar
                .register(
                    &ProfileMeasurement {
                        time: t.time,
                        frame: t.frame,
                        skipped: t.skipped,
                        profile: &t.profile,
                        iso_o_s: t.iso_o_s,
                        nominal: &fk,
                        joint_torques: &t.torques,
                    },
                    &mut update,
                )
                .unwrap();
            // Due after the latency and the registration's (modelled) compute time.
            let compute = s.run.compute_scale() * s.run.icp_compute.of(&record) * 1e-6;
            due.push_back((t.time + latency + compute, update));
        }
        // Due by the period's start within a nanosecond (a stamp's resolution), as the
        // loop's scheduler takes it: capture time plus latency and k·dt round apart.
        while due.front().is_some_and(|(at, _)| *at <= period.time + 1e-9) {
            let (_, update) = due.pop_front().unwrap();
            output.apply(&update);
        }
        let fk = forward_kinematics(&nominal, &mut data, &period.q).unwrap();
        let torques = JointTorques {
            measured: &period.measured,
            expected: period.expected.as_deref(),
        };
        let estimate = output.tick(period.time, &fk, torques);
        assert_eq!(estimate, period.estimate, "period {k} at {} s", period.time);
    }
    assert!(next.next().is_none());
    assert!(estimator.locked_at().is_some());
}
