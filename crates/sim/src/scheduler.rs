//! The one scheduler of the loop's estimator: when a registration's result takes effect
//! (`[loop] icp_latency`, plus its compute time with `icp_latency_measured`), which profiles
//! a busy registrar does not take (`icp_one_at_a_time`), and the two ways to run a
//! [`Split`](scanservo_estimation::Split) estimator's halves: in the loop's thread
//! ([`InLine`]) or with the registrar on a second thread ([`Pipelined`]). Both hand the
//! output the same updates at the same times, so a run is the same either way.

use std::collections::VecDeque;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use scanservo_estimation::{
    Estimate, IcpRecord, JointTorques, Output, ProfileMeasurement, Registrar,
};
use scanservo_kinematics::{Data, Kinematics, Model, forward_kinematics};
use scanservo_scanner::Profile;

use crate::error::{Result, SimError, fail};
use crate::metrics::Metrics;
use crate::recorder::Recorder;
use crate::scenario::{ComputeTime, LoopConfig, MAX_IN_FLIGHT};

/// A profile taken in the loop, as the scanner and the estimator see it.
pub(crate) struct Capture<'a, 'k> {
    pub(crate) time: f64,
    /// The scanner's frame counter (one per scan period; a dropout is a gap in it).
    pub(crate) frame: u64,
    /// How far off the joint readings paired with the profile are (s).
    pub(crate) jitter: f64,
    /// The real object in S, for the scanner.
    pub(crate) iso_s_o: Isometry3<f64>,
    /// S in the nominal object frame, for the estimator.
    pub(crate) iso_o_s: Isometry3<f64>,
    pub(crate) nominal: &'a Kinematics<'k>,
    pub(crate) joint_torques: &'a [f64],
}

/// When results take effect and which profiles a busy registrar skips.
pub(crate) struct Schedule {
    latency: f64,
    compute_scale: f64,
    busy_scale: f64,
    /// Where the compute time comes from (`[loop] icp_compute`).
    compute: ComputeTime,
    /// Until when the registrar computes the last profile it took (s, simulated time).
    busy_until: f64,
    /// Profiles skipped since the last one registered.
    skipped: u64,
}

impl Schedule {
    pub(crate) fn new(run: &LoopConfig) -> Self {
        Self {
            latency: run.icp_latency,
            compute_scale: run.compute_scale(),
            busy_scale: run.busy_scale(),
            compute: run.icp_compute,
            busy_until: f64::NEG_INFINITY,
            skipped: 0,
        }
    }

    /// Whether the registrar takes the profile captured at `time`: not while it still
    /// computes an earlier one (`[loop] icp_one_at_a_time`); a skipped one is counted.
    pub(crate) fn admits(&mut self, time: f64) -> bool {
        let free = due_by(self.busy_until, time);
        if !free {
            self.skipped += 1;
        }
        free
    }

    /// The profiles skipped since the last one the registrar took, for its measurement.
    pub(crate) fn take_skipped(&mut self) -> u64 {
        std::mem::take(&mut self.skipped)
    }

    /// The registration of the profile captured at `time` took `record.latency_us` (or,
    /// modelled, `record.cost_us`): when its result is due (`latency` after the capture,
    /// plus the compute time times [`LoopConfig::compute_scale`]); the registrar is busy
    /// for the compute time times [`LoopConfig::busy_scale`].
    fn registered(&mut self, time: f64, record: &IcpRecord) -> f64 {
        let compute = self.compute.of(record) * 1e-6;
        self.busy_until = time + self.busy_scale * compute;
        time + self.latency + self.compute_scale * compute
    }
}

/// Whether a result due at `due` is due by the period starting at `time`: within a
/// nanosecond counts. A period's start k·dt and a capture time plus a latency round apart in
/// their last bits (and a bag's nanosecond stamps round apart from k·dt): a result due at a
/// period's start is taken at it whichever way the roundings fall, so the loop and a replay
/// of its bag take it in the same period.
fn due_by(due: f64, time: f64) -> bool {
    due <= time + CLOCK_RESOLUTION
}

