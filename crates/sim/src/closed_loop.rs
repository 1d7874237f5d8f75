//! One controller period after the other (Fig. 5.1): sensors (the real and the nominal
//! forward kinematics of the joint readings), the scanner and the estimator's stage, the
//! trajectory and the controller, the metrics and the recorders, the plant.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use scanservo_control::{ControlError, Controller, Desired, Trajectory};
use scanservo_estimation::{Estimate, JointTorques};
use scanservo_kinematics::{Data, Kinematics, Model, forward_kinematics};
use scanservo_scanner::{LineScanner, Profile};

use crate::elastic::{add_force_torques, contact_on_flange};
use crate::error::{Result, SimError, fail};
use crate::faults::{Event, Faults};
use crate::metrics::{Errors, Frames, Metrics};
use crate::plant::{Plant, Sensed};
use crate::recorder::{JointReading, Recorder, Sample};
use crate::scenario::EstimatorKind;
use crate::scene::Scene;
use crate::scheduler::{Capture, Stage};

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
        let s = &scene.scenario();
        let mut faults = Faults::new(&s.faults, s.seed, scene.duration())?;
        if s.faults.occlusion.tool {
            // The tool's axis pointing away from the workpiece at the start.
            let mut data = Data::new(scene.nominal());
            let fk = forward_kinematics(scene.nominal(), &mut data, scene.q0())
                .map_err(SimError::part("the occluding tool's placement"))?;
            let iso_w_o = scene.setup().iso_w_b
                * fk.frame_pose(scene.nominal().tip())
                    .map_err(SimError::part("the occluding tool's placement"))?;
            let (lo, hi) = scene.mesh().bounding_box();
            let centre = iso_w_o * Point3::from((lo.coords + hi.coords) * 0.5);
            let tool = Point3::from(scene.setup().iso_w_t.translation.vector);
            let z = scene.setup().iso_w_t.rotation * Vector3::z();
            let axis = if z.dot(&(centre - tool)) > 0.0 { -z } else { z };
            faults.place_occluder(&tool, &axis)?;
            if let Some(occluder) = faults.occluder() {
                occluder.bvh(); // built now, not in the first scan
            }
        }
        let iso_w_s_true = scene.iso_w_s() * faults.mounting();
        Ok(Self {
            scanner: LineScanner::new(s.scanner).map_err(SimError::part("the scanner"))?,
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
                &[(scene.mesh(), iso_s_o), (occluder, self.iso_s_w)],
                noise,
                profile,
            ),
            None => self
                .scanner
                .scan_into(&[(scene.mesh(), iso_s_o)], noise, profile),
        };
        scanned.map_err(|e| fail(time, e))?;
        let mut corrupted = self.faults.corrupt(time, self.scanner.params(), profile);
        corrupted.masked_points = self.faults.mask(&scene.iso_w_s(), profile);
        metrics.faults.corrupted(&corrupted, c.jitter);
        Ok(())
    }
}

/// [`run_loop`] for one joint count.
pub(crate) type LoopFn<P> =
    fn(&Scene, &mut dyn Stage, &mut dyn Recorder, &mut Metrics, &mut usize, &mut P) -> Result<()>;

