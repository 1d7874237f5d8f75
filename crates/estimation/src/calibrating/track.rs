//! Tracking: a registration gated against the prediction, joining the calibration or
//! counted as a miss; a lock lost, confirmed or forgotten; tracking started.

use nalgebra::{Isometry3, Point3};
use scanservo_icp::{Registration, register_from, translation_metric};

use super::lock::{
    Acquisition, LockStart, Misses, Mode, RECONVERGE_OFFSET, RMS_MEMORY, Tracking,
    UNCONFIRMED_MAX_ROTATION,
};
use super::registrar::{Calibrator, Placements, registration};
use super::slip::{SLIP_PROFILES, SlipEstimate};
use super::twist::log_small;
use crate::error::Result;
use crate::measurement::EstimatorEvent;

impl Calibrator {
    /// Whether the update by `reg` (predicted as `predicted`) left the prediction of its own
    /// capture farther from it than before, and beyond [`RECONVERGE_OFFSET`]: a solve that
    /// fitted the other keyframes (one closing, say) moved it by more than one ICP
    /// iteration closes, so the next profile's single iteration would not fit, every
    /// profile after it would be rejected for its RMS, and the state, updated by none of
    /// them, would never come back. A slip does not trigger it (the update before it was
    /// an ordinary one), so its profiles are still rejected and the slip detected.
    pub(super) fn moved_away(&mut self, reg: &Registration, predicted: &Isometry3<f64>) -> bool {
        let object = self.captured_object;
        let now = self.predict_placements(&object, false, Placements::Captured);
        let after = translation_metric(&(reg.transform * now.inverse()), &reg.centroid);
        let before = translation_metric(&(reg.transform * predicted.inverse()), &reg.centroid);
        after > RECONVERGE_OFFSET && after > before
    }

    /// The tracked profile of the capture in `captured` (at `time`, the tracking's state
    /// `tracking`), predicted as `predicted` (its Jacobian in `jac`): registered from the
    /// prediction, gated, and a slip being refined measured on.
    pub(super) fn track_profile(
        &mut self,
        tracking: Tracking,
        predicted: &Isometry3<f64>,
        sensor_origin: &Point3<f64>,
        time: f64,
    ) -> Result<(Registration, bool)> {
        // A lock not yet confirmed rests on a few keyframes: its prediction may be degrees
        // off along what they barely constrain, where one step from it leaves the thesis's
        // gate (3.21), and a profile after the lock-on moved the arm may lie farther from
        // it than one step closes. A registrar that keeps up forgets such a lock and finds
        // a better one within milliseconds (keeping it cost 6 of 40 random `realistic`
        // scenarios their 0.1 mm); under a finite budget an acquisition takes hundreds of
        // profiles, so there the young lock is kept: its rotation's gate wider, a miss
        // iterated to convergence, the RMS test and the χ² gate judging the fit.
        let young = self.budget.bounded() && !self.lock_confirmed(time);
        let missed = tracking.misses.rejected + tracking.misses.failed > 0;
        let mut icp = if tracking.prediction_moved || (missed && young) {
            self.reconverge
        } else {
            self.icp
        };
        if young {
            icp.max_rotation = icp.max_rotation.max(UNCONFIRMED_MAX_ROTATION);
        }
        // Along the beams only once a lock held (`tracking.confirm_lock`): until then the
        // prediction may be millimetres off, where the beams meet the model far from the
        // points and the one step slides to a wrong fit (docs/icp.md).
        let held = self
            .locked_at
            .is_some_and(|t| time - t >= self.params.tracking.confirm_lock);
        if !held {
            icp.variant = icp.variant.with_closest_points();
        }
        // Reconverging goes on with the next profile where the budget ends it.
        icp.max_iterations = self
            .budget
            .iterations(&self.spent, self.points.len(), &icp, icp.max_iterations)
            .max(1);
        let reg = register_from(
            &self.target,
            &self.points,
            sensor_origin,
            predicted,
            &icp,
            &mut self.ws,
        )
        .map_err(|source| registration(time, source))?;
        self.spent.add_registration(&reg, self.points.len(), &icp);
        // The slip the prediction held, before this profile's update moves it.
        let slip_before = tracking
            .slip_refining
            .is_some()
            .then(|| log_small(&self.state.slip));
        let accepted = if missed && young && self.supersedes_lock(&reg, predicted) {
            self.relock(&reg, time)?;
            true
        } else {
            self.track(&reg, predicted, sensor_origin, time)?
        };
        if let Some(slip_before) = slip_before.filter(|_| accepted) {
            self.refine_slip(predicted, &slip_before, sensor_origin, time)?;
        }
        Ok((reg, accepted))
    }

