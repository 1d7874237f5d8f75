//! [`FaultLog`]: what happened and what the estimator made of it, for the `faults` section
//! of `summary.json`.

use scanservo_estimation::IcpRecord;
use serde::{Deserialize, Serialize};

use super::config::{FaultsConfig, SLIP_RECOVERY};
use super::event::{Event, EventKind};
use super::inject::Corrupted;

/// A dropout and how the estimator came back from it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DropoutReport {
    /// From (s).
    pub from_s: f64,
    /// To: the first profile back (s); None if the run ended first.
    pub to_s: Option<f64>,
    /// From the first profile back to the first registration the estimator used (s).
    pub relock_delay_s: Option<f64>,
}

/// A slip and its detection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlipReport {
    /// When it happened (s).
    pub at_s: f64,
    /// By (mm).
    pub translation_mm: f64,
    /// By (deg).
    pub rotation_deg: f64,
    /// When the estimator's detection took effect (its profile's capture plus the
    /// latency, s); None if it was not detected (the thesis's estimator simply follows).
    pub detected_s: Option<f64>,
    /// `detected_s - at_s`.
    pub detection_delay_s: Option<f64>,
    /// The capture of the first profile after the slip (s): later than `at_s` by up to a
    /// profile period, or by a dropout the slip fell into; None if none came.
    pub first_profile_s: Option<f64>,
    /// `detected_s - first_profile_s`: the delay the estimator is responsible for.
    pub delay_since_first_profile_s: Option<f64>,
}

/// A time the estimate was lost (the controller held the last calibration meanwhile).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossReport {
    /// From (the capture of the registration that lost it, s).
    pub from_s: f64,
    /// To (the capture of the registration that locked on again, s); None if not.
    pub to_s: Option<f64>,
    /// Why: of the registrations in a row the estimator did not use, those that did not
    /// fit the prediction (beyond their covariance or their RMS) ...
    pub rejected: usize,
    /// ... and those without an estimate.
    pub failed: usize,
}

impl LossReport {
    /// Why, in words.
    pub fn why(&self) -> String {
        format!(
            "{} registrations in a row unused: {} did not fit the prediction (beyond their \
             covariance or their RMS), {} had no estimate",
            self.rejected + self.failed,
            self.rejected,
            self.failed
        )
    }
}

/// The `faults` section of `summary.json`: what was injected and what the estimator did.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultReport {
    /// Points moved off the surface (spread and in bursts).
    pub spurious_points: usize,
    /// Profiles with a burst at an edge.
    pub bursts: usize,
    /// Profiles with a stretch of beams without returns, and the valid beams it blanked.
    pub partial_profiles: usize,
    /// Valid beams blanked.
    pub missing_beams: usize,
    /// Points dropped as the known tool's (`[faults.occlusion] mask`).
    pub masked_points: usize,
    /// Profiles that never arrived.
    pub dropped_profiles: usize,
    /// Each dropout.
    pub dropouts: Vec<DropoutReport>,
    /// The longest dropout (s).
    pub longest_dropout_s: f64,
    /// Each slip.
    pub slips: Vec<SlipReport>,
    /// The sensor's mounting error (mm, deg).
    pub mounting_error_mm: f64,
    /// Its rotation (deg).
    pub mounting_error_deg: f64,
    /// The largest capture-time offset drawn (s).
    pub max_jitter_s: f64,
    /// Registrations the estimator did not use (no estimate, or rejected against its
    /// prediction).
    pub unused_registrations: usize,
    /// Profiles that arrived while the registrar still computed an earlier one and were not
    /// registered (`[loop] icp_one_at_a_time`; 0 without it).
    pub busy_profiles: usize,
    /// Times the estimate was lost.
    pub losses: Vec<LossReport>,
    /// The largest distance elastic joints put the flange from where the real arm's
    /// kinematics at the readings say (mm); 0 with rigid joints.
    pub max_deflection_mm: f64,
    /// Its largest rotation (deg).
    pub max_deflection_deg: f64,
    /// The largest process force (N).
    pub max_process_force_n: f64,
    /// Max total error over t >= T_init, except within [`SLIP_RECOVERY`] after a slip (mm).
    pub max_total_error_mm_outside_slips: f64,
    /// The same in deg.
    pub max_total_error_deg_outside_slips: f64,
    /// Everything that happened, in order.
    pub events: Vec<Event>,
}

/// The events, lock losses and dropouts a run's log has room for before it allocates.
const EVENTS_RESERVED: usize = 256;

/// Builds the [`FaultReport`] during a run.
#[derive(Debug, Default)]
pub struct FaultLog {
    report: FaultReport,
    latency: f64,
    /// A dropout ended and its first profile back: waiting for the first used registration.
    back: Option<(usize, Option<f64>)>,
    slip_times: Vec<f64>,
}

impl FaultLog {
    /// For a run of the faults `config` whose results take effect `latency` after capture.
    pub fn new(latency: f64, config: &FaultsConfig) -> Self {
        let (mm, deg) = config.mounting.size();
        Self {
            // Room for the events of a run, so that logging them does not allocate in the
            // loop (a run that loses and finds its lock a few times logs a dozen).
            report: FaultReport {
                mounting_error_mm: mm,
                mounting_error_deg: deg,
                events: Vec::with_capacity(EVENTS_RESERVED),
                losses: Vec::with_capacity(EVENTS_RESERVED),
                dropouts: Vec::with_capacity(EVENTS_RESERVED),
                slips: Vec::with_capacity(config.slips.len()),
                ..FaultReport::default()
            },
            latency,
            back: None,
            slip_times: config.slips.iter().map(|s| s.at).collect(),
        }
    }