/// Fig. 5.1, one controller period after the other; `steps` counts the periods done.
pub(crate) fn run_loop<const N: usize, P: FnMut(f64) -> bool>(
    scene: &Scene,
    stage: &mut dyn Stage,
    recorder: &mut dyn Recorder,
    metrics: &mut Metrics,
    steps: &mut usize,
    progress: &mut P,
) -> Result<()> {
    let s = &scene.scenario();
    let dt = s.run.controller_dt;
    let (total, scan_every, record_every) =
        (scene.controller_steps(), s.scan_every(), s.run.record_every);
    let nominal = &scene.nominal();
    let Parts {
        mut plant,
        mut sensors,
        mut control,
        mut data,
        mut bodies,
    } = Parts::<N>::new(scene)?;
    recorder.begin(scene)?;
    for k in 0..total {
        let t = k as f64 * dt;
        // Sensors: the real and the nominal flange from the joint readings. The nominal
        // forward kinematics also serves the controller below.
        let mut sensed = plant.sense(t)?;
        let world = World::sense(
            scene,
            &mut sensed,
            &mut sensors.scanner,
            metrics,
            recorder,
            t,
        )?;
        let mut fk = forward_kinematics(nominal, &mut data, sensed.q()).map_err(|e| fail(t, e))?;
        let iso_b_e_nom = fk.frame_pose(nominal.tip()).map_err(|e| fail(t, e))?;
        let iso_w_o_nom = scene.setup().iso_w_b * iso_b_e_nom;
        // Scanner and estimator (3.22, 3.27-3.28), unless the profile never arrives.
        if s.run.estimation && k % scan_every == 0 {
            let now = Now {
                t,
                frame: (k / scan_every) as u64,
                sensed: &sensed,
                fk: &fk,
                world: &world,
                iso_w_o_nom,
            };
            take_profile(scene, &mut sensors, stage, &now, metrics, recorder)?;
        }
        let torques = control.torques(&sensed, k);
        let estimate = stage.tick(t, &fk, torques, metrics, recorder)?;
        halt_if_blind(scene, &mut control.traj, metrics, recorder, t)?;
        let calibrated = stage.calibrated_model();
        let desired = control.step(
            scene, calibrated, &estimate, &sensed, &mut fk, &world, metrics, t,
        )?;
        let period = Period {
            k,
            t,
            sensed: &sensed,
            world: &world,
            iso_w_o_nom,
            estimate: &estimate,
            desired: &desired,
            tau: &control.tau,
        };
        let errors = measure(scene, &period, metrics, recorder, &mut bodies)?;
        if k % record_every == 0 && !progress(k as f64 / total as f64) {
            return Err(SimError::Interrupted(t));
        }
        // Plant: the real model, RK4 with the torques held.
        sensed.step(&control.tau, dt, t)?;
        diverged(&errors, t)?;
        *steps = k + 1;
        if control.traj.halted_at().is_some() && desired.p_dot.abs() < AT_REST {
            break;
        }
    }
    Ok(())
}

/// The desired path speed below which a halted motion counts as at rest (m/s): a stopped
/// run ends there.
const AT_REST: f64 = 1e-6;

/// Halts the trajectory `traj` when the calibrating estimator has used no registration
/// for longer than `estimator.max_blind_s` at `t` (once): the event is logged and
/// recorded.
fn halt_if_blind(
    scene: &Scene,
    traj: &mut Trajectory,
    metrics: &mut Metrics,
    recorder: &mut dyn Recorder,
    t: f64,
) -> Result<()> {
    let s = scene.scenario();
    let watched = s.run.estimation && s.estimator.kind == EstimatorKind::Calibrating;
    let blind_s = metrics.blind_for(t);
    if !watched || traj.halted_at().is_some() || blind_s <= s.estimator.max_blind_s {
        return Ok(());
    }
    traj.halt();
    let event = metrics.stopped(crate::summary::StopReport {
        at_s: t,
        blind_s,
        rest_at_m: traj.raw_parameter(t),
    });
    recorder.event(&event)
}

/// The loop's parts, built once: the plant, the sensors, the controller, the nominal
/// kinematics' workspace and a buffer for the real body poses.
struct Parts<'s, const N: usize> {
    plant: Plant<'s>,
    sensors: Sensors,
    control: ControlStage<N>,
    data: Data,
    bodies: Vec<Isometry3<f64>>,
}

impl<'s, const N: usize> Parts<'s, N> {
    fn new(scene: &'s Scene) -> Result<Self> {
        let (s, nominal) = (&scene.scenario(), &scene.nominal());
        Ok(Self {
            plant: Plant::new(
                scene.real(),
                scene.q0(),
                s.run.plant_substeps,
                &s.faults.elastic,
            )?,
            sensors: Sensors {
                scanner: ScannerStage::new(scene)?,
                readings_off: ReadingsOff {
                    data: Data::new(nominal),
                    q: vec![0.0; nominal.nq()],
                },
            },
            control: ControlStage::new(scene)?,
            data: Data::new(nominal),
            bodies: Vec::with_capacity(nominal.nq()),
        })
    }
}

