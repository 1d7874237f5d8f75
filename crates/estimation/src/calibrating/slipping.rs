//! A slip of the workpiece in its holder: watched for after a confirmed lock, measured
//! over the profiles after it, refined, and folded into the state.

use nalgebra::{Isometry3, Matrix6, Point3, Vector6};
use scanservo_icp::{IcpParams, Registration, Status, register_from};

use super::lock::{Acquisition, Mode, Tracking};
use super::registrar::{Calibrator, registration};
use super::slip::{SLIP_ITERATIONS, SLIP_PROFILES, SLIP_REFINE_PROFILES, SlipEstimate};
use super::solve::Equations;
use super::twist::{adjoint, covariance_at_origin, exp_small, information_at_origin, log_small};
use crate::error::Result;
use crate::measurement::EstimatorEvent;

impl Calibrator {
    /// A profile tracking did not use after a confirmed lock: the workpiece may have
    /// slipped in its holder. Its registration from the prediction joins those of the
    /// misses before it ([`Self::slip_profile`]); once [`SLIP_PROFILES`] of them fit and
    /// their mean is beyond the gate, the slip is detected there, without waiting for the
    /// lock to be lost (`tracking.lose_lock_after` misses) and acquired again. A slip too large to
    /// fit from the prediction is measured after the next lock-on ([`Self::measure_slip`]).
    /// Whether it was detected.
    pub(super) fn watch_for_slip(
        &mut self,
        predicted: &Isometry3<f64>,
        sensor_origin: &Point3<f64>,
        time: f64,
    ) -> Result<bool> {
        let Mode::Tracking(tracking) = self.mode else {
            return Ok(false);
        };
        let mut slip = tracking.misses.slip;
        let (reg, _) =
            self.slip_profile(&mut slip, predicted, &Vector6::zeros(), sensor_origin, time)?;
        if let Mode::Tracking(tracking) = &mut self.mode {
            tracking.misses.slip = slip;
        }
        Ok(slip.count >= SLIP_PROFILES && self.detect_slip(&slip, &reg, time)?)
    }

    /// One profile of a suspected slip after a lock-on, `slip` measured so far: as
    /// [`Self::slip_profile`]. After [`SLIP_PROFILES`] that fit, tracking resumes: from the
    /// slip if it moved ([`Self::detect_slip`]), else from this profile. As many failures
    /// give up: acquisition starts again.
    pub(super) fn measure_slip(
        &mut self,
        mut slip: SlipEstimate,
        predicted: &Isometry3<f64>,
        sensor_origin: &Point3<f64>,
        time: f64,
    ) -> Result<(Registration, bool)> {
        let (reg, fits) =
            self.slip_profile(&mut slip, predicted, &Vector6::zeros(), sensor_origin, time)?;
        if slip.count >= SLIP_PROFILES {
            if !self.detect_slip(&slip, &reg, time)? {
                self.event = Some(EstimatorEvent::LockedOn);
                self.start_tracking(Some((&reg, predicted)), time)?;
            }
        } else if slip.failures >= self.params.tracking.lose_lock_after {
            self.mode = Mode::Acquiring(Acquisition {
                relock: true,
                ..Acquisition::default()
            });
        } else {
            self.mode = Mode::MeasuringSlip(slip);
        }
        Ok((reg, fits))
    }

    /// One profile of a suspected slip, added to `slip` if it fits: registered from the
    /// prediction ([`Self::refine`]; the acquisition's coarse stage can leave a profile's
    /// weakest direction, the turn about the line itself, where point-to-point slid it).
    /// A single profile fixes that direction only to a few tenths of a degree: the slip is
    /// the mean of [`SLIP_PROFILES`] registrations' innovations ([`SlipEstimate::mean`]),
    /// each added to `offset`, the slip the prediction holds (a left twist in O, to first
    /// order).
    pub(super) fn slip_profile(
        &mut self,
        slip: &mut SlipEstimate,
        predicted: &Isometry3<f64>,
        offset: &Vector6<f64>,
        sensor_origin: &Point3<f64>,
        time: f64,
    ) -> Result<(Registration, bool)> {
        // Each from the prediction: a direction the profile barely constrains stays near
        // it (a start moved by the mean so far would carry the first registration's error
        // there to the next). One the budget cut short goes on from where it got to.
        let (start, done) = slip.under_way.take().unwrap_or((*predicted, 0));
        let reg = self
            .refine(sensor_origin, &start, done)
            .map_err(|source| registration(time, source))?;
        let done = done + reg.iterations;
        if reg.status == Status::MaxIterations && done < self.slip_iterations() {
            slip.under_way = Some((reg.transform, done));
            return Ok((reg, false));
        }
        // Judged by its fit: in a direction the line barely constrains the iteration may
        // still creep at its last step.
        let fits = reg.status.has_estimate() && reg.rms < self.params.acquisition.lock_rms;
        if fits {
            let info = information_at_origin(&reg, reg.rms.max(self.params.keyframes.min_sigma));
            slip.add(
                &info,
                &(offset + log_small(&(reg.transform * predicted.inverse()))),
            );
        } else {
            slip.failures += 1;
        }
        Ok((reg, fits))
    }