/// The resolution of a ROS 2 stamp (s), below which two times are the same instant.
const CLOCK_RESOLUTION: f64 = 1e-9;

/// The updates in flight, oldest first, each with its due time, and spare buffers for the
/// next (no allocation once it has the capacity).
struct InFlight<U> {
    due: VecDeque<(f64, U)>,
    spare: Vec<U>,
}

impl<U> InFlight<U> {
    /// Room for the results of `latency` at one profile per `scan_period`, one more for the
    /// next.
    fn new(latency: f64, scan_period: f64) -> Self {
        let n = (latency / scan_period).floor() as usize + 2;
        Self {
            due: VecDeque::with_capacity(n),
            spare: Vec::with_capacity(n),
        }
    }

    /// The oldest update if it is due by `time`.
    fn pop_due(&mut self, time: f64) -> Option<U> {
        if self.due.front().is_some_and(|(at, _)| due_by(*at, time)) {
            self.due.pop_front().map(|(_, update)| update)
        } else {
            None
        }
    }
}

/// How the loop gets its estimate from the halves of a split estimator.
pub(crate) trait Stage {
    /// The buffer the next profile is scanned into.
    fn profile(&mut self) -> &mut Profile;
    /// The profile in [`Stage::profile`] was captured as `capture`: register it (or queue it,
    /// or skip it while the registrar is busy).
    fn capture(
        &mut self,
        capture: &Capture<'_, '_>,
        metrics: &mut Metrics,
        recorder: &mut dyn Recorder,
    ) -> Result<()>;
    /// The estimate of the period at `time` (after any capture of the same time), with the
    /// updates due by then applied in capture order.
    fn tick(
        &mut self,
        time: f64,
        nominal: &Kinematics<'_>,
        torques: JointTorques<'_>,
        metrics: &mut Metrics,
        recorder: &mut dyn Recorder,
    ) -> Result<Estimate>;
    /// The output's calibrated model ([`Output::calibrated_model`]).
    fn calibrated_model(&self) -> Option<&Model>;
    /// After the last period: the registrations still in flight are recorded.
    fn drain(&mut self, metrics: &mut Metrics, recorder: &mut dyn Recorder) -> Result<()>;
}

/// A registration's record counted and recorded, with the estimator's event if it had one.
fn registered(
    metrics: &mut Metrics,
    recorder: &mut dyn Recorder,
    profile: &Profile,
    record: &IcpRecord,
) -> Result<()> {
    if let Some(event) = metrics.icp(record) {
        recorder.event(&event)?;
    }
    recorder.profile(profile, record)
}

/// Both halves of a split estimator in one thread, each update queued until the schedule
/// says it is due: the loop's [`InLine`] stage, and `replay`'s.
pub(crate) struct Scheduled<'e, U> {
    registrar: &'e mut dyn Registrar<U>,
    output: &'e mut dyn Output<U>,
    pub(crate) schedule: Schedule,
    in_flight: InFlight<U>,
}

impl<'e, U> Scheduled<'e, U> {
    pub(crate) fn new(
        registrar: &'e mut dyn Registrar<U>,
        output: &'e mut dyn Output<U>,
        run: &LoopConfig,
    ) -> Self {
        Self {
            registrar,
            output,
            schedule: Schedule::new(run),
            in_flight: InFlight::new(run.icp_latency, run.scan_period),
        }
    }

    /// Registers `measurement` (admitted by the schedule, its `skipped` taken from it) and
    /// queues its update until due.
    pub(crate) fn register(&mut self, measurement: &ProfileMeasurement<'_>) -> Result<IcpRecord> {
        let output = &self.output;
        let mut update = self
            .in_flight
            .spare
            .pop()
            .unwrap_or_else(|| output.new_update());
        let record = self.registrar.register(measurement, &mut update)?;
        let at = self.schedule.registered(measurement.time, &record);
        self.in_flight.due.push_back((at, update));
        Ok(record)
    }

