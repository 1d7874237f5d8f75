//! The metrics of §5.1.3: the four errors (5.1)-(5.2) between the real, nominal and
//! estimated contact frame and the tool, their maxima and RMS over t >= T_init, the path
//! accuracy AP_p, and the counts of a run (clamped torques, ICP runs), into [`Summary`].

use nalgebra::{Isometry3, Vector3};
use scanservo_control::Desired;

use crate::faults::{Event, FaultLog};
use crate::scenario::{ComputeTime, EstimatorKind};
use crate::scene::{Course, Scene};
use crate::summary::{ComputeReport, ModeCompute, SectionSummary, StopReport, Summary};
use scanservo_estimation::{IcpRecord, RegistrationMode};

/// Translation (mm) and rotation (deg) between two frames.
pub fn frame_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm() * 1e3,
        a.rotation.angle_to(&b.rotation).to_degrees(),
    )
}

/// The frames the errors compare, in W.
#[derive(Debug, Clone, Copy)]
pub struct Frames {
    /// K on the nominal object (the nominal kinematics' belief).
    pub contact_nominal: Isometry3<f64>,
    /// K̃ on the real object.
    pub contact_real: Isometry3<f64>,
    /// K̂ on the estimated object (nominal corrected by the estimate).
    pub contact_estimated: Isometry3<f64>,
    /// The tool T.
    pub tool: Isometry3<f64>,
}

impl Frames {
    /// From the real and nominal object poses in W, the estimate H̄_icp, the desired
    /// contact frame in O and the tool in W.
    pub fn new(
        iso_w_o_real: &Isometry3<f64>,
        iso_w_o_nominal: &Isometry3<f64>,
        correction: &Isometry3<f64>,
        iso_o_k: &Isometry3<f64>,
        iso_w_t: &Isometry3<f64>,
    ) -> Self {
        Self {
            contact_nominal: iso_w_o_nominal * iso_o_k,
            contact_real: iso_w_o_real * iso_o_k,
            contact_estimated: iso_w_o_nominal * correction.inverse() * iso_o_k,
            tool: *iso_w_t,
        }
    }
}

/// The errors (mm, deg) at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Errors {
    /// Model error K̃ vs K.
    pub model: (f64, f64),
    /// Pose-estimation error K̃ vs K̂.
    pub estimation: (f64, f64),
    /// Control error K̂ vs T (K vs T without estimation).
    pub control: (f64, f64),
    /// Total error K̃ vs T.
    pub total: (f64, f64),
}

/// Maximum and RMS of one error.
#[derive(Debug, Default)]
struct Stat {
    max_mm: f64,
    max_deg: f64,
    sum_sq: f64,
    n: usize,
}

impl Stat {
    fn add(&mut self, (mm, deg): (f64, f64)) {
        self.max_mm = self.max_mm.max(mm);
        self.max_deg = self.max_deg.max(deg);
        self.sum_sq += mm * mm;
        self.n += 1;
    }
    /// (max mm, max deg, RMS mm).
    fn summary(&self) -> (f64, f64, f64) {
        let rms = if self.n == 0 {
            0.0
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        };
        (self.max_mm, self.max_deg, rms)
    }
}

/// Everything the summary reports, accumulated step by step.
#[derive(Debug)]
pub struct Metrics {
    t_init: f64,
    speed: f64,
    estimating: bool,
    model: Stat,
    estimation: Stat,
    control: Stat,
    total: Stat,
    path_accuracy_mm: f64,
    torque_clamped_steps: usize,
    icp_runs: usize,
    icp_rejected: usize,
    icp_iterations: f64,
    icp_points: f64,
    /// Registration times (µs) by mode: acquisition, tracking, slip (each sized for every
    /// scan of the run).
    by_mode: [Vec<f64>; 3],
    /// The budget the compute report counts against (µs): the calibrating estimator's, else
    /// one scan period.
    budget_us: f64,
    /// Where the compute times come from (`[loop] icp_compute`).
    compute: ComputeTime,
    last_contact: Option<Vector3<f64>>,
    /// Since when the pose-estimation error has stayed within [`LOCKED_MM`].
    locked_since: Option<f64>,
    /// The course's sections (none for a line) and the total error over each.
    sections: Vec<(crate::scene::Section, Stat)>,
    /// The contact frame's x axis is the path's tangent: AP_p takes it directly, as it
    /// always has (rotating the tangent into the frame gives the same up to rounding);
    /// with a fixed heading the tangent is rotated into the frame.
    tangent_heading: bool,
    /// The capture time of the last registration the estimator used.
    last_used: Option<f64>,
    /// Where the run was stopped for want of registrations.
    stopped: Option<StopReport>,
    /// The faults injected and what the estimator made of them.
    pub faults: FaultLog,
}

