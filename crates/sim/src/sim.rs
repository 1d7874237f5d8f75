//! The closed loop of Fig. 5.1, every 125 µs: sensors (the real and the nominal forward
//! kinematics of the joint readings), the scanner and the estimator (every 50 ms), the
//! trajectory, the controller on the nominal model, the metrics, the recorders and the
//! plant. Each part lives in its own module; [`run`] wires them.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use scanservo_control::{ControlError, Controller, Trajectory};
use scanservo_estimation::{Calibration, JointTorques, Output, Registrar, Split};
use scanservo_kinematics::{Data, Kinematics, Model, forward_kinematics};
use scanservo_scanner::{LineScanner, Profile};

use crate::elastic::{add_force_torques, contact_on_flange};
use crate::error::{Result, SimError, fail};
use crate::evaluation;
use crate::faults::{Event, Faults};
use crate::metrics::{Frames, Metrics};
use crate::plant::Plant;
use crate::recorder::{Recorder, Recording, Sample};
use crate::scenario::EstimatorKind;
use crate::scene::{SUPPORTED_JOINTS, Scene};
use crate::scheduler::{Capture, InLine, Pipelined, Stage, cores};
use crate::summary::Summary;

/// Runs the scenario with its estimator (`[estimator] kind`). `progress` is called now and
/// then with the simulated fraction done and may return false to interrupt the run.
pub fn simulate(scene: &Scene, progress: impl FnMut(f64) -> bool) -> RunResult {
    simulate_with(scene, None, progress)
}

/// As [`simulate`], also recording through `recorder` (e.g. a [`crate::FoxgloveRecorder`],
/// finished even if the run fails, so it stays readable).
pub fn simulate_with(
    scene: &Scene,
    recorder: Option<&mut dyn Recorder>,
    progress: impl FnMut(f64) -> bool,
) -> RunResult {
    let s = &scene.scenario;
    match s.estimator.kind {
        EstimatorKind::Thesis => run(scene, &mut scene.filtering_estimator(), recorder, progress),
        EstimatorKind::Calibrating => {
            let mut estimator = match scene.calibrating_estimator() {
                Ok(estimator) => estimator,
                Err(e) => return RunResult::not_started(scene, e),
            };
            let mut result = run(scene, &mut estimator, recorder, progress);
            match evaluation::report(&estimator, scene, &result.recording) {
                Ok(report) => {
                    result.summary.calibration = Some(report);
                    result.calibration = Some(estimator.calibration());
                }
                Err(e) => {
                    result.error.get_or_insert(e);
                }
            }
            result
        }
    }
}

/// Runs the scenario with any estimator in two halves ([`Split`]): its registrar in the
/// loop's thread, or on a second one (`[loop] pipelined`, with a fixed latency), its
/// updates handed to the output as they fall due (the scheduler). Every exit (the end, an
/// interrupt, a failure of a part, a state the plant cannot reach) returns the summary of
/// the periods that ran.
pub fn run<E: Split, P: FnMut(f64) -> bool>(
    scene: &Scene,
    estimator: &mut E,
    recorder: Option<&mut dyn Recorder>,
    progress: P,
) -> RunResult {
    let (registrar, output) = estimator.halves();
    run_halves(scene, registrar, output, recorder, progress)
}

/// As [`run`], with the halves given apart (to wrap one of them, say).
pub fn run_halves<U: Send, P: FnMut(f64) -> bool>(
    scene: &Scene,
    registrar: &mut dyn Registrar<U>,
    output: &mut dyn Output<U>,
    recorder: Option<&mut dyn Recorder>,
    progress: P,
) -> RunResult {
    let r = &scene.scenario.run;
    let pipelined = r.pipelined.unwrap_or(cores() >= 2) && r.estimation && !r.icp_latency_measured;
    let ran = if pipelined {
        Pipelined::with(&scene.nominal, registrar, output, r, |stage| {
            drive(scene, stage, recorder, progress)
        })
    } else {
        drive(
            scene,
            &mut InLine::new(registrar, output, r),
            recorder,
            progress,
        )
    };
    ran.finish(scene)
}

/// What the loop of a run left, for its summary.
struct Ran {
    started: Instant,
    recording: Recording,
    metrics: Metrics,
    steps: usize,
    error: Option<SimError>,
}