    /// The estimate of the period at `time`, the updates due by then applied in capture
    /// order.
    pub(crate) fn tick(
        &mut self,
        time: f64,
        nominal: &Kinematics<'_>,
        torques: JointTorques<'_>,
    ) -> Estimate {
        while let Some(update) = self.in_flight.pop_due(time) {
            self.output.apply(&update);
            self.in_flight.spare.push(update);
        }
        self.output.tick(time, nominal, torques)
    }
}

/// Both halves in the loop's thread, the updates queued until due.
pub(crate) struct InLine<'e, U> {
    scheduled: Scheduled<'e, U>,
    profile: Profile,
}

impl<'e, U> InLine<'e, U> {
    pub(crate) fn new(
        registrar: &'e mut dyn Registrar<U>,
        output: &'e mut dyn Output<U>,
        run: &LoopConfig,
    ) -> Self {
        Self {
            scheduled: Scheduled::new(registrar, output, run),
            profile: Profile::default(),
        }
    }
}

impl<U> Stage for InLine<'_, U> {
    fn profile(&mut self) -> &mut Profile {
        &mut self.profile
    }

    fn capture(
        &mut self,
        c: &Capture<'_, '_>,
        metrics: &mut Metrics,
        recorder: &mut dyn Recorder,
    ) -> Result<()> {
        let s = &mut self.scheduled;
        if !s.schedule.admits(c.time) {
            metrics.faults.busy();
            return recorder.unregistered(&self.profile, c.time);
        }
        let measurement = ProfileMeasurement {
            time: c.time,
            frame: c.frame,
            skipped: s.schedule.take_skipped(),
            profile: &self.profile,
            iso_o_s: c.iso_o_s,
            nominal: c.nominal,
            joint_torques: c.joint_torques,
        };
        let record = s.register(&measurement)?;
        registered(metrics, recorder, &self.profile, &record)
    }

    fn tick(
        &mut self,
        time: f64,
        nominal: &Kinematics<'_>,
        torques: JointTorques<'_>,
        _: &mut Metrics,
        _: &mut dyn Recorder,
    ) -> Result<Estimate> {
        Ok(self.scheduled.tick(time, nominal, torques))
    }

    fn calibrated_model(&self) -> Option<&Model> {
        self.scheduled.output.calibrated_model()
    }

    fn drain(&mut self, _: &mut Metrics, _: &mut dyn Recorder) -> Result<()> {
        Ok(())
    }
}

/// A profile on its way to the registrar and back, with the buffers it reuses.
struct Job<U> {
    time: f64,
    frame: u64,
    skipped: u64,
    q: Vec<f64>,
    joint_torques: Vec<f64>,
    iso_o_s: Isometry3<f64>,
    profile: Profile,
    update: U,
}

/// A job back from the registrar, with its registration's record and when its update is
/// due; none if the registrar was busy.
type Registered<U> = (
    Job<U>,
    scanservo_estimation::Result<Option<(IcpRecord, f64)>>,
);

/// The output in the loop's thread, the registrar on another. A pipelined run has no
/// measured compute time: its results are due `latency` after their capture plus, with
/// `[loop] icp_compute = "modelled"`, their modelled compute time, at least `latency` after
/// it, so the loop waits for a result no sooner than that. Every profile is sent; the
/// registrar's thread keeps the schedule, and skips those that arrive while it is busy
/// (`[loop] icp_one_at_a_time`).
pub(crate) struct Pipelined<'o, U> {
    output: &'o mut dyn Output<U>,
    jobs: mpsc::SyncSender<Job<U>>,
    done: mpsc::Receiver<Registered<U>>,
    free: Vec<Job<U>>,
    /// The job the next profile is scanned into.
    next: Option<Job<U>>,
    nq: usize,
    /// Capture times of the jobs sent and not yet back, oldest first.
    in_flight: VecDeque<f64>,
    /// Jobs back and registered whose update is not due yet, with their due time, oldest
    /// capture first.
    back: VecDeque<(f64, Job<U>)>,
    latency: f64,
    spin: Duration,
}