    /// Whether the mean of `slip` (its last profile registered as `reg`) moved beyond the
    /// χ² gate against its summed information: then it becomes the slip state
    /// ([`Self::slipped`]), a slip detected, and tracking starts from it (not from the last
    /// profile alone: one profile's turn about the line, off by tenths of a degree, would
    /// lead).
    pub(super) fn detect_slip(
        &mut self,
        slip: &SlipEstimate,
        reg: &Registration,
        time: f64,
    ) -> Result<bool> {
        let mean = slip.mean();
        if mean.dot(&(slip.info * mean)) <= self.params.tracking.gate_chi2 {
            return Ok(false);
        }
        let bias = covariance_at_origin(&self.bias, &reg.centroid);
        self.slipped(&exp_small(&mean), &slip.information(&bias));
        self.event = Some(EstimatorEvent::SlipDetected);
        self.start_tracking(None, time)?;
        if let Mode::Tracking(tracking) = &mut self.mode {
            tracking.slip_refining = Some(*slip);
        }
        Ok(true)
    }

    /// A tracked profile after a slip, predicted as `predicted` with the slip `slip_before`
    /// (the state's, a left twist in O): registered from the prediction as the slip's were,
    /// it joins their mean, which the slip's prior follows every [`SLIP_PROFILES`] until
    /// [`SLIP_REFINE_PROFILES`]. The profiles that detected the slip see one patch, about
    /// a millimetre of the course: they fix the turn about the line poorly, and the
    /// tracking's one-step registrations barely correct that turn, at rest not at all
    /// (docs/faults.md).
    pub(super) fn refine_slip(
        &mut self,
        predicted: &Isometry3<f64>,
        slip_before: &Vector6<f64>,
        sensor_origin: &Point3<f64>,
        time: f64,
    ) -> Result<()> {
        let Mode::Tracking(Tracking {
            slip_refining: Some(mut slip),
            ..
        }) = self.mode
        else {
            return Ok(());
        };
        let (reg, fits) =
            self.slip_profile(&mut slip, predicted, slip_before, sensor_origin, time)?;
        if fits && slip.count % SLIP_PROFILES == 0 {
            let bias = covariance_at_origin(&self.bias, &reg.centroid);
            self.set_slip_prior(&exp_small(&slip.mean()), &slip.information(&bias));
        }
        if let Mode::Tracking(tracking) = &mut self.mode {
            tracking.slip_refining =
                (slip.count + slip.failures < SLIP_REFINE_PROFILES).then_some(slip);
        }
        Ok(())
    }

    /// The slip's prior: `d` with information `info` (a left twist in O).
    pub(super) fn set_slip_prior(&mut self, d: &Isometry3<f64>, info: &Matrix6<f64>) {
        self.prior.slip = *d;
        // exp(ε) d = d exp(Ad_{d⁻¹} ε): the information of the chart's right twist.
        let a = adjoint(d);
        let s0 = self.state.slip_row();
        self.prior_info
            .fixed_view_mut::<6, 6>(s0, s0)
            .copy_from(&(a.transpose() * info * a));
    }

    /// The most iterations of a slip's registration.
    fn slip_iterations(&self) -> usize {
        self.acquire.max_iterations.min(SLIP_ITERATIONS)
    }

