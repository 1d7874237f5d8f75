//! Folding: the closed keyframes that leave the window ([`KeyframeParams::window`]) become
//! one quadratic in the state, so the cost of a solve and the memory stay the same however
//! long the course. The state has no variable per keyframe (every keyframe measures the
//! same arm), so nothing needs marginalising: a folded keyframe's residual and Jacobian are
//! evaluated once, at the estimate when it leaves the window (after the window's keyframes
//! have moved the estimate past what it alone says), and kept as a quadratic about one
//! point θ_f, the estimate at the first fold. Evaluated at θ_f instead (first-estimate
//! Jacobians), the quadratic's error grows with the distance from an estimate of the
//! course's first second, and the tool's error with it (docs/estimation.md has both).
//! The window's keyframes are still relinearised at the estimate.
//!
//! [`KeyframeParams::window`]: super::params::KeyframeParams::window

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6};

use super::lock::Mode;
use super::registrar::Calibrator;
use super::solve::Equations;
use super::state::ArmState;
use super::twist::{adjoint, log_small};

impl Calibrator {
    /// The keyframes folded at a time: a quarter of the window.
    pub(super) fn fold_batch(&self) -> usize {
        (self.params.keyframes.window / 4).max(1)
    }

    /// Once the window holds a batch more than `keyframes.window`, folds its oldest batch
    /// and relinearises the rest at the estimate: at once for a registrar that keeps up (a
    /// pass over the next profiles, [`super::pass`], that ran is abandoned), under a
    /// finite budget in a pass that folds. Only
    /// keyframes a lock that is not forgotten any more made: those before the current
    /// lock, or all once it is confirmed ([`Self::lose_lock`] forgets the keyframes of one
    /// that is not). Whether the window was rebuilt at once.
    pub(super) fn fold_oldest(&mut self) -> bool {
        let batch = self.fold_batch();
        if self.keyframes.closed.len() < self.params.keyframes.window + batch {
            return false;
        }
        let foldable = match self.mode {
            Mode::Tracking(t) if !self.lock_confirmed(self.time) => t.lock.keyframes,
            Mode::Tracking(_) => usize::MAX,
            _ => self.keyframes.len(),
        };
        if self.keyframes.folded + batch > foldable {
            return false;
        }
        // Under a finite budget a pass folds them over the next profiles: at once, the
        // profile paid for the whole window (27 ms on a 2 m raster). A pass that only
        // relinearises starts again as one that folds too.
        if self.budget.bounded() {
            if !self.pass.folding() {
                self.pass.cancel();
                self.start_pass_folding(batch);
            }
            return false;
        }
        if self.keyframes.folded == 0 {
            self.folded.at.copy_from(&self.state);
        }
        // Each linearised at the estimate, about θ_f: g_k(θ) + A_k (θ ⊖ θ_f).
        self.state.difference(&self.folded.at, &mut self.shift);
        for k in 0..batch {
            self.linearise(k, Equations::Folded);
        }
        self.keyframes.drop_oldest(batch);
        self.relinearise();
        true
    }

    /// A slip `d` ([`Self::slipped`]) changes the state's variables: the mounting's error
    /// absorbs it (E_b' = E_b G⁻¹, G = T d T⁻¹, T the object on the tip), the slip state
    /// becomes d, and the slip before it is held at its estimate. Every keyframe so far came
    /// before it, so the quadratic of `which` (the folded keyframes', or the window's
    /// normal equations, instead of rebuilding them at once) changes variables
    /// ([`SlipChange::apply`]). Called before the state changes.
    pub(super) fn slip_variables(&mut self, d: &Isometry3<f64>, which: Equations) {
        let change = self.slip_change(d);
        let f = &mut self.folded;
        let quadratic = match which {
            Equations::Folded if self.keyframes.folded == 0 => return,
            Equations::Folded => Quadratic {
                at: &mut f.at,
                matrix: &mut f.matrix,
                rhs: &mut f.rhs,
            },
            Equations::Window => Quadratic {
                at: &mut self.linearised_at,
                matrix: &mut self.lin_matrix,
                rhs: &mut self.lin_rhs,
            },
        };
        change.apply(quadratic, &mut f.change, &mut f.product, &mut f.offset);
    }

    fn slip_change(&self, d: &Isometry3<f64>) -> SlipChange {
        SlipChange {
            d: *d,
            body: self.predictor.chain.bodies,
            slip_row: self.state.slip_row(),
            object_on_tip: self.predictor.chain.tip_placement * self.predictor.chain.iso_e_o,
            slip_now: self.state.slip,
        }
    }
}

/// A quadratic ½ xᵀ A x - gᵀ x in the state's chart about `at` (the folded keyframes', or
/// the window's).
struct Quadratic<'a> {
    at: &'a mut ArmState,
    matrix: &'a mut DMatrix<f64>,
    rhs: &'a mut DVector<f64>,
}

/// A slip `d`'s change of the state's variables: the mounting's block `body`, the slip's
/// first row `slip_row`, the object on the tip T, the slip estimated before it.
struct SlipChange {
    d: Isometry3<f64>,
    body: usize,
    slip_row: usize,
    object_on_tip: Isometry3<f64>,
    slip_now: Isometry3<f64>,
}

impl SlipChange {
    /// The quadratic `q` of keyframes before the slip in the new variables: its old ones x
    /// are those of the new ones y, x = M y + c to first order about its point (its
    /// mounting block E_b' exp(y_b) T d exp(y_s) T⁻¹ = E_b exp(x_b), x_b = Ad_{G⁻¹} y_b +
    /// Ad_T y_s; its old slip x_s = c_s, the estimate's), and ½ xᵀ A x - gᵀ x becomes
    /// A' = Mᵀ A M, g' = Mᵀ (g - A c) about its point moved the same way. `change`,
    /// `product`, `offset`: buffers of the state's size.
    fn apply(
        &self,
        q: Quadratic<'_>,
        change: &mut DMatrix<f64>,
        product: &mut DMatrix<f64>,
        offset: &mut DVector<f64>,
    ) {
        let (b, s0, t) = (self.body, self.slip_row, self.object_on_tip);
        let g = t * self.d * t.inverse();
        change.fill_with_identity();
        change
            .fixed_view_mut::<6, 6>(6 * b, 6 * b)
            .copy_from(&adjoint(&g.inverse()));
        change
            .fixed_view_mut::<6, 6>(6 * b, s0)
            .copy_from(&adjoint(&t));
        change
            .fixed_view_mut::<6, 6>(s0, s0)
            .copy_from(&Matrix6::zeros());
        offset.fill(0.0);
        offset
            .fixed_rows_mut::<6>(s0)
            .copy_from(&log_small(&(q.at.slip.inverse() * self.slip_now)));
        // g - A c, then Mᵀ (g - A c).
        q.rhs.gemv(-1.0, q.matrix, offset, 1.0);
        offset.gemv_tr(1.0, change, q.rhs, 0.0);
        q.rhs.copy_from(offset);
        // A M, then Mᵀ (A M).
        product.gemm(1.0, q.matrix, change, 0.0);
        q.matrix.gemm_tr(1.0, change, product, 0.0);
        q.at.errors[b] *= g.inverse();
        q.at.slip = self.d;
    }
}