/// What a period ends with, for its metrics and its sample.
struct Period<'a, 'p> {
    k: usize,
    t: f64,
    sensed: &'a Sensed<'p>,
    world: &'a World,
    iso_w_o_nom: Isometry3<f64>,
    estimate: &'a Estimate,
    desired: &'a Desired,
    tau: &'a [f64],
}

/// The period's errors (5.1)-(5.2) into the metrics, and every `record_every`-th period a
/// sample to the recorders (`bodies` a buffer for the real body poses).
fn measure(
    scene: &Scene,
    p: &Period<'_, '_>,
    metrics: &mut Metrics,
    recorder: &mut dyn Recorder,
    bodies: &mut Vec<Isometry3<f64>>,
) -> Result<Errors> {
    let s = &scene.scenario();
    let correction = p.estimate.correction.pose;
    let frames = Frames::new(
        &p.world.iso_w_o_real,
        &p.iso_w_o_nom,
        &correction,
        &p.desired.pose,
        &scene.setup().iso_w_t,
    );
    let errors = metrics.update(p.t, &frames, p.desired);
    recorder.joints(&JointReading {
        time: p.t,
        q: p.sensed.q(),
        v: p.sensed.v(),
        effort: p.sensed.joint_torques(),
    })?;
    let record_every = s.run.record_every;
    if p.k.is_multiple_of(record_every) {
        p.sensed.body_poses(bodies);
        recorder.sample(&Sample {
            time: p.t,
            estimating: s.run.estimation,
            errors,
            path_speed_mm_s: metrics
                .contact_speed(&frames, s.run.controller_dt * record_every as f64),
            desired_speed_mm_s: p.desired.p_dot * 1e3,
            tau: p.tau,
            q: p.sensed.q(),
            iso_b_e_real: p.world.iso_b_e_real,
            iso_e_o_real: p.world.iso_e_o_real(scene),
            iso_w_o_nominal: p.iso_w_o_nom,
            correction,
            covariance: p.estimate.covariance,
            iso_o_k: p.desired.pose,
            bodies_b: bodies,
            frames,
        })?;
    }
    Ok(errors)
}

/// The real world of a period: the real flange, the process force at the contact, a slip
/// of the workpiece in its holder, and the real workpiece.
struct World {
    iso_b_e_real: Isometry3<f64>,
    /// The process force (N, in B).
    f_b: Vector3<f64>,
    slip: Option<Isometry3<f64>>,
    iso_w_o_real: Isometry3<f64>,
}

impl World {
    /// The real flange of the readings `sensed` at `time`, the process force pushed onto
    /// the joints (what elastic joints make of the readings), and any slip of the
    /// workpiece then (counted and recorded as injected).
    fn sense(
        scene: &Scene,
        sensed: &mut Sensed<'_>,
        scanner: &mut ScannerStage,
        metrics: &mut Metrics,
        recorder: &mut dyn Recorder,
        time: f64,
    ) -> Result<Self> {
        let (iso_w_b, flange) = (scene.setup().iso_w_b, scene.nominal().tip());
        let iso_b_t = scene.iso_b_t();
        let iso_b_e_real = sensed.frame_pose(flange, time)?;
        let f_b = scene
            .scenario()
            .faults
            .process_force
            .force_in_base(&iso_b_t, time);
        if f_b != Vector3::zeros() {
            let contact = contact_on_flange(&iso_b_e_real, &iso_b_t);
            sensed.push(flange, &contact, &f_b, time)?;
        }
        let deflection = sensed.deflection(flange, time)?;
        metrics.faults.deformed(deflection, f_b.norm());
        let (slip, slipped) = scanner.faults.slip(time);
        injected(metrics, recorder, slipped)?;
        // O = E in the holder, moved by any slip.
        let iso_w_o_real = match slip {
            Some(slip) => iso_w_b * iso_b_e_real * slip,
            None => iso_w_b * iso_b_e_real,
        };
        Ok(Self {
            iso_b_e_real,
            f_b,
            slip,
            iso_w_o_real,
        })
    }

