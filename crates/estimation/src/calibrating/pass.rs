//! A relinearisation spread over profiles: the window's normal equations rebuilt at one
//! estimate, `solve.relinearise_per_profile` keyframes per profile, while the solves go on
//! with the ones they have; the fold of the window's oldest batch goes with it. Done, the
//! new ones take the old ones' place, so no profile pays for the whole window.

use std::mem::swap;

use super::registrar::Calibrator;

impl Calibrator<'_> {
    /// Starts a pass at the current estimate that also folds the window's oldest `fold`
    /// keyframes (unless one runs).
    pub(super) fn start_pass(&mut self, fold: usize) {
        let p = &mut self.pass;
        if p.next.is_some() {
            return;
        }
        p.next = Some(0);
        p.fold = fold;
        p.at.copy_from(&self.state);
        p.matrix.fill(0.0);
        p.rhs.fill(0.0);
        if fold > 0 {
            p.folded_matrix.copy_from(&self.folded.matrix);
            p.folded_rhs.copy_from(&self.folded.rhs);
            // The first fold sets the quadratic's point.
            let about = if self.keyframes.folded == 0 {
                &self.state
            } else {
                &self.folded.at
            };
            p.folded_at.copy_from(about);
        }
    }

    /// Linearises up to `keyframes` more of the window for the running pass; at the end its
    /// normal equations and folded quadratic replace the ones in use and the folded
    /// keyframes leave the window. Keyframes closed meanwhile join the pass too.
    pub(super) fn advance_pass(&mut self, keyframes: usize) {
        let Some(mut next) = self.pass.next else {
            return;
        };
        // The pass's buffers stand in for the ones in use while it linearises, so one
        // linearisation serves both (each swap exchanges a pointer, no copy).
        self.swap_pass();
        let end = next
            .saturating_add(keyframes)
            .min(self.keyframes.closed.len());
        for k in next..end {
            if k < self.pass.fold {
                self.fold(k);
            } else {
                // At the pass's own point: no shift.
                self.shift.fill(0.0);
                self.linearise(k);
            }
        }
        next = end;
        self.swap_pass();
        if next < self.keyframes.closed.len() {
            self.pass.next = Some(next);
            return;
        }
        // Done: the pass's equations take the place of those in use.
        self.pass.next = None;
        let p = &mut self.pass;
        swap(&mut self.lin_matrix, &mut p.matrix);
        swap(&mut self.lin_rhs, &mut p.rhs);
        self.linearised_at.copy_from(&p.at);
        if p.fold > 0 {
            swap(&mut self.folded.matrix, &mut p.folded_matrix);
            swap(&mut self.folded.rhs, &mut p.folded_rhs);
            self.folded.at.copy_from(&p.folded_at);
            self.keyframes.drop_oldest(p.fold);
        }
    }

    /// Exchanges the estimate, the window's normal equations and the folded quadratic with
    /// the pass's.
    fn swap_pass(&mut self) {
        let p = &mut self.pass;
        swap(&mut self.state, &mut p.at);
        swap(&mut self.lin_matrix, &mut p.matrix);
        swap(&mut self.lin_rhs, &mut p.rhs);
        swap(&mut self.folded.at, &mut p.folded_at);
        swap(&mut self.folded.matrix, &mut p.folded_matrix);
        swap(&mut self.folded.rhs, &mut p.folded_rhs);
    }
}
