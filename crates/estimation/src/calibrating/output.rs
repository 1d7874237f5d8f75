//! The output half: every period's correction C(q, τ; θ̂) from the θ̂ of the updates
//! applied by then, blended where θ̂ changed or a lock began, and the calibrated model
//! for the controller.

use std::sync::Arc;

use nalgebra::{Isometry3, Matrix6, UnitQuaternion, Vector3, Vector6};
use scanservo_control::FilteredPose;
use scanservo_kinematics::{Kinematics, Model, Result as KinResult};

use super::chain::ObjectChain;
use super::params::CalibrationParams;
use super::registrar::{CalibrationUpdate, Calibrator};
use super::state::ArmState;
use super::twist::{exp_small, log_small};
use crate::estimator::Output;
use crate::measurement::{Estimate, JointTorques};

/// The output half: the correction for every period from the θ̂ due by then.
pub(super) struct CalibratedOutput {
    pub(super) params: CalibrationParams,
    pub(super) chain: ObjectChain,
    /// θ̂ and the state of the last update applied; the unit twists of the joints whose
    /// compliance it has, and its errors deflected at the torque readings of the tick.
    pub(super) state: ArmState,
    pub(super) joint_twists: Vec<Vector6<f64>>,
    pub(super) deflected: Vec<Isometry3<f64>>,
    /// The torques the joints are deflected by.
    pub(super) torques: DeflectingTorques,
    pub(super) locked_at: Option<f64>,
    pub(super) covariance: Option<Matrix6<f64>>,
    /// The model's last prediction and its time, for the rates; whether θ̂ changed since;
    /// the part of a change of θ̂ not yet blended into the output (a left twist).
    pub(super) last: Option<(f64, Isometry3<f64>)>,
    pub(super) offset: Vector6<f64>,
    pub(super) rates: (Vector3<f64>, Vector3<f64>),
    pub(super) updated: bool,
    /// Whether `rates` are those of the interval up to the last tick (a tick without a
    /// change of θ̂ measured them): not when every tick brings a change (ticks no faster
    /// than the profiles, as a cell's joint states may come).
    pub(super) rates_fresh: bool,
    /// The correction last given (none before the first lock-on), and a lock-on's step
    /// from it with its time, blended in over [`LockOnBlend`] (`output.lock_on_time_constant`).
    pub(super) last_output: Isometry3<f64>,
    pub(super) lock_step: (f64, Vector6<f64>),
    /// The nominal model, and the calibrated one (the nominal with the errors Eᵢ, as of the
    /// last tick) for the controller.
    pub(super) nominal: Arc<Model>,
    pub(super) model: Model,
    /// The errors of `model`, following θ̂ (`output.model_time_constant`); the residual of the
    /// correction on top of it and its time, for its rates.
    pub(super) model_errors: Vec<Isometry3<f64>>,
    pub(super) last_residual: Option<(f64, Isometry3<f64>)>,
}

impl CalibratedOutput {
    /// The output of `registrar`, before any update, of the nominal model `nominal`.
    pub(super) fn new(registrar: &Calibrator, nominal: Arc<Model>) -> Self {
        Self {
            params: registrar.params,
            chain: registrar.predictor.chain,
            state: registrar.state.clone(),
            joint_twists: registrar.predictor.joint_twists.clone(),
            deflected: registrar.predictor.deflected.clone(),
            torques: DeflectingTorques::new(registrar.predictor.joint_twists.len()),
            locked_at: None,
            covariance: None,
            last: None,
            offset: Vector6::zeros(),
            last_output: Isometry3::identity(),
            lock_step: (0.0, Vector6::zeros()),
            rates: (Vector3::zeros(), Vector3::zeros()),
            updated: false,
            rates_fresh: false,
            model: (*nominal).clone(),
            nominal,
            model_errors: vec![Isometry3::identity(); registrar.state.errors.len()],
            last_residual: None,
        }
    }
}

impl Output<CalibrationUpdate> for CalibratedOutput {
    fn new_update(&self) -> CalibrationUpdate {
        CalibrationUpdate {
            state: self.state.clone(),
            changed: false,
            forgot: false,
            locked_at: None,
            covariance: None,
        }
    }

    fn apply(&mut self, update: &CalibrationUpdate) {
        self.state.copy_from(&update.state);
        self.updated |= update.changed;
        if update.forgot {
            self.last = None;
            self.rates_fresh = false;
            self.last_residual = None;
            self.offset = Vector6::zeros();
        }
        self.locked_at = update.locked_at;
        self.covariance = update.covariance;
    }

