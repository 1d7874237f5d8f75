//! Gauss-Newton on the prior, the folded keyframes ([`super::fold`]), the window of closed
//! keyframes (kept at one linearisation point, relinearised when the estimate moved) and
//! the open keyframe.

use std::ops::Range;

use nalgebra::{Cholesky, DMatrix, DVector, Isometry3, Matrix6};
use scanservo_icp::Registration;

use super::keyframe::{Keyframe, capped};
use super::lock::Mode;
use super::normal_equations::add_normal_equations;
use super::registrar::{Calibrator, Placements};
use super::twist::{adjoint, covariance_at_origin, information_at_origin, log_small};
use crate::error::{EstimationError, Result};

/// Which normal equations a keyframe's linearisation joins: the window's or the folded
/// quadratic's.
#[derive(Clone, Copy)]
pub(super) enum Equations {
    Window,
    Folded,
}

/// The largest entry of one Gauss-Newton step (rad or m).
pub(super) const MAX_STEP: f64 = 0.05;

/// Once keyframes are folded, while a pass rebuilds the window's normal equations, how
/// far (in multiples of `solve.relinearise_after`) the estimate may move from the point
/// they were linearised at: the equations in use hold only near it (shifted to first
/// order), and the folded keyframes' never move. On a fast sweep (`tests/long_sweep.rs`)
/// the estimate, unbounded, ran off along a weakly constrained direction after the first
/// fold and the lock was lost; with the default window, 5 let its errors grow with every
/// fold until the lock was lost at the fifth, 2 kept them within 0.016 mm, 1 within
/// 0.010 mm through five folds, as the window rebuilt at once does. Before the first fold
/// every keyframe is in the pass and no such run-off was seen; bounded there too (at 5),
/// the random scenarios of docs/performance.md did no better.
pub(super) const PASS_REACH: f64 = 1.0;

impl Calibrator {
    /// A registration `reg` of the profile of the last capture (`captured`) and the model's
    /// prediction `predicted` for it: it joins the open keyframe, or closes it and opens the
    /// next one when it shows new surface; then the estimate is solved again.
    pub(super) fn update(&mut self, reg: &Registration, predicted: &Isometry3<f64>) -> Result<()> {
        // The window's equations still hold a forgotten lock's keyframes: the pass that
        // rebuilds them finishes first.
        if self.pass.replaces {
            self.advance_pass(usize::MAX);
        }
        let p = self.params;
        let info = information_at_origin(reg, reg.rms.max(p.keyframes.min_sigma));
        let nominal_object = self.captured_object;
        // Joins the open keyframe if it shows the same patch and the model moves it there
        // by little (H' = H C(q)⁻¹ C(q_ref)): a transport the model would get wrong by more
        // than a fraction of the bias floor would feed the estimate back into its data.
        let transport = self.keyframes.open.map(|k| {
            let c_ref = self.predict_placements(&k.nominal_object, false, Placements::Open);
            (k, predicted.inverse() * c_ref)
        });
        let joins = transport.filter(|(k, moved)| {
            let (dw, dv) = (moved.rotation.angle(), moved.translation.vector.norm());
            (reg.centroid - k.centroid).norm() < p.keyframes.correlation_length
                && dv < p.keyframes.max_transport
                && dw * p.keyframes.correlation_length < p.keyframes.max_transport
        });
        if let (Some((_, moved)), Some(open)) = (joins, self.keyframes.open.as_mut()) {
            let d = log_small(&(reg.transform * moved * open.reference.inverse()));
            open.info_sum += info;
            open.weighted_sum += info * d;
        } else {
            self.close_keyframe();
            let keyframe = Keyframe::new(reg, nominal_object, info);
            self.keyframes
                .open_at(keyframe, &self.captured, &self.captured_torques);
        }
        let iterations = if matches!(self.mode, Mode::Tracking(_)) {
            p.solve.update_iterations
        } else {
            // The lock-on: from the prior, which may be far.
            4 * p.solve.update_iterations.max(5)
        };
        self.solve(iterations)?;
        self.changed = true;
        Ok(())
    }

