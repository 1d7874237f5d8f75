//! The calibrating estimator (`[estimator] kind = "calibrating"`, preset `precision`) in the
//! closed loop: on the thesis's scenario it meets 0.05 mm / 0.05 deg (ten times as accurate
//! as the thesis's estimator, 0.51 mm / 0.57 deg), it locks on at once from random model
//! errors of Table 5.1's size that keep the thesis's estimator from locking on for seconds,
//! its model learnt from noise-free profiles reproduces the true correction over the whole
//! course, a late result updates it as of its capture, and a later run starts from what it
//! learnt.

use scanservo::estimation::{Estimate, JointTorques, Output, Split};
use scanservo::kinematics::{Kinematics, Model};
use scanservo::sim::{RunResult, Scenario, Scene, simulate};

fn run(extra: &str) -> RunResult {
    let scenario = Scenario::from_toml(extra, "precision").unwrap();
    let run = simulate(&Scene::new(&scenario).unwrap(), |_| true);
    assert!(run.error.is_none(), "{:?}", run.error);
    run
}

fn max_total(extra: &str) -> (f64, f64, f64) {
    let s = run(extra).summary;
    // Locked on (within 1 mm from then on) before the path starts at T_init = 1 s.
    assert!(
        s.lock_time_s.is_some_and(|t| t < 1.0),
        "{:?}",
        s.lock_time_s
    );
    (
        s.max_total_error_mm,
        s.max_total_error_deg,
        s.max_model_error_mm,
    )
}

#[test]
fn meets_0_05_mm_and_0_05_deg_on_the_thesis_scenario() {
    // The README's figures, 0.009-0.017 mm / 0.011-0.033 deg over noise seeds 1-5
    // (docs/estimation.md), held within 1.5x: the thesis's own seed (1) and the worst (4).
    for seed in [1, 4] {
        let (mm, deg, model) = max_total(&format!("seed = {seed}\n"));
        assert!(model > 10.0, "the model error is there: {model} mm");
        assert!(
            mm <= 0.026 && deg <= 0.05,
            "seed {seed}: {mm} mm, {deg} deg"
        );
    }
}

/// Noise-free profiles: the final model predicts the real contact frame at every recorded
/// configuration of the run to 0.3 µm / 0.0001 deg (docs/estimation.md: 0.2 µm /
/// 0.00004 deg), and the report has the
/// identified twists, their spread and the truth, one per joint and the base.
#[test]
fn noise_free_calibration_reproduces_the_true_correction_over_the_course() {
    let run = run("[loop]\nnoise = false\n");
    let c = run
        .summary
        .calibration
        .expect("the calibrating estimator reports");
    assert!(
        c.course_error_mm < 3e-4 && c.course_error_deg < 1e-4,
        "{} mm, {} deg",
        c.course_error_mm,
        c.course_error_deg
    );
    // One profile at a time within a period's budget, the lock-on's attempt is spread
    // over the first few profiles.
    assert!(
        c.locked_at_s.is_some_and(|t| t <= 0.01),
        "{:?}",
        c.locked_at_s
    );
    assert_eq!((c.twists.len(), c.sd.len(), c.truth.len()), (8, 8, 8));
    // The truth has the thesis's errors (2.25): 2 mm d_y at each joint.
    assert!(
        c.truth
            .iter()
            .any(|t| t[3..].iter().any(|v| v.abs() > 1e-3))
    );
    assert!(run.calibration.is_some());
}

