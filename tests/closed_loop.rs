//! The closed loop of thesis chapter 5 end to end: without pose estimation the tool misses
//! the path by the model error (§5.2); with it the miss shrinks by an order of magnitude
//! (§5.3); PD leaves a larger control error than PID (§5.4); runs are deterministic; bad
//! configuration is rejected with a message naming the key.

use scanservo::sim::{RunResult, Scenario, Scene, SimError, simulate};

fn run(preset: &str) -> RunResult {
    let scenario = Scenario::preset(preset).unwrap();
    let scene = Scene::new(&scenario).unwrap();
    let r = simulate(&scene, |_| true);
    assert!(r.error.is_none(), "{preset}: {:?}", r.error);
    r
}

#[test]
fn without_estimation_the_tool_misses_the_path_by_the_model_error() {
    let s = run("no-estimation").summary;
    assert!(
        (5.0..=20.0).contains(&s.max_model_error_mm),
        "model error {}",
        s.max_model_error_mm
    );
    assert!(
        (5.0..=20.0).contains(&s.max_total_error_mm),
        "total error {}",
        s.max_total_error_mm
    );
    assert!(
        s.max_control_error_mm <= 0.05,
        "control error {}",
        s.max_control_error_mm
    );
    assert_eq!(s.icp_runs, 0);
    assert!((s.sim_time_s - 28.714).abs() < 0.01, "{}", s.sim_time_s);
}

#[test]
fn with_estimation_the_miss_shrinks_by_an_order_of_magnitude() {
    let r = run("estimation");
    let s = &r.summary;
    assert_eq!(s.icp_rejected, 0);
    assert!(s.icp_runs >= 570, "{}", s.icp_runs);
    assert!(
        r.recording.icp.iter().all(|i| i.points >= 300),
        "a profile had fewer than 300 points"
    );
    assert!(s.max_model_error_mm > 5.0);
    // The thesis's result (§5.3): 0.6 mm and 1.5 deg; ours 0.51 mm / 0.57 deg (the
    // README), held within 1.5x.
    assert!(
        s.max_total_error_mm <= 0.6,
        "total {}",
        s.max_total_error_mm
    );
    assert!(
        s.max_total_error_deg <= 0.85,
        "total {} deg",
        s.max_total_error_deg
    );
    assert!(
        s.rms_total_error_mm < 0.1 * s.rms_model_error_mm,
        "rms total {} vs model {}",
        s.rms_total_error_mm,
        s.rms_model_error_mm
    );
    assert!(
        s.max_control_error_mm <= 0.1 && s.max_control_error_deg <= 0.3,
        "control {} mm {} deg",
        s.max_control_error_mm,
        s.max_control_error_deg
    );
}

#[test]
fn ideal_run_follows_the_path_closely_and_pd_leaves_a_larger_control_error() {
    let ideal = run("ideal").summary;
    assert!(
        ideal.max_total_error_mm <= 0.1,
        "ideal total {}",
        ideal.max_total_error_mm
    );
    let pd = run("pd").summary;
    let pid = run("no-estimation").summary;
    assert!(
        pd.max_control_error_mm > 10.0 * pid.max_control_error_mm,
        "PD {} vs PID {}",
        pd.max_control_error_mm,
        pid.max_control_error_mm
    );
}

#[test]
fn same_seed_same_numbers() {
    let scenario = Scenario::preset("estimation").unwrap();
    let scene = Scene::new(&scenario).unwrap();
    // Scanner and ICP work on one mesh, not on copies.
    assert!(std::sync::Arc::ptr_eq(scene.mesh(), scene.target().mesh()));
    let a = simulate(&scene, |_| true).summary.machine_independent();
    let b = simulate(&scene, |_| true).summary.machine_independent();
    assert_eq!(a, b);
}

#[test]
fn interrupting_keeps_what_was_recorded() {
    let scene = Scene::new(&Scenario::preset("no-estimation").unwrap()).unwrap();
    let r = simulate(&scene, |f| f < 0.1);
    assert!(
        matches!(r.error, Some(SimError::Interrupted(t)) if t > 2.0),
        "{:?}",
        r.error
    );
    assert!(r.recording.time_s.len() > 100);
    assert!(r.summary.sim_time_s > 2.0 && r.summary.sim_time_s < 4.0);
}