    /// The χ² of a registration against the prediction: its innovation r = log(H C⁻¹) over
    /// the registration's covariance (bias floor included) plus the prediction's,
    /// `rᵀ (W⁻¹ + J Λ⁻¹ Jᵀ)⁻¹ r = rᵀ W (1 + S W)⁻¹ r`, S = J Λ⁻¹ Jᵀ from the last solve's
    /// Cholesky factor and the prediction's Jacobian in `jac` (both left by the last solve
    /// and prediction). A registration that slid to a wrong minimum within the gates
    /// (3.21) is far out.
    pub(super) fn innovation_chi2(
        &mut self,
        reg: &Registration,
        predicted: &Isometry3<f64>,
    ) -> f64 {
        let info = information_at_origin(reg, reg.rms.max(self.params.keyframes.min_sigma));
        let (_, w) = capped(&info, &covariance_at_origin(&self.bias, &reg.centroid));
        // X = L⁻¹ Jᵀ with Λ = L Lᵀ (the factor `work` holds after a solve): S = Xᵀ X.
        self.gate.tr_copy_from(&self.predictor.jac);
        if self.keyframes.open.is_none() || !self.work.solve_lower_triangular_mut(&mut self.gate) {
            return 0.0;
        }
        let s = Matrix6::from_fn(|i, j| self.gate.column(i).dot(&self.gate.column(j)));
        // The prediction's covariance, reordered to [v; ω] for the `Estimate`.
        self.covariance = Some(Matrix6::from_fn(|i, j| s[((i + 3) % 6, (j + 3) % 6)]));
        let r = log_small(&(reg.transform * predicted.inverse()));
        let m = (Matrix6::identity() + s * w)
            .try_inverse()
            .map_or(Matrix6::zeros(), |g| w * g);
        r.dot(&(m * r))
    }

    /// Moves the open keyframe to the closed ones and adds it to the window's normal
    /// equations; once the window is full, a pass starts that folds its oldest.
    pub(super) fn close_keyframe(&mut self) {
        if !self.keyframes.close(&self.bias) {
            return;
        }
        // A fold at once rebuilt the window, the new keyframe with it.
        if !self.fold_oldest() && !self.relinearise_if_moved() {
            self.linearise(self.keyframes.closed.len() - 1, Equations::Window);
        }
    }

    /// Rebuilds the window's normal equations at the current estimate if it has moved from
    /// their linearisation point by more than `solve.relinearise_after`: at once (true) if
    /// the window has no more keyframes than one profile relinearises
    /// (`solve.relinearise_per_profile`) or keyframes have been folded, else in a pass
    /// over the next profiles ([`super::pass`]). Otherwise, and meanwhile, leaves that
    /// difference in `shift`.
    /// Checked after every Gauss-Newton step: along the weakly observed combinations a few
    /// steps can take the estimate far (0.05 at a time, seen at the start of a course,
    /// where the window is short), where the kept normal equations no longer describe the
    /// keyframes and the iteration diverged.
    pub(super) fn relinearise_if_moved(&mut self) -> bool {
        self.state.difference(&self.linearised_at, &mut self.shift);
        if self.reach(&self.shift) <= self.params.solve.relinearise_after {
            return false;
        }
        // Spread over profiles; once keyframes are folded, the solves meanwhile kept near
        // the equations' point ([`PASS_REACH`]).
        let spread = self.keyframes.closed.len() > self.params.solve.relinearise_per_profile;
        if spread {
            self.start_pass();
            return false;
        }
        // A fold running over profiles (under a finite budget) is finished first, so that
        // a window moving on at once does not keep it from ever taking effect.
        if self.pass.folding() {
            self.advance_pass(usize::MAX);
        }
        self.relinearise();
        true
    }