    fn calibrated_model(&self) -> Option<&Model> {
        (self.params.output.calibrated_control && self.locked_at.is_some()).then_some(&self.model)
    }

    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>, torques: JointTorques<'_>) -> Estimate {
        // Before the first lock-on nothing is known: no correction. With a lock-on blend,
        // a lock that was forgotten leaves its last correction held until the next.
        if self.locked_at.is_none() {
            return self.held();
        }
        let p = &self.params;
        let torques = self.torques.feed(
            time,
            p.compliance.time_constant,
            torques,
            p.compliance.feedforward,
        );
        // Where θ̂ changed and the rates are stale, the old θ̂'s prediction now (its errors
        // as deflected at the last tick) tells where the old model would be: no rates to
        // extrapolate it with.
        let old_now = if self.updated && !self.rates_fresh && self.last.is_some() {
            self.chain.correction(&self.deflected, nominal).ok()
        } else {
            None
        };
        self.state
            .deflected(&self.joint_twists, torques, &mut self.deflected);
        // A prediction that fails (a non-finite reading) keeps the last one: the plant's
        // state checks end the run with the culprit.
        let model = match self.chain.correction(&self.deflected, nominal) {
            Ok(p) => p,
            Err(_) => self.last.map_or(Isometry3::identity(), |(_, p)| p),
        };
        let blend = LockOnBlend {
            tau: self.params.output.lock_on_time_constant,
        };
        if self.last.is_none() && blend.tau > 0.0 {
            // A lock-on (a first one, or anew after a forgotten one): its step from the
            // correction given so far is blended in, not handed to the controller at once.
            self.lock_step = (time, log_small(&(self.last_output * model.inverse())));
        }
        self.advance(time, &model, old_now);
        let (lock_time, lock_step) = self.lock_step;
        let (left, left_rate) = blend.left(time - lock_time);
        let pose = exp_small(&(lock_step * left)) * exp_small(&self.offset) * model;
        let rate = |offset: &Vector6<f64>, tau: f64| {
            if tau > 0.0 {
                -offset / tau
            } else {
                Vector6::zeros()
            }
        };
        let decay = rate(&self.offset, self.params.output.time_constant) + lock_step * left_rate;
        self.last_output = pose;
        self.updated = false;
        self.last = Some((time, model));
        let correction = FilteredPose {
            pose,
            velocity: self.rates.0 + decay.fixed_rows::<3>(3),
            angular_velocity: self.rates.1 + decay.fixed_rows::<3>(0),
        };
        Estimate {
            correction,
            covariance: self.covariance,
            residual: if self.params.output.calibrated_control {
                self.follow_model(time, nominal, &pose).ok()
            } else {
                None
            },
        }
    }
}

impl CalibratedOutput {
    /// The correction before the first lock-on: none; with a lock-on blend, the last one
    /// held (a lock that was forgotten leaves it until the next).
    fn held(&self) -> Estimate {
        let held = if self.params.output.lock_on_time_constant > 0.0 {
            self.last_output
        } else {
            Isometry3::identity()
        };
        Estimate {
            correction: FilteredPose {
                pose: held,
                velocity: Vector3::zeros(),
                angular_velocity: Vector3::zeros(),
            },
            covariance: None,
            residual: None,
        }
    }

    /// The model's prediction `model` at `time` after the last one: where θ̂ changed, the
    /// step joins the offset still to blend in; else the rates of C(q(t); θ̂) are updated.
    /// `old_now` is the old θ̂'s prediction now where the rates are stale. The offset
    /// decays by `output.time_constant`.
    fn advance(&mut self, time: f64, model: &Isometry3<f64>, old_now: Option<Isometry3<f64>>) {
        let Some((t0, m0)) = self.last.filter(|(t0, _)| time > *t0) else {
            return;
        };
        let dt = time - t0;
        let rates = |to: &Isometry3<f64>| {
            // Rates of C(q(t); θ̂) at fixed θ̂, from m0 to `to`.
            let velocity = (to.translation.vector - m0.translation.vector) / dt;
            let angular = (to.rotation * m0.rotation.inverse()).scaled_axis() / dt;
            (velocity, angular)
        };
        if self.updated {
            // θ̂ changed: the output continues from where the old model would be now
            // (its last pose moved by its rates, or its prediction now where they are
            // stale), the step is blended in.
            let old_here = match old_now {
                Some(old) => {
                    self.rates = rates(&old);
                    self.rates_fresh = true;
                    old
                }
                None => {
                    let (v, w) = self.rates;
                    self.rates_fresh = false;
                    Isometry3::from_parts(
                        (m0.translation.vector + v * dt).into(),
                        UnitQuaternion::from_scaled_axis(w * dt) * m0.rotation,
                    )
                }
            };
            self.offset = log_small(&(exp_small(&self.offset) * old_here * model.inverse()));
        } else {
            self.rates = rates(model);
            self.rates_fresh = true;
        }
        let tau = self.params.output.time_constant;
        self.offset *= if tau > 0.0 { (-dt / tau).exp() } else { 0.0 };
    }
}