impl<U: Send> Pipelined<'_, U> {
    /// Runs `body` with a stage whose registrar `registrar` registers on a second thread
    /// (the nominal kinematics of each job's readings from `nominal`); the thread ends with
    /// the stage.
    pub(crate) fn with<R>(
        nominal: &Model,
        registrar: &mut dyn Registrar<U>,
        output: &mut dyn Output<U>,
        run: &LoopConfig,
        body: impl FnOnce(&mut dyn Stage) -> R,
    ) -> R {
        debug_assert!(pipelines(run));
        std::thread::scope(|scope| {
            let (jobs, jobs_in) = mpsc::sync_channel(MAX_IN_FLIGHT + 1);
            let (done_out, done) = mpsc::sync_channel(MAX_IN_FLIGHT + 1);
            let spin = if cores() >= 2 { SPIN } else { Duration::ZERO };
            let schedule = Schedule::new(run);
            scope.spawn(move || {
                register_jobs(nominal, registrar, schedule, jobs_in, done_out, spin)
            });
            let mut stage = Pipelined {
                output,
                jobs,
                done,
                free: Vec::with_capacity(MAX_IN_FLIGHT + 1),
                next: None,
                nq: nominal.nq(),
                in_flight: VecDeque::with_capacity(MAX_IN_FLIGHT + 1),
                back: VecDeque::with_capacity(MAX_IN_FLIGHT + 1),
                latency: run.icp_latency,
                spin,
            };
            // The stage (and with it the job queue) ends here: the worker's loop ends with it.
            body(&mut stage)
        })
    }
}

/// Whether a run with the loop's settings `run` can register on a second thread: its
/// compute times are known without the wall clock (none, or modelled).
pub(crate) fn pipelines(run: &LoopConfig) -> bool {
    !run.icp_latency_measured || run.icp_compute == ComputeTime::Modelled
}

impl<U> Pipelined<'_, U> {
    /// The oldest job in flight, back: recorded and queued until its update is due, or,
    /// skipped by a busy registrar, counted and its buffers kept.
    fn receive(&mut self, metrics: &mut Metrics, recorder: &mut dyn Recorder) -> Result<()> {
        let (job, record) =
            receive_spinning(&self.done, self.spin).map_err(|_| SimError::Failed {
                time: self.in_flight.front().copied().unwrap_or(0.0),
                reason: "the registration thread stopped".into(),
            })?;
        self.in_flight.pop_front();
        match record? {
            Some((record, due)) => {
                registered(metrics, recorder, &job.profile, &record)?;
                self.back.push_back((due, job));
            }
            None => {
                metrics.faults.busy();
                recorder.unregistered(&job.profile, job.time)?;
                self.free.push(job);
            }
        }
        Ok(())
    }
}