    /// A fault happened (a dropout began or ended, a slip), or the run was stopped.
    pub fn injected(&mut self, event: &Event) {
        let r = &mut self.report;
        let t = event.time_s;
        match event.kind {
            EventKind::DropoutBegan => r.dropouts.push(DropoutReport {
                from_s: t,
                to_s: None,
                relock_delay_s: None,
            }),
            EventKind::DropoutEnded { duration_s } => {
                if let Some(d) = r.dropouts.last_mut() {
                    d.to_s = Some(t);
                }
                r.longest_dropout_s = r.longest_dropout_s.max(duration_s);
                self.back = Some((r.dropouts.len().saturating_sub(1), None));
            }
            EventKind::Slipped {
                translation_mm,
                rotation_deg,
            } => r.slips.push(SlipReport {
                at_s: t,
                translation_mm,
                rotation_deg,
                detected_s: None,
                detection_delay_s: None,
                first_profile_s: None,
                delay_since_first_profile_s: None,
            }),
            _ => {}
        }
        r.events.push(*event);
    }

    /// The flange's deflection by elastic joints this period (mm, deg; None if rigid) and
    /// the process force's magnitude (N).
    pub fn deformed(&mut self, deflection: Option<(f64, f64)>, force: f64) {
        let r = &mut self.report;
        if let Some((mm, deg)) = deflection {
            r.max_deflection_mm = r.max_deflection_mm.max(mm);
            r.max_deflection_deg = r.max_deflection_deg.max(deg);
        }
        r.max_process_force_n = r.max_process_force_n.max(force);
    }

    /// A profile that never arrived.
    pub fn dropped(&mut self) {
        self.report.dropped_profiles += 1;
    }

    /// A profile that arrived while the registrar was busy, not registered.
    pub fn busy(&mut self) {
        self.report.busy_profiles += 1;
    }

    /// What [`super::Faults::corrupt`] did to a profile, and the capture's time offset.
    pub fn corrupted(&mut self, c: &Corrupted, jitter: f64) {
        let r = &mut self.report;
        r.spurious_points += c.spurious_points;
        r.missing_beams += c.missing_beams;
        r.masked_points += c.masked_points;
        r.partial_profiles += usize::from(c.partial);
        r.bursts += usize::from(c.burst);
        r.max_jitter_s = r.max_jitter_s.max(jitter.abs());
    }

    /// A registration: whether the estimator used it, and its event (returned, to record).
    pub fn registered(&mut self, record: &IcpRecord) -> Option<Event> {
        let r = &mut self.report;
        let t = record.time_s;
        if !record.accepted {
            r.unused_registrations += 1;
        }
        // Registered after the slip, a profile may still have been captured before it.
        let after = |s: &&mut SlipReport| s.first_profile_s.is_none() && s.at_s <= t;
        for slip in r.slips.iter_mut().filter(after) {
            slip.first_profile_s = Some(t);
        }
        if let Some((i, first)) = self.back {
            let first = first.unwrap_or(t);
            self.back = if record.accepted {
                if let Some(d) = r.dropouts.get_mut(i) {
                    d.relock_delay_s = Some(t - first);
                }
                None
            } else {
                Some((i, Some(first)))
            };
        }
        let kind = EventKind::from(record.event?);
        match kind {
            EventKind::LockLost { rejected, failed } => r.losses.push(LossReport {
                from_s: t,
                to_s: None,
                rejected,
                failed,
            }),
            EventKind::LockedOn | EventKind::SlipDetected => {
                if let Some(loss) = r.losses.last_mut().filter(|l| l.to_s.is_none()) {
                    loss.to_s = Some(t);
                }
            }
            _ => {}
        }
        if kind == EventKind::SlipDetected {
            let effective = t + self.latency;
            if let Some(slip) = r
                .slips
                .iter_mut()
                .rev()
                .find(|s| s.detected_s.is_none() && s.at_s <= effective)
            {
                slip.detected_s = Some(effective);
                slip.detection_delay_s = Some(effective - slip.at_s);
                slip.delay_since_first_profile_s = slip.first_profile_s.map(|f| effective - f);
            }
        }
        let event = Event { time_s: t, kind };
        r.events.push(event);
        Some(event)
    }

    /// The total error (mm, deg) at `time` >= T_init.
    pub fn total_error(&mut self, time: f64, (mm, deg): (f64, f64)) {
        if self
            .slip_times
            .iter()
            .any(|&at| (at..at + SLIP_RECOVERY).contains(&time))
        {
            return;
        }
        let r = &mut self.report;
        r.max_total_error_mm_outside_slips = r.max_total_error_mm_outside_slips.max(mm);
        r.max_total_error_deg_outside_slips = r.max_total_error_deg_outside_slips.max(deg);
    }

    /// The report.
    pub fn report(&self) -> FaultReport {
        self.report.clone()
    }
}