impl CalibratedOutput {
    /// The calibrated model for the controller moves toward θ̂ (a first-order lag of
    /// `output.model_time_constant` on each error twist): its dynamics are the controller's, and a
    /// step of them would be a step of the torques. Returns the correction `pose` on top of
    /// it, `pose · C(q; θ_model)⁻¹`, with its rates by difference. The joints' deflections
    /// stay in it: they change with the torques, which no fixed model has.
    pub(super) fn follow_model(
        &mut self,
        time: f64,
        nominal: &Kinematics<'_>,
        pose: &Isometry3<f64>,
    ) -> KinResult<FilteredPose> {
        let dt = self
            .last_residual
            .map_or(0.0, |(t0, _)| (time - t0).max(0.0));
        let tau = self.params.output.model_time_constant;
        let step = if tau > 0.0 {
            1.0 - (-dt / tau).exp()
        } else {
            1.0
        };
        // Before the first tick the model jumps to θ̂ (the lock-on's).
        let step = if self.last_residual.is_none() {
            1.0
        } else {
            step
        };
        for (m, e) in self.model_errors.iter_mut().zip(&self.state.errors) {
            *m *= exp_small(&(log_small(&(m.inverse() * e)) * step));
        }
        self.model
            .set_placement_errors(&self.nominal, &self.model_errors)?;
        let c_model = self.chain.correction(&self.model_errors, nominal)?;
        let residual = pose * c_model.inverse();
        let (velocity, angular_velocity) = match self.last_residual {
            Some((t0, r0)) if time > t0 => (
                (residual.translation.vector - r0.translation.vector) / (time - t0),
                (residual.rotation * r0.rotation.inverse()).scaled_axis() / (time - t0),
            ),
            _ => (Vector3::zeros(), Vector3::zeros()),
        };
        self.last_residual = Some((time, residual));
        Ok(FilteredPose {
            pose: residual,
            velocity,
            angular_velocity,
        })
    }
}

/// How a lock-on's step reaches the output: the part left of it after `s` seconds falls
/// as exp(-s/τ), lowered by a constant and scaled so that it ends at [`Self::SPAN`] time
/// constants, at a rate of e⁻⁴ of the first. A plain exponential never ends: an 18 mm
/// step of a lock at 0.23 s left 0.11 mm of it at T_init (docs/faults.md); the fast start
/// is kept, as a slow one holds the arm on the patch where it could not lock.
pub(super) struct LockOnBlend {
    pub(super) tau: f64,
}

impl LockOnBlend {
    /// Time constants until the blend ends.
    pub(super) const SPAN: f64 = 4.0;

    /// The fraction of the step left `s` seconds after the lock-on, and its rate (1/s);
    /// none without a blend.
    pub(super) fn left(&self, s: f64) -> (f64, f64) {
        if self.tau <= 0.0 || s >= Self::SPAN * self.tau {
            return (0.0, 0.0);
        }
        let floor = (-Self::SPAN).exp();
        let scale = 1.0 / (1.0 - floor);
        let e = (-s.max(0.0) / self.tau).exp();
        ((e - floor) * scale, -e * scale / self.tau)
    }
}

/// The torques the output deflects the joints by: the readings low-passed, as the
/// controller must not see the links' deflection at its own rate, which would feed the
/// links back through the springs (an elastic arm compensated with its exact stiffness is
/// unstable under the rigid controller, docs/faults.md). The low-pass lags a change of the
/// motion's torques by its time constant: where the loop expects torques, their high-pass
/// adds it back (a complementary filter, the two sum to one).
pub(super) struct DeflectingTorques {
    pub(super) torques: Vec<f64>,
    pub(super) measured_low: LowPass,
    pub(super) expected_low: LowPass,
}

impl DeflectingTorques {
    pub(super) fn new(n: usize) -> Self {
        Self {
            torques: vec![0.0; n],
            measured_low: LowPass::new(n),
            expected_low: LowPass::new(n),
        }
    }

    /// The torques of the tick at `time`, through low-passes of time constant `tau` (s);
    /// the expected torques' high-pass added if `feedforward`.
    pub(super) fn feed(
        &mut self,
        time: f64,
        tau: f64,
        torques: JointTorques<'_>,
        feedforward: bool,
    ) -> &[f64] {
        self.measured_low.feed(time, tau, torques.measured);
        self.torques.copy_from_slice(&self.measured_low.value);
        if let Some(expected) = torques.expected.filter(|_| feedforward) {
            self.expected_low.feed(time, tau, expected);
            let low = &self.expected_low.value;
            for ((t, e), l) in self.torques.iter_mut().zip(expected).zip(low) {
                *t += e - l;
            }
        }
        &self.torques
    }
}