    /// Whether `reg`, a young lock's registration of a profile after a miss, iterated to
    /// convergence from the prediction `predicted`, shows that the lock-on was off: it
    /// passes the acquisition's lock-on test ([`Self::passes_lock_on`]) and the tracking's
    /// χ² gate, and lies farther from the
    /// prediction than one iteration closes ([`RECONVERGE_OFFSET`]). Under a finite budget
    /// a lock-on comes from an attempt spread over profiles on a subset of the points and
    /// can sit a fraction of a millimetre off along what its profile barely constrains;
    /// its prediction then misses every other profile, each reconverged one pulls the
    /// estimate a little, and the lock-on's keyframe holds it back (the misses at the
    /// course's start of docs/performance.md). A registrar that keeps up loses such a lock
    /// and acquires a better one; this one locks on again from the better fit it has. Only
    /// where the keyframes before the lock are few enough to relinearise within the
    /// profile (`solve.relinearise_per_profile`): the lock-on's solve needs them.
    pub(super) fn supersedes_lock(
        &mut self,
        reg: &Registration,
        predicted: &Isometry3<f64>,
    ) -> bool {
        let Mode::Tracking(tracking) = self.mode else {
            return false;
        };
        self.passes_lock_on(reg)
            && tracking.lock.keyframes <= self.params.solve.relinearise_per_profile
            && translation_metric(&(reg.transform * predicted.inverse()), &reg.centroid)
                > RECONVERGE_OFFSET
            && self.innovation_chi2(reg, predicted) <= self.params.tracking.gate_chi2
    }

    /// A young lock's lock-on superseded by `reg` (see [`Self::supersedes_lock`]): the
    /// lock's keyframes and estimate forgotten, and the lock-on's update made again from
    /// `reg`, a lock-on at `time`.
    pub(super) fn relock(&mut self, reg: &Registration, time: f64) -> Result<()> {
        let Mode::Tracking(Tracking { lock, .. }) = self.mode else {
            return Ok(());
        };
        self.forget_lock(lock);
        // As an acquisition's lock-on: its update iterates from the state before the lock.
        self.mode = Mode::Acquiring(Acquisition::default());
        let object = self.captured_object;
        let predicted = self.predict_placements(&object, true, Placements::Captured);
        self.event = Some(EstimatorEvent::LockedOn);
        self.start_tracking(Some((reg, &predicted)), time)
    }

    /// The tracking state (the mode is [`Mode::Tracking`] wherever this is called).
    fn tracking(&mut self) -> Option<&mut Tracking> {
        match &mut self.mode {
            Mode::Tracking(tracking) => Some(tracking),
            _ => None,
        }
    }

    /// A tracked registration `reg` of the capture in `captured` (at `time`), with the
    /// model's prediction `predicted` for it and that prediction's Jacobian in `jac`: gated
    /// against it, then joins the calibration. θ̂ does not change with time, only the
    /// configuration does, so a result that takes effect late (`[loop] icp_latency`) has
    /// updated it exactly as at its capture.
    pub(super) fn track(
        &mut self,
        reg: &Registration,
        predicted: &Isometry3<f64>,
        sensor_origin: &Point3<f64>,
        time: f64,
    ) -> Result<bool> {
        let good = reg.status.has_estimate();
        // A fit far worse than a lock-on's, or than the recent ones, is not the profile of
        // the predicted pose. The recent ones count as no better than the noise that
        // `acquisition.lock_rms` assumes (a third of it): a noise-free profile's RMS of micrometres
        // varies by more than the ratio.
        let ratio = self.params.tracking.rms_ratio;
        let fits = reg.rms <= ratio * self.params.acquisition.lock_rms
            && self.rms_level.is_none_or(|level| {
                reg.rms <= ratio * level.max(self.params.acquisition.lock_rms / 3.0)
            });
        if good && fits && self.innovation_chi2(reg, predicted) <= self.params.tracking.gate_chi2 {
            self.update(reg, predicted)?;
            let moved = self.moved_away(reg, predicted);
            let level = self.rms_level.get_or_insert(reg.rms);
            *level += (reg.rms - *level) / RMS_MEMORY;
            if let Some(tracking) = self.tracking() {
                tracking.prediction_moved = moved;
                tracking.misses = Misses::default();
            }
            return Ok(true);
        }
        if let Some(tracking) = self.tracking() {
            if good {
                tracking.misses.rejected += 1;
            } else {
                tracking.misses.failed += 1;
            }
        }
        let confirmed = self.lock_confirmed(time);
        if confirmed && self.watch_for_slip(predicted, sensor_origin, time)? {
            return Ok(false);
        }
        let lose_lock_after = self.params.tracking.lose_lock_after;
        let Some(tracking) = self.tracking() else {
            return Ok(false);
        };
        // While a slip is being measured only the profiles that fit neither way count.
        let m = tracking.misses;
        let misses = if confirmed && m.slip.count < SLIP_PROFILES {
            m.slip.failures
        } else {
            m.rejected + m.failed
        };
        if misses >= lose_lock_after {
            tracking.misses = Misses::default();
            self.event = Some(EstimatorEvent::LockLost {
                rejected: m.rejected,
                failed: m.failed,
            });
            self.lose_lock(time);
        }
        Ok(false)
    }