#[test]
fn bad_configuration_names_the_key() {
    let e = Scenario::from_toml("[loop]\ncontroller_dtt = 1e-4\n", "estimation")
        .unwrap_err()
        .to_string();
    assert!(e.contains("controller_dtt"), "{e}");
    let e = Scenario::from_toml("[loop]\nscan_period = 0.0\n", "estimation")
        .unwrap_err()
        .to_string();
    assert!(e.contains("scan_period"), "{e}");
    // The compute budget and its prices.
    for (keys, culprit) in [
        ("[estimator]\nbudget_us = 0.0\n", "estimator.budget_us"),
        ("[estimator]\nbudget_us = nan\n", "estimator.budget_us"),
        (
            "[estimator.cost]\nbeam_us = -1.0\n",
            "estimator.cost.beam_us",
        ),
        (
            "[estimator.cost]\nkeyframe_us = inf\n",
            "estimator.cost.keyframe_us",
        ),
        ("[estimator.cost]\nscale = 0.0\n", "estimator.cost.scale"),
        ("[loop]\nicp_compute = \"modelled\"\n", "loop.icp_compute"),
    ] {
        let e = Scenario::from_toml(keys, "estimation")
            .unwrap_err()
            .to_string();
        assert!(e.contains(culprit), "{keys}: {e}");
    }
    let e = Scenario::from_toml("[scanner]\nbeams = 1\n", "estimation")
        .unwrap_err()
        .to_string();
    assert!(e.contains("beams"), "{e}");
    let e = Scenario::from_toml("[icp]\nvariant = \"nearest\"\n", "estimation")
        .unwrap_err()
        .to_string();
    assert!(e.contains("variant"), "{e}");
    // Correspondences along the beams: the calibrating estimator's alone.
    let along = "[icp]\nvariant = \"projective_point_to_plane\"\n";
    let e = Scenario::from_toml(along, "estimation")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("icp.variant") && e.contains("calibrating"),
        "{e}"
    );
    assert!(Scenario::from_toml(along, "precision").is_ok());
    // The calibrating estimator's acquisition settings, each by its key.
    for key in ["acquisition.damping", "acquisition.prior"] {
        let toml = format!("[estimator.calibration]\n{key} = -1.0\n");
        let e = Scenario::from_toml(&toml, "precision")
            .unwrap_err()
            .to_string();
        assert!(e.contains(&format!("estimator.calibration.{key}")), "{e}");
    }
    let e = Scenario::from_toml(
        "[poses.tool]\ntranslation = [0, 0, 1]\nrotation = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]\n",
        "estimation",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("poses.tool"), "{e}");
    assert!(Scenario::preset("fast").is_err());
    // The default TOML reads back to the same scenario.
    let s = Scenario::preset("pd").unwrap();
    assert_eq!(Scenario::from_toml(&s.to_toml(), "estimation").unwrap(), s);
}

#[test]
fn fewer_beams_give_proportionally_fewer_points_and_still_track_the_path() {
    let rows =
        scanservo::sim::beam_study(&Scenario::preset("estimation").unwrap(), &[640, 160]).unwrap();
    assert_eq!(rows[0].beams, 640);
    let ratio = rows[1].mean_points / rows[0].mean_points;
    assert!(
        (ratio - 0.25).abs() < 0.02,
        "points {} vs {}",
        rows[1].mean_points,
        rows[0].mean_points
    );
    assert_eq!(rows[0].rejections, 0);
    for r in &rows {
        assert!(r.max_pose_estimation_error_mm < 1.0, "{r:?}");
        assert!(r.runs >= 570);
    }
}

#[test]
fn icp_latency_delays_when_the_estimate_takes_effect() {
    let short = |latency: f64| {
        let mut s = Scenario::preset("estimation").unwrap();
        s.trajectory.length = 0.02;
        s.run.settle_time = 0.2;
        s.run.icp_latency = latency;
        let r = simulate(&Scene::new(&s).unwrap(), |_| true);
        assert!(r.error.is_none(), "{:?}", r.error);
        r.recording
    };
    let (now, late) = (short(0.0), short(0.04));
    // Samples every 10 ms: before 40 ms the delayed run has no estimate yet, so its
    // pose-estimation error is the whole model error; without delay it is already small.
    for k in 0..4 {
        assert!(
            (late.pose_estimation_error_mm[k] - late.model_error_mm[k]).abs() < 1e-9,
            "t {}",
            late.time_s[k]
        );
        assert!(
            now.pose_estimation_error_mm[k] < 0.1 * now.model_error_mm[k],
            "t {}",
            now.time_s[k]
        );
    }
    assert!(late.pose_estimation_error_mm[4] < 0.1 * late.model_error_mm[4]);
    // Longer than the scan period (50 ms): the first result still takes effect at 70 ms,
    // with the second in flight behind it.
    let later = short(0.07);
    for k in 0..7 {
        assert!((later.pose_estimation_error_mm[k] - later.model_error_mm[k]).abs() < 1e-9);
    }
    assert!(later.pose_estimation_error_mm[7] < 0.1 * later.model_error_mm[7]);
    let mut bad = Scenario::preset("estimation").unwrap();
    bad.run.icp_latency = 16.0 * bad.run.scan_period;
    let e = Scene::new(&bad)
        .err()
        .expect("latency of 16 scan periods is rejected")
        .to_string();
    assert!(e.contains("loop.icp_latency"), "{e}");
}

/// On the geodesic mesh the IK solution with the largest joint-limit margin at the path start
/// would run joint 7 into its limit after 19 s; the initial configuration is therefore taken
/// only from branches that can follow the whole course, and the run completes.
#[test]
fn initial_configuration_follows_the_whole_course() {
    let mut scenario = Scenario::preset("no-estimation").unwrap();
    scenario.workpiece.generator.tessellation = scanservo::scanner::Tessellation::Geodesic;
    let scene = Scene::new(&scenario).unwrap();
    let r = simulate(&scene, |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    assert!(
        (r.summary.sim_time_s - 28.714).abs() < 0.01,
        "{}",
        r.summary.sim_time_s
    );
}

/// A part of the scene that cannot be built is named, and its own error is kept as the
/// cause (not flattened to a string): a URDF that does not exist.
#[test]
fn a_setup_error_names_the_part_and_keeps_its_cause() {
    let scenario = Scenario::from_toml(
        "[robot]\nurdf = \"/nonexistent/arm.urdf\"\nbase_link = \"base\"\ntip_link = \"tool0\"\n",
        "estimation",
    )
    .unwrap();
    match Scene::new(&scenario) {
        Err(e @ SimError::Part { part, .. }) => {
            assert_eq!(part, "the URDF");
            assert!(std::error::Error::source(&e).is_some());
            let cause = e.part_cause().expect("the cause");
            assert!(
                cause
                    .downcast_ref::<scanservo::kinematics::KinematicsError>()
                    .is_some(),
                "{cause}"
            );
            assert!(e.to_string().starts_with("setup: "), "{e}");
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("a URDF that does not exist was loaded"),
    }
}