    /// The real workpiece on the flange (moved by any slip).
    fn iso_e_o_real(&self, scene: &Scene) -> Isometry3<f64> {
        let iso_e_o = scene.setup().iso_e_o;
        self.slip.map_or(iso_e_o, |slip| iso_e_o * slip)
    }
}

/// The scanner, and the joint readings it pairs with a profile (off by the capture jitter).
struct Sensors {
    scanner: ScannerStage,
    readings_off: ReadingsOff,
}

/// What a period knows when a profile is taken.
struct Now<'a, 'p, 'k> {
    t: f64,
    /// The scanner's frame counter.
    frame: u64,
    sensed: &'a Sensed<'p>,
    fk: &'a Kinematics<'k>,
    world: &'a World,
    iso_w_o_nom: Isometry3<f64>,
}

/// A profile taken now (unless a dropout keeps it), with the joint readings paired with
/// it (those of a moment `jitter` off, to first order), handed to the estimator's stage.
fn take_profile(
    scene: &Scene,
    sensors: &mut Sensors,
    stage: &mut dyn Stage,
    now: &Now<'_, '_, '_>,
    metrics: &mut Metrics,
    recorder: &mut dyn Recorder,
) -> Result<()> {
    let Sensors {
        scanner,
        readings_off,
    } = sensors;
    let t = now.t;
    let (dropped, event) = scanner.faults.dropped(t);
    injected(metrics, recorder, event)?;
    if dropped {
        metrics.faults.dropped();
        return Ok(());
    }
    let nominal = &scene.nominal();
    let jitter = scanner.faults.jitter();
    let jittered = (jitter != 0.0)
        .then(|| readings_off.kinematics(nominal, now.sensed, jitter, t))
        .transpose()?;
    let (paired, iso_w_o_paired) = match &jittered {
        Some(fk_j) => {
            let iso_b_e = fk_j.frame_pose(nominal.tip()).map_err(|e| fail(t, e))?;
            (fk_j, scene.setup().iso_w_b * iso_b_e)
        }
        None => (now.fk, now.iso_w_o_nom),
    };
    let capture = Capture {
        time: t,
        frame: now.frame,
        jitter,
        iso_s_o: scanner.iso_s_w * now.world.iso_w_o_real,
        iso_o_s: iso_w_o_paired.inverse() * scene.iso_w_s(),
        nominal: paired,
        // The torques of now, not of the jittered moment: over a fraction of a
        // millisecond they change by little.
        joint_torques: now.sensed.joint_torques(),
    };
    scanner.scan(scene, &capture, metrics, stage.profile())?;
    stage.capture(&capture, metrics, recorder)
}

/// The trajectory and the controller, with the torque buffers they keep.
struct ControlStage<const N: usize> {
    ctrl: Controller<N>,
    traj: Trajectory,
    data_calibrated: Data,
    limits: Vec<f64>,
    tau: Vec<f64>,
    feedforward: Vec<f64>,
    /// The torques the controller's last step expected along the desired motion.
    expected: Vec<f64>,
}

impl<const N: usize> ControlStage<N> {
    fn new(scene: &Scene) -> Result<Self> {
        let s = &scene.scenario();
        let nominal = &scene.nominal();
        let mut ctrl =
            Controller::<N>::new(s.controller).map_err(SimError::part("the controller"))?;
        if s.run.null_space_to_initial {
            ctrl.set_null_space_target(scene.q0())
                .map_err(SimError::part("the null-space target"))?;
        }
        Ok(Self {
            ctrl,
            traj: scene.trajectory()?,
            data_calibrated: Data::new(nominal),
            limits: nominal.joints().iter().map(|j| j.effort_limit).collect(),
            tau: vec![0.0; nominal.nq()],
            feedforward: vec![0.0; nominal.nq()],
            expected: vec![0.0; nominal.nq()],
        })
    }