/// The loop of a run through `stage`, its recorders finished.
fn drive<P: FnMut(f64) -> bool>(
    scene: &Scene,
    stage: &mut dyn Stage,
    recorder: Option<&mut dyn Recorder>,
    mut progress: P,
) -> Ran {
    let s = &scene.scenario;
    let started = Instant::now();
    let mut recording = Recording::default();
    let mut metrics = Metrics::new(s);
    let mut steps = 0;
    let mut recorders = Recorders {
        memory: &mut recording,
        extra: recorder,
    };
    // The controller's matrices are sized at compile time: one loop per joint count.
    let looped: Option<LoopFn<P>> = match scene.nominal.nq() {
        6 => Some(run_loop::<6, P>),
        7 => Some(run_loop::<7, P>),
        _ => None,
    };
    let mut error = match looped {
        Some(looped) => looped(
            scene,
            stage,
            &mut recorders,
            &mut metrics,
            &mut steps,
            &mut progress,
        )
        .err(),
        None => Some(SimError::Setup(format!(
            "the task-space controller runs arms of {SUPPORTED_JOINTS:?} joints, not {}",
            scene.nominal.nq()
        ))),
    };
    // The registrations still in flight, also after a failure: they ran.
    if let Err(e) = stage.drain(&mut metrics, &mut recorders) {
        error.get_or_insert(e);
    }
    if let Err(e) = recorders.finish() {
        error.get_or_insert(e);
    }
    Ran {
        started,
        recording,
        metrics,
        steps,
        error,
    }
}

impl Ran {
    /// The summary of what ran.
    fn finish(self, scene: &Scene) -> RunResult {
        let s = &scene.scenario;
        let Ran {
            started,
            recording,
            mut metrics,
            steps,
            error,
        } = self;
        let mut summary = Summary {
            preset: s.preset.clone(),
            seed: s.seed,
            ..Summary::default()
        };
        metrics.finish(&mut summary, steps, s.run.controller_dt);
        summary.wall_time_s = started.elapsed().as_secs_f64();
        summary.realtime_factor = summary.sim_time_s / summary.wall_time_s.max(1e-9);
        RunResult {
            summary,
            recording,
            error,
            calibration: None,
        }
    }
}

/// The in-memory recording and the caller's recorder, told the same things.
struct Recorders<'a, 'r> {
    memory: &'a mut Recording,
    extra: Option<&'a mut (dyn Recorder + 'r)>,
}

impl Recorder for Recorders<'_, '_> {
    fn begin(&mut self, scene: &Scene) -> Result<()> {
        self.memory.begin(scene)?;
        self.extra.as_mut().map_or(Ok(()), |r| r.begin(scene))
    }
    fn profile(
        &mut self,
        profile: &Profile,
        record: &scanservo_estimation::IcpRecord,
    ) -> Result<()> {
        self.memory.profile(profile, record)?;
        self.extra
            .as_mut()
            .map_or(Ok(()), |r| r.profile(profile, record))
    }
    fn sample(&mut self, sample: &Sample<'_>) -> Result<()> {
        self.memory.sample(sample)?;
        self.extra.as_mut().map_or(Ok(()), |r| r.sample(sample))
    }
    fn finish(&mut self) -> Result<()> {
        self.memory.finish()?;
        self.extra.as_mut().map_or(Ok(()), |r| r.finish())
    }
    fn event(&mut self, event: &Event) -> Result<()> {
        self.memory.event(event)?;
        self.extra.as_mut().map_or(Ok(()), |r| r.event(event))
    }
}

/// The scanner in the loop: its model, the noise generator, and the faults of the scene
/// it sees (an occluder, spurious points, gaps).
struct ScannerStage {
    scanner: LineScanner,
    rng: rand::rngs::Xoshiro256PlusPlus,
    noise: bool,
    faults: Faults,
    /// W in the true sensor frame (the configured one with any mounting error).
    iso_s_w: Isometry3<f64>,
}

impl ScannerStage {
    fn new(scene: &Scene) -> Result<Self> {
        let s = &scene.scenario;
        let mut faults = Faults::new(&s.faults, s.seed, s.duration())?;
        if s.faults.occlusion.tool {
            // The tool's axis pointing away from the workpiece at the start.
            let mut data = Data::new(&scene.nominal);
            let fk = forward_kinematics(&scene.nominal, &mut data, &scene.q0)
                .map_err(|e| SimError::Setup(e.to_string()))?;
            let iso_w_o = scene.setup.iso_w_b
                * fk.frame_pose(scene.nominal.tip())
                    .map_err(|e| SimError::Setup(e.to_string()))?;
            let (lo, hi) = scene.mesh.bounding_box();
            let centre = iso_w_o * Point3::from((lo.coords + hi.coords) * 0.5);
            let tool = Point3::from(scene.setup.iso_w_t.translation.vector);
            let z = scene.setup.iso_w_t.rotation * Vector3::z();
            let axis = if z.dot(&(centre - tool)) > 0.0 { -z } else { z };
            faults.place_occluder(&tool, &axis)?;
            if let Some(occluder) = faults.occluder() {
                occluder.bvh(); // built now, not in the first scan
            }
        }
        let iso_w_s_true = scene.iso_w_s * faults.mounting();
        Ok(Self {
            scanner: LineScanner::new(s.scanner).map_err(|e| SimError::Setup(e.to_string()))?,
            rng: rand::rngs::Xoshiro256PlusPlus::seed_from_u64(s.seed),
            noise: s.run.noise,
            faults,
            iso_s_w: iso_w_s_true.inverse(),
        })
    }