impl<U: Send> Stage for Pipelined<'_, U> {
    fn profile(&mut self) -> &mut Profile {
        let (free, output, nq) = (&mut self.free, &self.output, self.nq);
        let job = self.next.get_or_insert_with(|| {
            free.pop().unwrap_or_else(|| Job {
                time: 0.0,
                frame: 0,
                skipped: 0,
                q: vec![0.0; nq],
                joint_torques: vec![0.0; nq],
                iso_o_s: Isometry3::identity(),
                profile: Profile::default(),
                update: output.new_update(),
            })
        });
        &mut job.profile
    }

    fn capture(
        &mut self,
        c: &Capture<'_, '_>,
        _: &mut Metrics,
        _: &mut dyn Recorder,
    ) -> Result<()> {
        self.profile();
        let Some(mut job) = self.next.take() else {
            return Err(fail(c.time, "no profile was scanned for the registrar"));
        };
        job.time = c.time;
        job.frame = c.frame;
        job.skipped = 0;
        job.q.copy_from_slice(c.nominal.q());
        job.joint_torques.copy_from_slice(c.joint_torques);
        job.iso_o_s = c.iso_o_s;
        self.jobs
            .send(job)
            .map_err(|_| fail(c.time, "the registration thread stopped"))?;
        self.in_flight.push_back(c.time);
        Ok(())
    }

    fn tick(
        &mut self,
        time: f64,
        nominal: &Kinematics<'_>,
        torques: JointTorques<'_>,
        metrics: &mut Metrics,
        recorder: &mut dyn Recorder,
    ) -> Result<Estimate> {
        // The results due by now, in capture order: each is due `latency` after its capture
        // at the earliest, so the ones captured later are not waited for.
        loop {
            if self.back.front().is_some_and(|(due, _)| due_by(*due, time)) {
                if let Some((_, job)) = self.back.pop_front() {
                    self.output.apply(&job.update);
                    self.free.push(job);
                }
            } else if self.back.is_empty()
                && self
                    .in_flight
                    .front()
                    .is_some_and(|t| due_by(t + self.latency, time))
            {
                self.receive(metrics, recorder)?;
            } else {
                break;
            }
        }
        Ok(self.output.tick(time, nominal, torques))
    }

    fn calibrated_model(&self) -> Option<&Model> {
        self.output.calibrated_model()
    }

    fn drain(&mut self, metrics: &mut Metrics, recorder: &mut dyn Recorder) -> Result<()> {
        while !self.in_flight.is_empty() {
            self.receive(metrics, recorder)?;
        }
        Ok(())
    }
}

/// The next message of `rx`, polled for up to `spin` before the thread sleeps: the other
/// side of the pipeline answers within a profile's work, sooner than a sleeping thread
/// wakes. Each poll yields the core to any other thread that wants it (parallel runs);
/// `spin` is zero on a single core.
fn receive_spinning<T>(
    rx: &mpsc::Receiver<T>,
    spin: Duration,
) -> std::result::Result<T, mpsc::RecvError> {
    let started = Instant::now();
    loop {
        for _ in 0..8 {
            match rx.try_recv() {
                Ok(v) => return Ok(v),
                Err(mpsc::TryRecvError::Disconnected) => return Err(mpsc::RecvError),
                Err(mpsc::TryRecvError::Empty) => std::thread::yield_now(),
            }
        }
        if started.elapsed() >= spin {
            return rx.recv();
        }
    }
}

/// The cores this process may use.
pub(crate) fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// How long [`receive_spinning`] polls on a machine with a second core.
const SPIN: Duration = Duration::from_micros(300);

/// The registrar's thread: each job registered in turn, with the nominal kinematics of its
/// joint readings, when `schedule` admits it, until the loop's queue closes.
fn register_jobs<U>(
    nominal: &Model,
    registrar: &mut dyn Registrar<U>,
    mut schedule: Schedule,
    jobs: mpsc::Receiver<Job<U>>,
    done: mpsc::SyncSender<Registered<U>>,
    spin: Duration,
) {
    let mut data = Data::new(nominal);
    while let Ok(mut job) = receive_spinning(&jobs, spin) {
        if !schedule.admits(job.time) {
            if done.send((job, Ok(None))).is_err() {
                return;
            }
            continue;
        }
        job.skipped = schedule.take_skipped();
        let registered = forward_kinematics(nominal, &mut data, &job.q)
            .map_err(|source| scanservo_estimation::EstimationError::Kinematics {
                time: job.time,
                source,
            })
            .and_then(|fk| {
                let measurement = ProfileMeasurement {
                    time: job.time,
                    frame: job.frame,
                    skipped: job.skipped,
                    profile: &job.profile,
                    iso_o_s: job.iso_o_s,
                    nominal: &fk,
                    joint_torques: &job.joint_torques,
                };
                registrar.register(&measurement, &mut job.update)
            })
            .map(|record| {
                let due = schedule.registered(job.time, &record);
                Some((record, due))
            });
        if done.send((job, registered)).is_err() {
            return;
        }
    }
}