    /// The registration of the current points from `start` along the beams' lever arms,
    /// with the tracking's variant (a slip is measured after a lock held, where tracking
    /// pairs along the beams if it does: closest points' σ² bias in a short line's weak
    /// turn would be the slip's), the acquisition's damping and gates, and at most
    /// [`SLIP_ITERATIONS`] in all (`done` of them before) and what the budget leaves (one
    /// at least). Under a finite budget it goes one iteration at a time, each priced at
    /// the last one's work if that cost more than the budget assumes: from a start a slip
    /// away the beams are cast, not walked ([`crate::CostModel::iteration_us`]).
    pub(super) fn refine(
        &mut self,
        sensor_origin: &Point3<f64>,
        start: &Isometry3<f64>,
        done: usize,
    ) -> scanservo_icp::Result<Registration> {
        let mut params = IcpParams {
            prior: 0.0,
            variant: self.icp.variant,
            ..self.acquire
        };
        let left = self.slip_iterations().saturating_sub(done).max(1);
        let step = if self.budget.bounded() { 1 } else { left };
        let assumed = self.budget.cost.iteration_us(self.points.len(), &params);
        let (mut from, mut iterations, mut each) = (*start, 0, assumed);
        loop {
            let fits = self.budget.units(&self.spent, each, left - iterations);
            params.max_iterations = fits.max(usize::from(iterations == 0)).min(step);
            let before = self.budget.cost.cost_us(&self.spent);
            let reg = register_from(
                &self.target,
                &self.points,
                sensor_origin,
                &from,
                &params,
                &mut self.ws,
            )?;
            self.spent
                .add_registration(&reg, self.points.len(), &params);
            iterations += reg.iterations;
            from = reg.transform;
            let last = self.budget.cost.cost_us(&self.spent) - before;
            each = assumed.max(last / reg.iterations.max(1) as f64);
            let more = self.budget.units(&self.spent, each, left - iterations);
            if reg.status != Status::MaxIterations || more == 0 {
                return Ok(Registration { iterations, ..reg });
            }
        }
    }

    /// The workpiece moved in its holder: every correction since is the old one moved by
    /// the same left factor `d` in O (H' = d H, the slip's inverse), which the registrations
    /// that detected it measured against the prediction with information `info` (a left
    /// twist in O). The mounting error absorbs it (C' = d C for every q), the prior's with
    /// it, and the slip becomes a state with `d` as its prior: the keyframes before it see
    /// the correction through it (d⁻¹ C). What their profiles barely constrained (the turn
    /// about a short line) the course after the slip can still correct; moved by the mean
    /// instead, every keyframe before it would hold that direction there. A slip before
    /// this one is folded into its keyframes (they move by its estimate, H' = d H), and the
    /// folded keyframes' quadratic changes variables with the state, under a finite budget
    /// the window's normal equations too ([`Self::slip_variables`]).
    pub(super) fn slipped(&mut self, d: &Isometry3<f64>, info: &Matrix6<f64>) {
        self.close_keyframe();
        let folded = self.state.slip;
        let a_inv = adjoint(&folded.inverse());
        let a_inv_t = a_inv.transpose();
        let before = (self
            .keyframes
            .slip_from
            .saturating_sub(self.keyframes.folded))
        .min(self.keyframes.closed.len());
        for keyframe in &mut self.keyframes.closed[..before] {
            let m = &mut keyframe.measurement;
            m.reference = folded * m.reference;
            m.info = a_inv_t * m.info * a_inv;
            m.rhs = a_inv_t * m.rhs;
        }
        self.slip_variables(d, Equations::Folded);
        // Under a finite budget the window changes variables as the folded keyframes do and
        // a pass refreshes it over the next profiles: rebuilt at once, the slip's profile
        // paid for the whole window (8 ms on `realistic`, eight profiles unregistered).
        let spread = self.budget.bounded();
        if spread {
            self.slip_variables(d, Equations::Window);
        }
        self.keyframes.slip_from = self.keyframes.len();
        let b = self.predictor.chain.bodies;
        let t = self.predictor.chain.tip_placement * self.predictor.chain.iso_e_o;
        // C = T⁻¹ E_b⁻¹ Y⁻¹ N, so d C needs E_b' = E_b T d⁻¹ T⁻¹.
        let step = t * d.inverse() * t.inverse();
        self.state.errors[b] *= step;
        self.prior.errors[b] *= step;
        self.state.slip = *d;
        self.set_slip_prior(d, info);
        if spread {
            self.pass.cancel();
            self.start_pass();
        } else {
            self.relinearise();
        }
        self.covariance = None;
        self.changed = true;
    }
}