    /// Rebuilds the window's normal equations at the current estimate, at once (a pass
    /// that ran is abandoned).
    pub(super) fn relinearise(&mut self) {
        self.pass.cancel();
        self.pass.replaces = false;
        self.lin_matrix.fill(0.0);
        self.lin_rhs.fill(0.0);
        self.linearised_at.copy_from(&self.state);
        self.shift.fill(0.0);
        for k in 0..self.keyframes.closed.len() {
            self.linearise(k, Equations::Window);
        }
    }

    /// Adds the window's keyframe `k`, linearised at the current estimate θ, to the normal
    /// equations `into` kept at θ_lin (`shift` = θ ⊖ θ_lin: the window's linearisation
    /// point, or the folded quadratic's): its gradient there is g_k(θ) + A_k (θ ⊖ θ_lin) to
    /// first order.
    pub(super) fn linearise(&mut self, k: usize, into: Equations) {
        self.spent.keyframes += 1;
        let m = self.keyframes.closed[k].measurement;
        let (c, tail) = self.keyframe_prediction(k);
        let r = log_small(&(m.reference * c.inverse()));
        let moved = &self.predictor.jac * &self.shift;
        let (matrix, rhs) = match into {
            Equations::Window => (&mut self.lin_matrix, &mut self.lin_rhs),
            Equations::Folded => (&mut self.folded.matrix, &mut self.folded.rhs),
        };
        add_normal_equations(
            &self.predictor.jac,
            self.predictor.chain.bodies + 1,
            tail,
            &m.info,
            &(m.info * (r + moved) + m.rhs),
            &mut self.weighted_jac,
            matrix,
            rhs,
        );
    }

    /// Gauss-Newton on the prior, the closed keyframes (linearised at `linearised_at`) and
    /// the open keyframe (exactly, at each iterate): `iterations` passes at most.
    pub(super) fn solve(&mut self, iterations: usize) -> Result<()> {
        let Some(open) = self.keyframes.open else {
            return Ok(());
        };
        let m = open.measurement(&self.bias);
        let p = self.params;
        for _ in 0..iterations {
            self.spent.solves += 1;
            // The prior's, the folded and the window's keyframes' gradient at the iterate,
            // from their quadratic models: -Λ₀ (θ ⊖ θ₀), g_f - A_f (θ ⊖ θ_f) and
            // g_lin - A_lin (θ ⊖ θ_lin).
            self.state.difference(&self.prior, &mut self.shift);
            self.rhs.gemv(-1.0, &self.prior_info, &self.shift, 0.0);
            self.work.copy_from(&self.prior_info);
            if self.keyframes.folded > 0 {
                self.state.difference(&self.folded.at, &mut self.shift);
                self.rhs += &self.folded.rhs;
                self.rhs.gemv(-1.0, &self.folded.matrix, &self.shift, 1.0);
                self.work += &self.folded.matrix;
            }
            self.state.difference(&self.linearised_at, &mut self.shift);
            self.rhs += &self.lin_rhs;
            self.rhs.gemv(-1.0, &self.lin_matrix, &self.shift, 1.0);
            self.work += &self.lin_matrix;
            // The open keyframe: r = log(H C⁻¹), r(θ + δ) ≈ r - J δ.
            let c = self.predict_placements(&open.nominal_object, true, Placements::Open);
            let r = log_small(&(m.reference * c.inverse()));
            let c0 = 6 * self.state.errors.len();
            add_normal_equations(
                &self.predictor.jac,
                self.predictor.chain.bodies + 1,
                c0..c0 + self.predictor.joint_twists.len(),
                &m.info,
                &(m.info * r + m.rhs),
                &mut self.weighted_jac,
                &mut self.work,
                &mut self.rhs,
            );
            self.info.copy_from(&self.work);
            self.solve_work()?;
            let step = self.reach(&self.rhs);
            // A trust region: no real arm's error moves by more in one step, and a step
            // beyond the linearisation's reach can only diverge.
            let mut scale = (MAX_STEP / step).min(1.0);
            if self.pass.running() && self.keyframes.folded > 0 {
                // `shift` = θ ⊖ θ_lin still; the reach is a norm, so this bounds the next.
                let room = PASS_REACH * p.solve.relinearise_after - self.reach(&self.shift);
                scale = scale.min(room.max(0.0) / step);
                if scale == 0.0 {
                    break;
                }
            }
            self.state.step(&self.rhs, scale);
            self.relinearise_if_moved();
            if step < 1e-12 {
                break;
            }
        }
        Ok(())
    }