    /// The profile of capture `c` (the real workpiece at `c.iso_s_o`, O_real in S, and any
    /// occluder) into `profile`, as the scanner delivers it: its faults applied and counted.
    fn scan(
        &mut self,
        scene: &Scene,
        c: &Capture<'_, '_>,
        metrics: &mut Metrics,
        profile: &mut Profile,
    ) -> Result<()> {
        let (iso_s_o, time) = (c.iso_s_o, c.time);
        let noise = if self.noise {
            Some(&mut self.rng)
        } else {
            None
        };
        let scanned = match self.faults.occluder() {
            Some(occluder) => self.scanner.scan_into(
                &[(&*scene.mesh, iso_s_o), (occluder, self.iso_s_w)],
                noise,
                profile,
            ),
            None => self
                .scanner
                .scan_into(&[(&*scene.mesh, iso_s_o)], noise, profile),
        };
        scanned.map_err(|e| fail(time, e))?;
        let mut corrupted = self.faults.corrupt(time, self.scanner.params(), profile);
        corrupted.masked_points = self.faults.mask(&scene.iso_w_s, profile);
        metrics.faults.corrupted(&corrupted, c.jitter);
        Ok(())
    }
}

/// [`run_loop`] for one joint count.
type LoopFn<P> =
    fn(&Scene, &mut dyn Stage, &mut dyn Recorder, &mut Metrics, &mut usize, &mut P) -> Result<()>;