/// What a registration's compute time is counted against (µs): the calibrating
/// estimator's budget where it has a finite one, else one scan period.
fn report_budget_us(s: &crate::scenario::Scenario) -> f64 {
    let period = s.run.scan_period * 1e6;
    match s.estimator.kind {
        EstimatorKind::Calibrating => Some(s.estimator.budget(&s.run).us)
            .filter(|us| us.is_finite())
            .unwrap_or(period),
        _ => period,
    }
}

/// The pose-estimation error within which the estimate counts as locked on (mm).
pub const LOCKED_MM: f64 = 1.0;

impl Metrics {
    /// For a run of `scene`.
    pub fn new(scene: &Scene) -> Self {
        let scenario = scene.scenario();
        let course: &Course = scene.course();
        let sections = if scenario.path.kind == crate::scenario::CourseKind::Line {
            Vec::new()
        } else {
            course
                .sections
                .iter()
                .map(|s| (s.clone(), Stat::default()))
                .collect()
        };
        Self {
            sections,
            tangent_heading: scene.path().heading() == scanservo_control::Heading::Tangent,
            t_init: scenario.trajectory.t_init,
            speed: scenario.trajectory.speed,
            estimating: scenario.run.estimation,
            model: Stat::default(),
            estimation: Stat::default(),
            control: Stat::default(),
            total: Stat::default(),
            path_accuracy_mm: 0.0,
            torque_clamped_steps: 0,
            icp_runs: 0,
            icp_rejected: 0,
            icp_iterations: 0.0,
            icp_points: 0.0,
            by_mode: std::array::from_fn(|_| Vec::with_capacity(scene.scans() + 1)),
            budget_us: report_budget_us(scenario),
            compute: scenario.run.icp_compute,
            last_contact: None,
            locked_since: None,
            last_used: None,
            stopped: None,
            faults: FaultLog::new(scenario.run.icp_latency, &scenario.faults),
        }
    }

    /// The errors at `time`, added to the statistics from T_init on (before it the
    /// controller pulls the tool from the nominal start onto the estimated path), and the
    /// path accuracy while the path moves.
    pub fn update(&mut self, time: f64, frames: &Frames, desired: &Desired) -> Errors {
        let control_frame = if self.estimating {
            &frames.contact_estimated
        } else {
            &frames.contact_nominal
        };
        let errors = Errors {
            model: frame_error(&frames.contact_real, &frames.contact_nominal),
            estimation: frame_error(&frames.contact_real, &frames.contact_estimated),
            control: frame_error(control_frame, &frames.tool),
            total: frame_error(&frames.contact_real, &frames.tool),
        };
        if self.estimating {
            if errors.estimation.0 > LOCKED_MM {
                self.locked_since = None;
            } else {
                self.locked_since.get_or_insert(time);
            }
        }
        if time >= self.t_init {
            self.model.add(errors.model);
            if self.estimating {
                self.estimation.add(errors.estimation);
            }
            self.control.add(errors.control);
            self.total.add(errors.total);
            self.faults.total_error(time, errors.total);
            if !self.sections.is_empty() {
                let k = self.sections.partition_point(|(s, _)| s.to <= desired.p);
                let k = k.min(self.sections.len() - 1);
                self.sections[k].1.add(errors.total);
            }
        }
        if desired.p_dot > 0.5 * self.speed {
            // AP_p: across the path, the component along the path tangent removed.
            let d = frames.contact_real.translation.vector - frames.tool.translation.vector;
            let tangent = if self.tangent_heading {
                frames.contact_real.rotation * Vector3::x()
            } else {
                frames.contact_real.rotation * (desired.pose.rotation.inverse() * desired.tangent)
            };
            self.path_accuracy_mm = self
                .path_accuracy_mm
                .max((d - tangent * tangent.dot(&d)).norm() * 1e3);
        }
        errors
    }