    /// The correction the window's keyframe `k` predicts, its Jacobian in `jac`, and the
    /// columns after the twists' that it has: through the last slip if it came before it.
    pub(super) fn keyframe_prediction(&mut self, k: usize) -> (Isometry3<f64>, Range<usize>) {
        let object = self.keyframes.closed[k].nominal_object;
        let c = self.predict_placements(&object, true, Placements::Closed(k));
        let c0 = 6 * self.state.errors.len();
        if self.keyframes.before_slip(k) {
            let slip = self.state.slip;
            (self.before_slip(&c, &slip), c0..self.rhs.len())
        } else {
            (c, c0..c0 + self.predictor.joint_twists.len())
        }
    }

    /// The correction before the last slip `slip` (d) of a correction `c` the errors give
    /// now, d⁻¹ c, with the Jacobian in `jac` turned to it: Ad_{d⁻¹} J in the arm's columns,
    /// -1 in the slip's (d ← d exp(δ) moves d⁻¹ c by exp(-δ) on the left).
    pub(super) fn before_slip(
        &mut self,
        c: &Isometry3<f64>,
        slip: &Isometry3<f64>,
    ) -> Isometry3<f64> {
        let d_inv = slip.inverse();
        let a = adjoint(&d_inv);
        let (c0, s0) = (6 * self.state.errors.len(), self.state.slip_row());
        for col in (0..6 * (self.predictor.chain.bodies + 1)).chain(c0..s0) {
            let turned = a * self.predictor.jac.column(col);
            self.predictor.jac.column_mut(col).copy_from(&turned);
        }
        self.predictor
            .jac
            .fixed_view_mut::<6, 6>(0, s0)
            .copy_from(&-Matrix6::identity());
        d_inv * c
    }

    /// [`Self::predict_chain`] at a keyframe's configuration.
    pub(super) fn predict_placements(
        &mut self,
        nominal_object: &Isometry3<f64>,
        jacobian: bool,
        which: Placements,
    ) -> Isometry3<f64> {
        let (parents, torques) = match which {
            Placements::Open => self.keyframes.open_configuration(),
            Placements::Closed(k) => self.keyframes.closed_configuration(k),
            Placements::Captured => (&self.captured[..], &self.captured_torques[..]),
        };
        self.predictor
            .predict(&self.state, parents, torques, nominal_object, jacobian)
    }

    /// How far a change `d` of the state (in its chart) moves the arm: its largest entry
    /// (rad or m), a compliance's times its joint's effort limit (the largest deflection it
    /// changes).
    pub(super) fn reach(&self, d: &DVector<f64>) -> f64 {
        let c0 = 6 * self.state.errors.len();
        let s0 = self.state.slip_row();
        let twists = d.rows(0, c0).amax().max(d.rows(s0, 6).amax());
        (c0..s0)
            .zip(&self.torque_limits)
            .fold(twists, |m, (k, limit)| m.max((d[k] * limit).abs()))
    }

    /// Solves `work · x = rhs` in place (x in `rhs`) by Cholesky, keeping the buffer.
    pub(super) fn solve_work(&mut self) -> Result<()> {
        let work = std::mem::replace(&mut self.work, DMatrix::zeros(0, 0));
        let dim = self.rhs.len();
        match Cholesky::new(work) {
            Some(ch) => {
                ch.solve_mut(&mut self.rhs);
                self.work = ch.unpack();
                Ok(())
            }
            None => {
                self.work = DMatrix::zeros(dim, dim);
                Err(EstimationError::NotPositiveDefinite { time: self.time })
            }
        }
    }
}