/// Fig. 5.1, one controller period after the other; `steps` counts the periods done.
fn run_loop<const N: usize, P: FnMut(f64) -> bool>(
    scene: &Scene,
    stage: &mut dyn Stage,
    recorder: &mut dyn Recorder,
    metrics: &mut Metrics,
    steps: &mut usize,
    progress: &mut P,
) -> Result<()> {
    let s = &scene.scenario;
    let dt = s.run.controller_dt;
    let (total, scan_every, record_every) =
        (s.controller_steps(), s.scan_every(), s.run.record_every);
    let setup_err = |e: &dyn std::fmt::Display| SimError::Setup(e.to_string());
    let nominal = &scene.nominal;
    let mut data = Data::new(nominal);
    let mut data_calibrated = Data::new(nominal);
    let mut readings_off = ReadingsOff {
        data: Data::new(nominal),
        q: vec![0.0; nominal.nq()],
    };
    let mut plant = Plant::new(
        &scene.real,
        &scene.q0,
        s.run.plant_substeps,
        &s.faults.elastic,
    )?;
    let mut scanner = ScannerStage::new(scene)?;
    let mut ctrl = Controller::<N>::new(s.controller).map_err(|e| setup_err(&e))?;
    if s.run.null_space_to_initial {
        ctrl.set_null_space_target(&scene.q0)
            .map_err(|e| setup_err(&e))?;
    }
    let mut traj = Trajectory::new(s.trajectory, &scene.path).map_err(|e| setup_err(&e))?;
    let limits: Vec<f64> = nominal.joints().iter().map(|j| j.effort_limit).collect();
    let mut tau = vec![0.0; nominal.nq()];
    let mut feedforward = vec![0.0; nominal.nq()];
    // The torques the controller's last step expected along the desired motion.
    let mut expected = vec![0.0; nominal.nq()];
    let mut bodies = Vec::with_capacity(nominal.nq());
    let (iso_w_b, flange) = (scene.setup.iso_w_b, nominal.tip());
    let iso_b_t = iso_w_b.inverse() * scene.setup.iso_w_t;
    let force = &s.faults.process_force;
    recorder.begin(scene)?;
    for k in 0..total {
        let t = k as f64 * dt;
        // Sensors: the real and the nominal flange from the joint readings. The nominal
        // forward kinematics also serves the controller below.
        let mut sensed = plant.sense(t)?;
        let iso_b_e_real = sensed.frame_pose(flange, t)?;
        // The process force at the contact, and what elastic joints make of the readings.
        let f_b = force.force_in_base(&iso_b_t, t);
        if f_b != Vector3::zeros() {
            let contact = contact_on_flange(&iso_b_e_real, &iso_b_t);
            sensed.push(flange, &contact, &f_b, t)?;
        }
        let deflection = sensed.deflection(flange, t)?;
        metrics.faults.deformed(deflection, f_b.norm());
        let (slip, slipped) = scanner.faults.slip(t);
        injected(metrics, recorder, slipped)?;
        // O = E in the holder, moved by any slip.
        let iso_w_o_real = match slip {
            Some(slip) => iso_w_b * iso_b_e_real * slip,
            None => iso_w_b * iso_b_e_real,
        };
        let mut fk = forward_kinematics(nominal, &mut data, sensed.q()).map_err(|e| fail(t, e))?;
        let iso_b_e_nom = fk.frame_pose(flange).map_err(|e| fail(t, e))?;
        let iso_w_o_nom = iso_w_b * iso_b_e_nom;
        // Scanner and estimator (3.22, 3.27-3.28), unless the profile never arrives.
        if s.run.estimation && k % scan_every == 0 {
            let (dropped, event) = scanner.faults.dropped(t);
            injected(metrics, recorder, event)?;
            if dropped {
                metrics.faults.dropped();
            } else {
                // The joint readings paired with the profile: those of a moment `jitter`
                // off, to first order.
                let jitter = scanner.faults.jitter();
                let jittered = (jitter != 0.0)
                    .then(|| readings_off.kinematics(nominal, &sensed, jitter, t))
                    .transpose()?;
                let (paired, iso_w_o_paired) = match &jittered {
                    Some(fk_j) => (
                        fk_j,
                        iso_w_b * fk_j.frame_pose(flange).map_err(|e| fail(t, e))?,
                    ),
                    None => (&fk, iso_w_o_nom),
                };
                let capture = Capture {
                    time: t,
                    frame: (k / scan_every) as u64,
                    jitter,
                    iso_s_o: scanner.iso_s_w * iso_w_o_real,
                    iso_o_s: iso_w_o_paired.inverse() * scene.iso_w_s,
                    nominal: paired,
                    // The torques of now, not of the jittered moment: over a fraction of a
                    // millisecond they change by little.
                    joint_torques: sensed.joint_torques(),
                };
                scanner.scan(scene, &capture, metrics, stage.profile())?;
                stage.capture(&capture, metrics, recorder)?;
            }
        }
        let torques = JointTorques {
            measured: sensed.joint_torques(),
            expected: (k > 0).then_some(expected.as_slice()),
        };
        let estimate = stage.tick(t, &fk, torques, metrics, recorder)?;
        // Trajectory and controller (the nominal model or the estimator's calibrated one,
        // joint readings), torques clamped.
        traj.step();
        let desired = traj.desired(&scene.path);
        let mut calibrated = match stage.calibrated_model().zip(estimate.residual.as_ref()) {
            Some((model, residual)) if s.run.estimation => Some((
                forward_kinematics(model, &mut data_calibrated, sensed.q())
                    .map_err(|e| fail(t, e))?,
                residual,
            )),
            _ => None,
        };
        let out = match calibrated.as_mut() {
            Some((fk_calibrated, residual)) => ctrl.step_at(
                fk_calibrated,
                &scene.setup,
                sensed.v(),
                &desired,
                Some(*residual),
            ),
            None => {
                let fused = s.run.estimation.then_some(&estimate.correction);
                ctrl.step_at(&mut fk, &scene.setup, sensed.v(), &desired, fused)
            }
        }
        .map_err(|e| match e {
            ControlError::NonFinite(what) => SimError::NonFinite {
                time: t,
                what: what.into(),
            },
            other => fail(t, other),
        })?;
        // A process force the cell measures at the tool, fed forward through the joint axes
        // the controller knows best: the calibrated model's once there is one (the nominal
        // axes are off by the model error, a moment of some 0.4 Nm at 20 N).
        feedforward.fill(0.0);
        if force.feedforward && f_b != Vector3::zeros() {
            let (fk_force, iso_b_e) = match calibrated.as_mut() {
                Some((fk_calibrated, _)) => {
                    let iso_b_e = fk_calibrated.frame_pose(flange).map_err(|e| fail(t, e))?;
                    (fk_calibrated, iso_b_e)
                }
                None => (&mut fk, iso_b_e_nom),
            };
            let contact = contact_on_flange(&iso_b_e, &iso_b_t);
            let scale = -(1.0 + force.measurement_error);
            add_force_torques(fk_force, flange, &contact, &f_b, scale, &mut feedforward)
                .map_err(|e| fail(t, e))?;
        }
        if clamp(out.as_slice(), &feedforward, &limits, &mut tau) {
            metrics.torque_clamped();
        }
        let model_torques = ctrl.feedforward_torques().iter();
        for ((e, m), f) in expected.iter_mut().zip(model_torques).zip(&feedforward) {
            *e = m + f;
        }
        // Metrics (5.1)-(5.2).
        let correction = estimate.correction.pose;
        let frames = Frames::new(
            &iso_w_o_real,
            &iso_w_o_nom,
            &correction,
            &desired.pose,
            &scene.setup.iso_w_t,
        );
        let errors = metrics.update(t, &frames, &desired);
        if k % record_every == 0 {
            sensed.body_poses(&mut bodies);
            recorder.sample(&Sample {
                time: t,
                estimating: s.run.estimation,
                errors,
                path_speed_mm_s: metrics.contact_speed(&frames, dt * record_every as f64),
                desired_speed_mm_s: desired.p_dot * 1e3,
                tau: &tau,
                q: sensed.q(),
                iso_b_e_real,
                iso_e_o_real: slip.map_or(scene.setup.iso_e_o, |slip| scene.setup.iso_e_o * slip),
                iso_w_o_nominal: iso_w_o_nom,
                correction,
                covariance: estimate.covariance,
                iso_o_k: desired.pose,
                bodies_b: &bodies,
            })?;
            if !progress(k as f64 / total as f64) {
                return Err(SimError::Interrupted(t));
            }
        }
        // Plant: the real model, RK4 with the torques held.
        sensed.step(&tau, dt, t)?;
        if errors.control.0 > 100.0 {
            return Err(SimError::Diverged {
                time: t,
                control_error_mm: errors.control.0,
            });
        }
        *steps = k + 1;
    }
    Ok(())
}

