//! A relinearisation spread over profiles: the window's normal equations rebuilt at one
//! estimate, `solve.relinearise_per_profile` keyframes per profile, while the solves go on
//! with the ones they have. Done, the new ones take the old ones' place, so no profile pays
//! for the whole window. Under a finite budget a pass also folds ([`super::fold`]): it
//! adds the window's oldest keyframes to a copy of the folded quadratic and leaves them
//! out of the window's, and both take effect together when it is done; until then the
//! solves go on with the window that still holds them, so nothing counts twice.

use std::mem::swap;

use super::registrar::Calibrator;
use super::solve::Equations;

impl Calibrator {
    /// Starts a pass at the current estimate (unless one runs).
    pub(super) fn start_pass(&mut self) {
        self.start_pass_folding(0);
    }

    /// Starts a pass at the current estimate that also folds the window's oldest `fold`
    /// keyframes (unless one runs).
    pub(super) fn start_pass_folding(&mut self, fold: usize) {
        if self.pass.running() {
            return;
        }
        if fold > 0 && self.keyframes.folded == 0 {
            // θ_f: unused until the first fold takes effect.
            self.folded.at.copy_from(&self.state);
        }
        let p = &mut self.pass;
        p.next = Some(0);
        p.fold = fold.min(self.keyframes.closed.len());
        p.at.copy_from(&self.state);
        p.matrix.fill(0.0);
        p.rhs.fill(0.0);
        p.folded_matrix.copy_from(&self.folded.matrix);
        p.folded_rhs.copy_from(&self.folded.rhs);
    }

    /// Linearises up to `keyframes` more of the window for the running pass; at the end its
    /// normal equations replace the ones in use (and its folded quadratic the folded one,
    /// its keyframes leaving the window). Keyframes closed meanwhile join the pass too.
    pub(super) fn advance_pass(&mut self, keyframes: usize) {
        let Some(next) = self.pass.next else {
            return;
        };
        // The pass's buffers stand in for the ones in use while it linearises, so one
        // linearisation serves both (each swap exchanges a pointer, no copy).
        self.swap_pass();
        let end = next
            .saturating_add(keyframes)
            .min(self.keyframes.closed.len());
        let fold = self.pass.fold;
        if next < fold {
            // About θ_f: g_k(θ) + A_k (θ ⊖ θ_f), as `fold_oldest` at once.
            self.state.difference(&self.folded.at, &mut self.shift);
            for k in next..end.min(fold) {
                self.linearise(k, Equations::Folded);
            }
        }
        // At the pass's own point: no shift.
        self.shift.fill(0.0);
        for k in next.max(fold)..end {
            self.linearise(k, Equations::Window);
        }
        self.swap_pass();
        if end < self.keyframes.closed.len() {
            self.pass.next = Some(end);
            return;
        }
        // Done: the pass's equations take the place of those in use.
        self.pass.next = None;
        self.pass.replaces = false;
        swap(&mut self.lin_matrix, &mut self.pass.matrix);
        swap(&mut self.lin_rhs, &mut self.pass.rhs);
        self.linearised_at.copy_from(&self.pass.at);
        if fold > 0 {
            swap(&mut self.folded.matrix, &mut self.pass.folded_matrix);
            swap(&mut self.folded.rhs, &mut self.pass.folded_rhs);
            self.keyframes.drop_oldest(fold);
        }
    }

    /// Exchanges the estimate, the window's normal equations and the folded quadratic with
    /// the pass's.
    fn swap_pass(&mut self) {
        let p = &mut self.pass;
        swap(&mut self.state, &mut p.at);
        swap(&mut self.lin_matrix, &mut p.matrix);
        swap(&mut self.lin_rhs, &mut p.rhs);
        swap(&mut self.folded.matrix, &mut p.folded_matrix);
        swap(&mut self.folded.rhs, &mut p.folded_rhs);
    }
}
