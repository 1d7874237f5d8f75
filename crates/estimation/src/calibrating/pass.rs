//! A relinearisation spread over profiles: the window's normal equations rebuilt at one
//! estimate, `solve.relinearise_per_profile` keyframes per profile, while the solves go on
//! with the ones they have. Done, the new ones take the old ones' place, so no profile pays
//! for the whole window.

use std::mem::swap;

use super::registrar::Calibrator;
use super::solve::Equations;

impl Calibrator<'_> {
    /// Starts a pass at the current estimate (unless one runs).
    pub(super) fn start_pass(&mut self) {
        let p = &mut self.pass;
        if p.next.is_some() {
            return;
        }
        p.next = Some(0);
        p.at.copy_from(&self.state);
        p.matrix.fill(0.0);
        p.rhs.fill(0.0);
    }

    /// Linearises up to `keyframes` more of the window for the running pass; at the end its
    /// normal equations replace the ones in use. Keyframes closed meanwhile join the pass
    /// too.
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
        // At the pass's own point: no shift.
        self.shift.fill(0.0);
        for k in next..end {
            self.linearise(k, Equations::Window);
        }
        self.swap_pass();
        if end < self.keyframes.closed.len() {
            self.pass.next = Some(end);
            return;
        }
        // Done: the pass's equations take the place of those in use.
        self.pass.next = None;
        swap(&mut self.lin_matrix, &mut self.pass.matrix);
        swap(&mut self.lin_rhs, &mut self.pass.rhs);
        self.linearised_at.copy_from(&self.pass.at);
    }

    /// Exchanges the estimate and the window's normal equations with the pass's.
    fn swap_pass(&mut self) {
        let p = &mut self.pass;
        swap(&mut self.state, &mut p.at);
        swap(&mut self.lin_matrix, &mut p.matrix);
        swap(&mut self.lin_rhs, &mut p.rhs);
    }
}
