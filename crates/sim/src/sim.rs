//! The closed loop of Fig. 5.1, every 125 µs: sensors (the real and the nominal forward
//! kinematics of the joint readings), the scanner and the estimator (every 50 ms), the
//! trajectory, the controller on the nominal model, the metrics, the recorders and the
//! plant. Each part lives in its own module; [`run`] wires them.

use std::time::Instant;

use scanservo_estimation::{Calibration, Output, Registrar, Split};
use scanservo_scanner::Profile;

use crate::closed_loop::{LoopFn, run_loop};
use crate::error::{Result, SimError};
use crate::evaluation;
use crate::faults::Event;
use crate::metrics::Metrics;
use crate::recorder::{JointReading, Recorder, Recording, Sample};
use crate::scenario::EstimatorKind;
use crate::scene::{SUPPORTED_JOINTS, Scene};
use crate::scheduler::{InLine, Pipelined, Stage, cores, pipelines};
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
    let s = &scene.scenario();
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
/// loop's thread, or on a second one (`[loop] pipelined`, with a fixed or modelled compute
/// time), its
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
    let r = &scene.scenario().run;
    let pipelined = r.pipelined.unwrap_or(cores() >= 2) && r.estimation && pipelines(r);
    let ran = if pipelined {
        Pipelined::with(scene.nominal(), registrar, output, r, |stage| {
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
    let started = Instant::now();
    let mut recording = Recording::default();
    let mut metrics = Metrics::new(scene);
    let mut steps = 0;
    let mut recorders = WithMemory {
        memory: &mut recording,
        extra: recorder,
    };
    // The controller's matrices are sized at compile time: one loop per joint count.
    let looped: Option<LoopFn<P>> = match scene.nominal().nq() {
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
            scene.nominal().nq()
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
        let s = &scene.scenario();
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
struct WithMemory<'a, 'r> {
    memory: &'a mut Recording,
    extra: Option<&'a mut (dyn Recorder + 'r)>,
}

impl Recorder for WithMemory<'_, '_> {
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
    fn joints(&mut self, reading: &JointReading<'_>) -> Result<()> {
        self.extra.as_mut().map_or(Ok(()), |r| r.joints(reading))
    }
    fn unregistered(&mut self, profile: &Profile, time: f64) -> Result<()> {
        self.extra
            .as_mut()
            .map_or(Ok(()), |r| r.unregistered(profile, time))
    }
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
                preset: scene.scenario().preset.clone(),
                seed: scene.scenario().seed,
                ..Summary::default()
            },
            recording: Recording::default(),
            error: Some(error),
            calibration: None,
        }
    }
}