    /// The torques of period `k`: the readings, and from the second period on those the
    /// controller's last step expected.
    fn torques<'a>(&'a self, sensed: &'a Sensed<'_>, k: usize) -> JointTorques<'a> {
        JointTorques {
            measured: sensed.joint_torques(),
            expected: (k > 0).then_some(self.expected.as_slice()),
        }
    }

    /// Trajectory and controller (the nominal model `fk`, or the estimator's calibrated
    /// one with the residual), the process force fed forward, torques clamped into
    /// `tau`; the desired motion of the period.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        scene: &Scene,
        calibrated_model: Option<&Model>,
        estimate: &Estimate,
        sensed: &Sensed<'_>,
        fk: &mut Kinematics<'_>,
        world: &World,
        metrics: &mut Metrics,
        t: f64,
    ) -> Result<Desired> {
        let s = &scene.scenario();
        self.traj.step();
        let desired = self.traj.desired(scene.path());
        let mut calibrated = match calibrated_model.zip(estimate.residual.as_ref()) {
            Some((model, residual)) if s.run.estimation => Some((
                forward_kinematics(model, &mut self.data_calibrated, sensed.q())
                    .map_err(|e| fail(t, e))?,
                residual,
            )),
            _ => None,
        };
        let out = match calibrated.as_mut() {
            Some((fk_calibrated, residual)) => self.ctrl.step_at(
                fk_calibrated,
                scene.setup(),
                sensed.v(),
                &desired,
                Some(*residual),
            ),
            None => {
                let fused = s.run.estimation.then_some(&estimate.correction);
                self.ctrl
                    .step_at(fk, scene.setup(), sensed.v(), &desired, fused)
            }
        }
        .map_err(|e| match e {
            ControlError::NonFinite(what) => SimError::NonFinite {
                time: t,
                what: what.into(),
            },
            other => fail(t, other),
        })?;
        let out = *out;
        let feedforward = &mut self.feedforward;
        match calibrated.as_mut() {
            Some((fk_calibrated, _)) => {
                feed_forward_force(scene, fk_calibrated, world, feedforward, t)?
            }
            None => feed_forward_force(scene, fk, world, feedforward, t)?,
        }
        if clamp(
            out.as_slice(),
            &self.feedforward,
            &self.limits,
            &mut self.tau,
        ) {
            metrics.torque_clamped();
        }
        let model_torques = self.ctrl.feedforward_torques().iter();
        let pairs = self.expected.iter_mut().zip(model_torques);
        for ((e, m), f) in pairs.zip(&self.feedforward) {
            *e = m + f;
        }
        Ok(desired)
    }
}

/// A process force the cell measures at the tool, fed forward through the joint axes
/// the controller knows best (`fk`), into `feedforward`: the calibrated model's once there is one (the
/// nominal axes are off by the model error, a moment of some 0.4 Nm at 20 N).
fn feed_forward_force(
    scene: &Scene,
    fk: &mut Kinematics<'_>,
    world: &World,
    feedforward: &mut [f64],
    t: f64,
) -> Result<()> {
    feedforward.fill(0.0);
    let force = &scene.scenario().faults.process_force;
    if !force.feedforward || world.f_b == Vector3::zeros() {
        return Ok(());
    }
    let flange = scene.nominal().tip();
    let iso_b_t = scene.iso_b_t();
    let iso_b_e = fk.frame_pose(flange).map_err(|e| fail(t, e))?;
    let contact = contact_on_flange(&iso_b_e, &iso_b_t);
    let scale = -(1.0 + force.measurement_error);
    add_force_torques(fk, flange, &contact, &world.f_b, scale, feedforward).map_err(|e| fail(t, e))
}

/// A control error (mm) beyond which the controller no longer follows the path: two orders
/// above the model error any preset corrects, so no run that recovers is stopped.
const DIVERGED_MM: f64 = 100.0;

/// The controller no longer follows the path: its control error beyond [`DIVERGED_MM`].
fn diverged(errors: &Errors, time: f64) -> Result<()> {
    if errors.control.0 > DIVERGED_MM {
        return Err(SimError::Diverged {
            time,
            control_error_mm: errors.control.0,
        });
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
