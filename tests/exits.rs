//! Every way a run can end returns the summary and recording of what ran and a typed error:
//! the end, an interrupt, a failing registration, a non-finite state, a joint leaving its
//! range, a diverging controller. The failures are provoked through an estimator that
//! wraps the thesis's one and corrupts its input or output from a given time on.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use scanservo::estimation::{
    Estimate, EstimationError, IcpRecord, JointTorques, Output, ProfileMeasurement, Registrar,
    Split,
};
use scanservo::icp::IcpError;
use scanservo::kinematics::{Kinematics, Model};
use scanservo::sim::{RunResult, Scenario, Scene, SimError, run, run_halves};

/// The thesis's estimator's halves, sabotaged from `from` (s) on: its input (the
/// registrar's) or its output.
struct Sabotage<'h, H: ?Sized> {
    inner: &'h mut H,
    from: f64,
    kind: Kind,
}

#[derive(Clone, Copy)]
enum Kind {
    /// The profile's pose in O becomes NaN: the registration rejects its points.
    NanPoints,
    /// The correction becomes NaN.
    NanCorrection,
    /// The correction jumps by this pose.
    Jump(Isometry3<f64>),
}

impl<U> Registrar<U> for Sabotage<'_, dyn Registrar<U> + '_> {
    fn register(
        &mut self,
        m: &ProfileMeasurement<'_>,
        update: &mut U,
    ) -> scanservo::estimation::Result<IcpRecord> {
        let mut m = *m;
        if matches!(self.kind, Kind::NanPoints) && m.time >= self.from {
            m.iso_o_s.translation.vector.x = f64::NAN;
        }
        self.inner.register(&m, update)
    }
}

impl<U> Output<U> for Sabotage<'_, dyn Output<U> + '_> {
    fn new_update(&self) -> U {
        self.inner.new_update()
    }
    fn apply(&mut self, update: &U) {
        self.inner.apply(update);
    }
    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>, torques: JointTorques<'_>) -> Estimate {
        let mut e = self.inner.tick(time, nominal, torques);
        if time >= self.from {
            match self.kind {
                Kind::NanPoints => {}
                Kind::NanCorrection => e.correction.pose.translation.vector.x = f64::NAN,
                Kind::Jump(jump) => e.correction.pose = jump * e.correction.pose,
            }
        }
        e
    }
    fn calibrated_model(&self) -> Option<&Model> {
        self.inner.calibrated_model()
    }
}

/// The estimation preset, 1.5 s of course: 2.4 s in all.
fn scene() -> Scene {
    let mut s = Scenario::preset("estimation").unwrap();
    s.trajectory.length = 0.01;
    s.run.settle_time = 0.05;
    Scene::new(&s).unwrap()
}

fn sabotaged(scene: &Scene, kind: Kind, from: f64) -> RunResult {
    let mut estimator = scene.filtering_estimator();
    let (registrar, output) = estimator.halves();
    let mut registrar = Sabotage {
        inner: registrar,
        from,
        kind,
    };
    let mut output = Sabotage {
        inner: output,
        from,
        kind,
    };
    run_halves(scene, &mut registrar, &mut output, None, |_| true)
}

/// The partial summary covers the periods up to the failure at `time`.
fn assert_partial(r: &RunResult, time: f64) {
    let s = &r.summary;
    let dt = 125e-6;
    assert!(
        (s.sim_time_s - time).abs() <= dt + 1e-12,
        "{} vs {time}",
        s.sim_time_s
    );
    assert_eq!(s.controller_steps, (s.sim_time_s / dt).round() as usize);
    assert!(s.max_model_error_mm > 5.0, "{}", s.max_model_error_mm);
    // A sample every 80 periods, up to the failing one (whose sample may be taken).
    let samples = r.recording.time_s.len();
    assert!(
        (s.controller_steps.div_ceil(80)..=s.controller_steps / 80 + 1).contains(&samples),
        "{samples} samples"
    );
    assert!(s.icp_runs > 0 && s.icp_runs == r.recording.icp.len());
}

#[test]
fn the_end_of_the_course_is_no_error() {
    let scene = scene();
    let r = run(&scene, &mut scene.filtering_estimator(), None, |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    assert_eq!(r.summary.controller_steps, scene.controller_steps());
}

#[test]
fn an_interrupt_keeps_the_summary_of_what_ran() {
    let scene = scene();
    let r = run(&scene, &mut scene.filtering_estimator(), None, |f| f < 0.5);
    let Some(SimError::Interrupted(t)) = r.error else {
        panic!("{:?}", r.error)
    };
    assert_partial(&r, t);
}

#[test]
fn a_failing_registration_keeps_the_summary_of_what_ran() {
    let scene = scene();
    let r = sabotaged(&scene, Kind::NanPoints, 1.2);
    let Some(SimError::Estimation(EstimationError::Registration { time, ref source })) = r.error
    else {
        panic!("{:?}", r.error)
    };
    assert!(matches!(source, IcpError::NonFinitePoint(_)), "{source}");
    assert!(r.error.as_ref().unwrap().to_string().contains("finite"));
    assert!((1.2..1.25).contains(&time), "{time}");
    assert_partial(&r, time);
}

#[test]
fn a_non_finite_state_keeps_the_summary_of_what_ran() {
    let scene = scene();
    let r = sabotaged(&scene, Kind::NanCorrection, 1.3);
    let Some(SimError::NonFinite { time, ref what }) = r.error else {
        panic!("{:?}", r.error)
    };
    assert!(what.contains("torque"), "{what}");
    assert!((1.3..1.31).contains(&time), "{time}");
    assert_partial(&r, time);
}

#[test]
fn a_diverging_controller_keeps_the_summary_of_what_ran() {
    let scene = scene();
    let jump = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.15),
        UnitQuaternion::identity(),
    );
    let r = sabotaged(&scene, Kind::Jump(jump), 1.4);
    let Some(SimError::Diverged {
        time,
        control_error_mm,
    }) = r.error
    else {
        panic!("{:?}", r.error)
    };
    assert!(
        control_error_mm > 100.0 && (1.4..1.41).contains(&time),
        "{time}"
    );
    assert_partial(&r, time);
}

#[test]
fn a_joint_leaving_its_range_keeps_the_summary_of_what_ran() {
    let scene = scene();
    // Turn the workpiece by 3 rad about the contact point and the flange's axis, toward the
    // nearer limit of joint 7: the contact stays (no divergence), joint 7 has to follow.
    let q7 = scene.q0()[6];
    let turn = UnitQuaternion::from_scaled_axis(Vector3::z() * 3.0 * q7.signum());
    let p = scene.path().frame(0.0).position;
    let about_k = Translation3::from(p) * turn * Translation3::from(-p);
    let r = sabotaged(&scene, Kind::Jump(about_k), 1.1);
    let Some(SimError::JointLimit { time, joint, .. }) = r.error else {
        panic!("{:?}", r.error)
    };
    assert!(time > 1.1 && joint == 7, "{time} {joint}");
    assert_partial(&r, time);
}