/// A run writes its calibration, a later one starts from it: the starting model is the
/// learnt one. Files that do not fit are errors naming the key.
#[test]
fn a_later_run_starts_from_the_calibration() {
    let short = "[trajectory]\nlength = 0.02\n";
    let first = run(short);
    let calibration = first.calibration.expect("written");
    let dir = std::env::temp_dir().join(format!("scanservo-calibration-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("calibration.json");
    std::fs::write(&path, serde_json::to_string(&calibration).unwrap()).unwrap();
    let start = format!("[estimator]\nstart_from = {:?}\n", path.to_str().unwrap());
    let later = Scenario::from_toml(&format!("{short}\n{start}"), "precision").unwrap();
    let scene = Scene::new(&later).unwrap();
    let (twists, _) = scene.calibrating_estimator().unwrap().identified();
    for (got, want) in twists.iter().zip(&calibration.twists) {
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{got:?} vs {want:?}");
        }
    }
    let again = simulate(&scene, |_| true);
    assert!(again.error.is_none(), "{:?}", again.error);
    // Wrong sizes and missing files.
    let mut wrong = calibration.clone();
    wrong.twists.pop();
    std::fs::write(&path, serde_json::to_string(&wrong).unwrap()).unwrap();
    let err = Scene::new(&later)
        .err()
        .expect("7 twists for 8")
        .to_string();
    assert!(
        err.contains("estimator.start_from") && err.contains("error twists"),
        "{err}"
    );
    // Compliances the scenario does not identify (and an information matrix to match).
    let mut compliant = calibration.clone();
    compliant.compliance = vec![1e-6; 7];
    for row in &mut compliant.information {
        row.extend([0.0; 7]);
    }
    for j in 0..7 {
        let mut row = vec![0.0; 55];
        row[48 + j] = 1e10;
        compliant.information.push(row);
    }
    std::fs::write(&path, serde_json::to_string(&compliant).unwrap()).unwrap();
    let err = Scene::new(&later)
        .err()
        .expect("7 compliances for 0")
        .to_string();
    assert!(
        err.contains("joint compliances") && err.contains("compliance.prior"),
        "{err}"
    );
    // A scenario that identifies them starts from them.
    let identifying = format!("{short}\n{start}[estimator.calibration]\ncompliance.prior = 1e-5\n");
    let scene = Scene::new(&Scenario::from_toml(&identifying, "precision").unwrap()).unwrap();
    let started = scene.calibrating_estimator().unwrap().calibration();
    assert_eq!(started.compliance, compliant.compliance);
    assert_eq!(started.information, compliant.information);
    std::fs::remove_file(&path).unwrap();
    let err = Scene::new(&later).err().expect("no file").to_string();
    assert!(err.contains("estimator.start_from"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Model errors drawn uniformly in ±2 mm and ±1 deg per joint (Python's
/// `random.Random(seed)`, our seeds 13, 15 and 26): the thesis's estimator rejects every
/// registration of its first seconds on each (12.1, 15.6 and 15.4 mm max); on the third a
/// cold registration of the resting profile converges to a wrong minimum, and only the
/// acquisition's other starting hypotheses find the right one.
#[test]
fn locks_on_from_random_model_errors_the_thesis_estimator_misses() {
    for (d_y, q_deg) in [
        (
            "[-0.000964, 0.000741, 0.000736, 0.001397, -0.001257, -0.001078, -0.001411]",
            "[-0.5497, 0.468, -0.7396, 0.0626, -0.5722, -0.4107, -0.1368]",
        ),
        (
            "[0.001861, -0.001953, 0.000944, -0.001368, 0.001945, -0.001932, 0.001518]",
            "[0.3627, 0.7147, 0.9996, -0.5206, -0.3238, 0.4164, -0.4388]",
        ),
        (
            "[0.000989, -0.001189, -0.001179, 0.000403, -0.001773, 0.001105, 0.001058]",
            "[-0.9165, 0.3668, 0.0055, 0.2709, 0.9075, 0.9735, -0.1817]",
        ),
    ] {
        let (mm, deg, model) = max_total(&format!(
            "[robot]\nmodel_error_d_y = {d_y}\nmodel_error_q_deg = {q_deg}\n"
        ));
        assert!(model > 10.0, "{model} mm");
        assert!(mm < 0.1 && deg < 0.1, "{mm} mm, {deg} deg");
    }
}

/// Five times the thesis's path speed (35 mm/s): the controller on the calibrated model,
/// whose Jacobian and J̇ q̇ include how the correction changes with q, stays within
/// 0.05 mm / 0.05 deg (it gave 0.015 mm / 0.019 deg); fusing the same estimate as an
/// exogenous correction of the nominal model's output (4.14)-(4.17) follows late (it gave
/// 0.11 mm).
#[test]
fn the_calibrated_model_follows_the_course_at_five_times_the_speed() {
    let fast = "[trajectory]\nspeed = 0.035\n";
    let (mm, deg, _) = max_total(fast);
    assert!(mm < 0.05 && deg < 0.05, "{mm} mm, {deg} deg");
    let fused = run(&format!(
        "{fast}[estimator.calibration]\noutput.calibrated_control = false\n"
    ))
    .summary;
    assert!(
        fused.max_control_error_mm > 2.0 * mm,
        "fused {} mm, calibrated {mm} mm",
        fused.max_control_error_mm
    );
}

/// The estimate's covariance: none before the lock-on, then the prediction's spread,
/// symmetric positive definite, shrinking as the course is learnt, and of the size of the
/// errors actually made (within 0.05 mm and 0.05 deg at one sigma at the end).
#[test]
fn the_estimate_carries_the_predictions_covariance() {
    struct Watch<'o, U> {
        inner: &'o mut dyn Output<U>,
        seen: Vec<(f64, Option<nalgebra::Matrix6<f64>>)>,
    }
    impl<U> Output<U> for Watch<'_, U> {
        fn new_update(&self) -> U {
            self.inner.new_update()
        }
        fn apply(&mut self, update: &U) {
            self.inner.apply(update);
        }
        fn tick(
            &mut self,
            time: f64,
            nominal: &Kinematics<'_>,
            torques: JointTorques<'_>,
        ) -> Estimate {
            let e = self.inner.tick(time, nominal, torques);
            self.seen.push((time, e.covariance));
            e
        }
        fn calibrated_model(&self) -> Option<&Model> {
            self.inner.calibrated_model()
        }
    }
    let scenario = Scenario::from_toml("[trajectory]\nlength = 0.02\n", "precision").unwrap();
    let scene = Scene::new(&scenario).unwrap();
    let mut estimator = scene.calibrating_estimator().unwrap();
    let (registrar, output) = estimator.halves();
    let mut watch = Watch {
        inner: output,
        seen: Vec::new(),
    };
    let run = scanservo::sim::run_halves(&scene, registrar, &mut watch, None, |_| true);
    assert!(run.error.is_none(), "{:?}", run.error);
    assert!(
        watch.seen[0].1.is_none(),
        "nothing known before the first profile"
    );
    let with: Vec<_> = watch
        .seen
        .iter()
        .filter_map(|(t, c)| c.map(|c| (*t, c)))
        .collect();
    assert!(
        with.len() > watch.seen.len() / 2,
        "{} of {}",
        with.len(),
        watch.seen.len()
    );
    for (t, c) in &with {
        assert!(
            (c - c.transpose()).amax() <= 1e-12 * c.amax(),
            "t = {t}: not symmetric"
        );
        assert!(c.cholesky().is_some(), "t = {t}: not positive definite");
    }
    let sd = |c: &nalgebra::Matrix6<f64>, k: usize| c[(k, k)].sqrt();
    let (first, last) = (with[0].1, with[with.len() - 1].1);
    assert!(
        first.trace() > last.trace(),
        "it learns: {} -> {}",
        first.trace(),
        last.trace()
    );
    for k in 0..3 {
        assert!(sd(&last, k) < 5e-5, "translation sd {}", sd(&last, k));
        assert!(
            sd(&last, k + 3) < 0.05f64.to_radians(),
            "rotation sd {}",
            sd(&last, k + 3)
        );
    }
}

/// The registrations on a second thread (`[loop] pipelined`) give the same run to the bit
/// as in the loop's thread: the output sees each update at its due time however fast the
/// other thread runs. A short course, with the preset's 2 ms, with no latency (then the
/// loop waits for every result), and with modelled compute times of a registrar that
/// takes one profile at a time and a budget of 2.5 periods (so it skips profiles).
#[test]
fn a_pipelined_run_equals_the_run_in_line() {
    let modelled = "icp_latency_measured = true\nicp_one_at_a_time = true\n\
                    icp_compute = \"modelled\"\n[estimator]\nbudget_us = 2500.0\n";
    for (latency, rest) in [("0.002", ""), ("0.0", ""), ("0.002", modelled)] {
        let base = format!(
            "[trajectory]\nlength = 0.02\n[loop]\nsettle_time = 0.2\nicp_latency = {latency}\n"
        );
        let loop_keys = |pipelined: bool| {
            let mut keys = format!("{base}pipelined = {pipelined}\n");
            keys.push_str(rest);
            keys
        };
        let in_line = run(&loop_keys(false));
        let pipelined = run(&loop_keys(true));
        let s = pipelined.summary.machine_independent();
        assert_eq!(
            s,
            in_line.summary.machine_independent(),
            "latency {latency}"
        );
        assert!(s.icp_runs > 3000, "{} registrations", s.icp_runs);
        // Every registration in one mode: a lock-on first, then tracking; no slip here.
        let c = &s.compute;
        let modes = c.acquisition.profiles + c.tracking.profiles + c.slip.profiles;
        assert_eq!(modes, s.icp_runs);
        assert!(c.acquisition.profiles >= 1 && c.slip.profiles == 0, "{c:?}");
        if rest.is_empty() {
            assert_eq!(c.budget_us, 1000.0);
        } else {
            assert_eq!(c.budget_us, 2500.0);
            assert!(c.not_registered > 0, "{c:?}");
        }
        assert_eq!(pipelined.recording.time_s, in_line.recording.time_s);
        assert_eq!(pipelined.recording.q, in_line.recording.q);
        assert_eq!(pipelined.calibration, in_line.calibration);
        let records = |r: &RunResult| -> Vec<_> {
            r.recording
                .icp
                .iter()
                .map(|i| (i.time_s, i.points, i.iterations, i.status))
                .collect()
        };
        assert_eq!(records(&pipelined), records(&in_line));
    }
}

/// A registration whose result comes late (`[loop] icp_latency`) updates the calibration as
/// of its capture's configuration: at five times the speed and a profile every 5 ms, 4.5 ms
/// of latency (the arm moves 0.16 mm meanwhile) adds under 5 µm to the max total error (it
/// gave 0.0226 mm against 0.0213 mm) and leaves the final model the same to 1 µm over the
/// course (3.19 µm against 3.22 µm).
#[test]
fn a_late_result_updates_the_calibration_as_of_its_capture() {
    let base = "[trajectory]\nspeed = 0.035\n[loop]\nscan_period = 0.005\n";
    let on_time = run(base).summary;
    let late = run(&format!("{base}icp_latency = 0.0045\n")).summary;
    assert!(
        late.max_total_error_mm < on_time.max_total_error_mm + 0.005,
        "late {} mm, on time {} mm",
        late.max_total_error_mm,
        on_time.max_total_error_mm
    );
    let course = |s: &scanservo::sim::Summary| s.calibration.as_ref().unwrap().course_error_mm;
    assert!(
        (course(&late) - course(&on_time)).abs() < 1e-3,
        "final models {} mm and {} mm over the course",
        course(&late),
        course(&on_time)
    );
}

/// `output.lock_on_time_constant`: the lock-on's correction of centimetres reaches the output as
/// a blend, not a step: the estimate moves at most its remaining step times the sample
/// period over the time constant per sample, where without it it jumps at once.
#[test]
fn a_lock_on_blend_has_no_step() {
    let short = "[trajectory]\nlength = 0.01\n";
    let largest_jump = |extra: &str| {
        let r = run(&format!("{short}{extra}")).recording;
        let e = &r.pose_estimation_error_mm;
        let dt = r.time_s[1] - r.time_s[0];
        let jump = (1..e.len())
            .filter(|&i| r.time_s[i] < 0.5)
            .map(|i| (e[i] - e[i - 1]).abs())
            .fold(0.0, f64::max);
        (jump, dt, e[0])
    };
    let (step, _, at_start) = largest_jump("");
    let (blend, dt, _) =
        largest_jump("[estimator.calibration]\noutput.lock_on_time_constant = 0.15\n");
    assert!(
        at_start > 10.0 && step > 10.0,
        "{at_start} mm, jump {step} mm"
    );
    assert!(blend < 1.2 * at_start * dt / 0.15, "{blend} mm in {dt} s");
}