/// A first-order low-pass of a vector sampled at irregular times; its first sample
/// passes unchanged.
pub(super) struct LowPass {
    pub(super) value: Vec<f64>,
    pub(super) at: Option<f64>,
}

impl LowPass {
    pub(super) fn new(n: usize) -> Self {
        Self {
            value: vec![0.0; n],
            at: None,
        }
    }

    /// The sample `x` at `time` through a time constant `tau` (s; 0 passes it unchanged).
    pub(super) fn feed(&mut self, time: f64, tau: f64, x: &[f64]) {
        let gain = match self.at {
            Some(t0) if tau > 0.0 => 1.0 - (-(time - t0).max(0.0) / tau).exp(),
            _ => 1.0,
        };
        for (f, x) in self.value.iter_mut().zip(x) {
            *f += gain * (x - *f);
        }
        self.at = Some(time);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The deflecting torques: without expected torques the readings' step rises as
    /// 1 - e^(-t/τ); with the readings expected exactly, the two filters sum to the
    /// readings themselves at every tick; a step the readings lag (a rotor's inertia) is
    /// passed at once, the readings' mean kept once it settles.
    #[test]
    fn deflecting_torques_are_a_complementary_filter() {
        let (tau, dt) = (0.05, 1e-3);
        let ticks = |f: &mut dyn FnMut(f64) -> ([f64; 2], Option<[f64; 2]>, bool)| {
            let mut torques = DeflectingTorques::new(2);
            (0..200)
                .map(|k| {
                    let t = k as f64 * dt;
                    let (measured, expected, feedforward) = f(t);
                    let expected = expected.as_ref().map(|e| e.as_slice());
                    let given = JointTorques {
                        measured: &measured,
                        expected,
                    };
                    let out = torques.feed(t, tau, given, feedforward);
                    (t, [out[0], out[1]])
                })
                .collect::<Vec<_>>()
        };
        let step = |t: f64| if t > 0.0 { 2.0 } else { 1.0 };
        for (t, out) in ticks(&mut |t| ([step(t), -3.0], Some([9.0, 9.0]), false)) {
            let exact = 2.0 - (-t / tau).exp();
            assert!((out[0] - exact).abs() < 1e-12 && (out[1] + 3.0).abs() < 1e-12);
            assert!(t == 0.0 || (out[0] - 1.0).abs() > 1e-3);
        }
        let wave = |t: f64| [(40.0 * t).sin() + 5.0, t * t];
        for (t, out) in ticks(&mut |t| (wave(t), Some(wave(t)), true)) {
            let m = wave(t);
            assert!((out[0] - m[0]).abs() < 1e-12 && (out[1] - m[1]).abs() < 1e-12);
        }
        // The readings lag the expected step by 20 ms (first order) and settle 0.1 lower.
        let lagging = |t: f64| 1.0 + 0.9 * (1.0 - (-t / 0.02).exp());
        for (t, out) in ticks(&mut |t| ([lagging(t), 0.0], Some([step(t), 0.0]), true)) {
            assert!(
                out[0] >= 1.0 + 0.7 * (t > 0.0) as u8 as f64,
                "{t}: {}",
                out[0]
            );
            if t > 0.19 {
                assert!((out[0] - 1.9).abs() < 0.03, "{t}: {}", out[0]);
            }
        }
    }

    /// The lock-on blend: all of the step at the lock-on, none from `SPAN` time constants
    /// on (and none without a blend), falling monotonically in between with the rate it
    /// states (central differences), starting at the exponential's pace (1/τ, within 2 %).
    #[test]
    fn a_lock_on_blend_starts_as_the_exponential_and_ends() {
        let blend = LockOnBlend { tau: 0.15 };
        let end = LockOnBlend::SPAN * blend.tau;
        assert!((blend.left(0.0).0 - 1.0).abs() < 1e-12);
        assert_eq!(blend.left(end), (0.0, 0.0));
        assert_eq!(blend.left(end + 1.0), (0.0, 0.0));
        assert_eq!(LockOnBlend { tau: 0.0 }.left(0.0), (0.0, 0.0));
        let start_rate = -blend.left(0.0).1 * blend.tau;
        assert!((1.0..1.02).contains(&start_rate), "{start_rate}");
        let h = 1e-6;
        let mut last = 1.0;
        for k in 1..600 {
            let s = k as f64 * 1e-3;
            let (left, rate) = blend.left(s);
            assert!(left < last && left >= 0.0, "{s}: {left}");
            if s + h < end {
                let fd = (blend.left(s + h).0 - blend.left(s - h).0) / (2.0 * h);
                assert!(
                    (fd - rate).abs() < 1e-6 * rate.abs().max(1.0),
                    "{s}: {fd} {rate}"
                );
            }
            last = left;
        }
        assert!(last < 2e-4, "{last} left at 0.599 s");
    }
}