    /// `tracking.lose_lock_after` registrations in a row failed: acquire again from the prediction.
    /// A lock that held for less than `tracking.confirm_lock` was most likely a wrong minimum that
    /// passed the lock-on test: its keyframes and its estimate are forgotten (kept, they
    /// pull every later solve toward it; on one random scenario the estimate then ran off
    /// by metres). A lock that held longer keeps what it learnt, and the next lock-on
    /// measures whether the workpiece moved.
    pub(super) fn lose_lock(&mut self, time: f64) {
        let Mode::Tracking(Tracking { lock, .. }) = self.mode else {
            return;
        };
        let confirmed = self.lock_confirmed(time);
        self.mode = Mode::Acquiring(Acquisition {
            relock: confirmed,
            ..Acquisition::default()
        });
        if !confirmed {
            self.forget_lock(lock);
        }
    }

    /// Forgets the lock that began at `lock`: the keyframes since and the estimate, back to
    /// the state before its lock-on.
    fn forget_lock(&mut self, lock: LockStart) {
        self.keyframes.truncate(lock.keyframes);
        self.state.copy_from(&self.state_at_lock);
        self.locked_at = lock.locked_at;
        self.covariance = None;
        self.forgot = true;
        // Under a finite budget the window's equations are rebuilt over the next profiles
        // (no solve runs before the next lock-on, which finishes the pass first): at once,
        // this profile paid for the whole window.
        if self.budget.bounded() {
            self.pass.cancel();
            self.start_pass();
            self.pass.replaces = true;
        } else {
            self.relinearise();
        }
    }

    /// An acquired registration passed the lock-on test: tracking starts from it. After a
    /// confirmed lock was lost (`relock`), the workpiece may have moved in its holder: the
    /// move is measured first ([`Self::measure_slip`]; its prior keeps what the profiles
    /// barely constrain at the prediction).
    pub(super) fn lock_on(
        &mut self,
        relock: bool,
        reg: &Registration,
        predicted: &Isometry3<f64>,
        sensor_origin: &Point3<f64>,
        time: f64,
    ) -> Result<()> {
        if relock {
            self.measure_slip(SlipEstimate::default(), predicted, sensor_origin, time)?;
            return Ok(());
        }
        self.event = Some(EstimatorEvent::LockedOn);
        self.start_tracking(Some((reg, predicted)), time)
    }

    /// Tracking starts, from `first` if given: a registration and the prediction of its
    /// capture (the lock-on's update, with the lock-on's iterations).
    pub(super) fn start_tracking(
        &mut self,
        first: Option<(&Registration, &Isometry3<f64>)>,
        time: f64,
    ) -> Result<()> {
        let lock = LockStart {
            time,
            keyframes: self.keyframes.len(),
            locked_at: self.locked_at,
        };
        self.state_at_lock.copy_from(&self.state);
        if let Some((reg, predicted)) = first {
            self.update(reg, predicted)?;
        }
        self.locked_at.get_or_insert(time);
        self.mode = Mode::Tracking(Tracking {
            lock,
            misses: Misses::default(),
            prediction_moved: false,
            slip_refining: None,
        });
        Ok(())
    }

    /// Whether the lock tracked now has held for `tracking.confirm_lock`: then a profile that does
    /// not fit may be a slip's (before, the lock may have been a wrong minimum's).
    pub(super) fn lock_confirmed(&self, time: f64) -> bool {
        matches!(self.mode, Mode::Tracking(t) if time - t.lock.time >= self.params.tracking.confirm_lock)
    }
}