    /// The speed of the real contact point (mm/s) since the last call, `interval` s ago.
    pub fn contact_speed(&mut self, frames: &Frames, interval: f64) -> f64 {
        let contact = frames.contact_real.translation.vector;
        let speed = self
            .last_contact
            .map_or(0.0, |c| (contact - c).norm() / interval * 1e3);
        self.last_contact = Some(contact);
        speed
    }

    /// A period whose torques were clamped to the limits.
    pub fn torque_clamped(&mut self) {
        self.torque_clamped_steps += 1;
    }

    /// A registration; the estimator's event, if it had one, to record.
    pub fn icp(&mut self, record: &IcpRecord) -> Option<Event> {
        self.icp_runs += 1;
        self.icp_iterations += record.iterations as f64;
        self.icp_points += record.points as f64;
        let mode = match record.mode {
            RegistrationMode::Acquisition => 0,
            RegistrationMode::Tracking => 1,
            RegistrationMode::Slip => 2,
        };
        self.by_mode[mode].push(self.compute.of(record));
        if record.accepted {
            self.last_used = Some(
                self.last_used
                    .map_or(record.time_s, |t| t.max(record.time_s)),
            );
        }
        if !record.status.has_estimate() {
            self.icp_rejected += 1;
        }
        self.faults.registered(record)
    }

    /// For how long no registration has been used at `time` once the motion began (s):
    /// since the last used one's capture or T_init, whichever came later.
    pub fn blind_for(&self, time: f64) -> f64 {
        let since = self.last_used.map_or(self.t_init, |t| t.max(self.t_init));
        (time - since).max(0.0)
    }

    /// The run was stopped: `report` says where; its event is logged with the faults.
    pub fn stopped(&mut self, report: StopReport) -> Event {
        self.stopped = Some(report);
        let event = Event {
            time_s: report.at_s,
            kind: crate::faults::EventKind::Stopped {
                blind_s: report.blind_s,
            },
        };
        self.faults.injected(&event);
        event
    }

    /// The summary of the `steps` controller periods of `dt` s that ran.
    pub fn finish(&mut self, summary: &mut Summary, steps: usize, dt: f64) {
        summary.stopped = self.stopped;
        summary.controller_steps = steps;
        summary.sim_time_s = steps as f64 * dt;
        summary.torque_clamped_steps = self.torque_clamped_steps;
        summary.icp_runs = self.icp_runs;
        summary.icp_rejected = self.icp_rejected;
        if self.icp_runs > 0 {
            summary.icp_mean_iterations = self.icp_iterations / self.icp_runs as f64;
            summary.icp_mean_points = self.icp_points / self.icp_runs as f64;
            let mut all = self.by_mode.concat();
            all.sort_by(f64::total_cmp);
            summary.icp_median_latency_us = all[all.len() / 2];
        }
        (
            summary.max_model_error_mm,
            summary.max_model_error_deg,
            summary.rms_model_error_mm,
        ) = self.model.summary();
        (
            summary.max_pose_estimation_error_mm,
            summary.max_pose_estimation_error_deg,
            summary.rms_pose_estimation_error_mm,
        ) = self.estimation.summary();
        (
            summary.max_control_error_mm,
            summary.max_control_error_deg,
            summary.rms_control_error_mm,
        ) = self.control.summary();
        (
            summary.max_total_error_mm,
            summary.max_total_error_deg,
            summary.rms_total_error_mm,
        ) = self.total.summary();
        summary.path_accuracy_mm = self.path_accuracy_mm;
        summary.lock_time_s = self.locked_since;
        summary.faults = self.faults.report();
        let [acquisition, tracking, slip] = &mut self.by_mode;
        summary.compute = ComputeReport {
            budget_us: self.budget_us,
            time: self.compute,
            acquisition: ModeCompute::of(acquisition, self.budget_us),
            tracking: ModeCompute::of(tracking, self.budget_us),
            slip: ModeCompute::of(slip, self.budget_us),
            not_registered: summary.faults.busy_profiles,
        };
        summary.sections = self
            .sections
            .iter()
            .map(|(s, stat)| {
                let (max_mm, max_deg, rms_mm) = stat.summary();
                SectionSummary {
                    name: s.name.clone(),
                    from_m: s.from,
                    to_m: s.to,
                    max_total_error_mm: max_mm,
                    max_total_error_deg: max_deg,
                    rms_total_error_mm: rms_mm,
                }
            })
            .collect();
    }
}