/// A fault that happened now, counted and recorded.
fn injected(
    metrics: &mut Metrics,
    recorder: &mut dyn Recorder,
    event: Option<Event>,
) -> Result<()> {
    match event {
        Some(event) => {
            metrics.faults.injected(&event);
            recorder.event(&event)
        }
        None => Ok(()),
    }
}

/// Joint readings off by a capture-time jitter, and their nominal kinematics.
struct ReadingsOff {
    data: Data,
    q: Vec<f64>,
}

impl ReadingsOff {
    /// The nominal kinematics of the readings of `sensed` taken `jitter` earlier (to first
    /// order, q - q̇ jitter).
    fn kinematics<'a>(
        &'a mut self,
        nominal: &'a Model,
        sensed: &crate::plant::Sensed<'_>,
        jitter: f64,
        time: f64,
    ) -> Result<Kinematics<'a>> {
        for ((qj, q), v) in self.q.iter_mut().zip(sensed.q()).zip(sensed.v()) {
            *qj = q - v * jitter;
        }
        forward_kinematics(nominal, &mut self.data, &self.q).map_err(|e| fail(time, e))
    }
}

/// `tau` = `out` + `feedforward` clamped to ± `limits`; true if any was clamped.
fn clamp(out: &[f64], feedforward: &[f64], limits: &[f64], tau: &mut [f64]) -> bool {
    let mut clamped = false;
    for (((t, &o), &f), &l) in tau.iter_mut().zip(out).zip(feedforward).zip(limits) {
        let want = o + f;
        *t = want.clamp(-l, l);
        clamped |= *t != want;
    }
    clamped
}

/// The result of a run: the summary and recording of what ran, also when it failed.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The summary numbers (of the part that ran, if the run stopped early).
    pub summary: Summary,
    /// The recorded series.
    pub recording: Recording,
    /// Why the run stopped early, if it did.
    pub error: Option<SimError>,
    /// What a calibrating estimator learnt, to start a later run from.
    pub calibration: Option<Calibration>,
}

impl RunResult {
    /// A run of `scene` that stopped with `error` before its first period.
    pub(crate) fn not_started(scene: &Scene, error: SimError) -> Self {
        Self {
            summary: Summary {
                preset: scene.scenario.preset.clone(),
                seed: scene.scenario.seed,
                ..Summary::default()
            },
            recording: Recording::default(),
            error: Some(error),
            calibration: None,
        }
    }
}
