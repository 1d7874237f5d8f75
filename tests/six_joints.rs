//! The loop runs a 6-joint arm from URDF: the bundled UR10 scenario (examples/ur10.toml).
//! Without estimation the tool misses the course by the UR10's model error; with it the
//! error falls below a millimetre. The recording has six columns.

use scanservo::sim::{Scenario, Scene, simulate};

fn ur10(preset: &str) -> Scenario {
    example("ur10.toml", preset)
}

fn example(file: &str, preset: &str) -> Scenario {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = std::fs::read_to_string(format!("{root}/examples/{file}")).unwrap();
    let mut s = Scenario::from_toml(&text, preset).unwrap();
    s.robot.urdf = format!("{root}/{}", s.robot.urdf);
    s
}

#[test]
fn the_ur10_follows_the_course_with_estimation() {
    let without = Scene::new(&ur10("no-estimation")).unwrap();
    assert_eq!(without.nominal().nq(), 6);
    let r = simulate(&without, |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    let model_error = r.summary.max_model_error_mm;
    assert!((3.0..30.0).contains(&model_error), "{model_error}");
    assert!((r.summary.max_total_error_mm - model_error).abs() < 0.1 * model_error);
    assert!(r.summary.max_control_error_mm < 0.05);
    assert_eq!(r.recording.joints, 6);
    assert_eq!(r.recording.q.len(), 6 * r.recording.time_s.len());

    let with = Scene::new(&ur10("estimation")).unwrap();
    let r = simulate(&with, |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    let s = &r.summary;
    assert!(
        s.icp_runs == 575 && s.icp_rejected == 0,
        "{} runs, {} rejected",
        s.icp_runs,
        s.icp_rejected
    );
    // The README's 0.56 mm / 0.61 deg, within 1.5x.
    assert!(
        s.max_total_error_mm < 0.84 && s.max_total_error_deg < 0.92,
        "total {} mm {} deg",
        s.max_total_error_mm,
        s.max_total_error_deg
    );
    assert!(
        s.max_control_error_mm < 0.05,
        "control {} mm",
        s.max_control_error_mm
    );
}

#[test]
fn model_errors_of_the_wrong_length_name_the_key() {
    let mut s = ur10("estimation");
    s.robot.model_error_d_y = vec![0.002; 7];
    let e = Scene::new(&s).err().unwrap().to_string();
    assert!(
        e.contains("model_error_d_y") && e.contains("6 joints"),
        "{e}"
    );
}

/// `realistic`'s elastic joints are the iiwa's seven: the UR10 needs its own, which
/// examples/ur10_realistic.toml gives; without them the scene names the key.
#[test]
fn the_ur10_in_realistic_takes_its_own_elastic_joints() {
    let e = Scene::new(&ur10("realistic")).err().unwrap().to_string();
    assert!(
        e.contains("faults.elastic.stiffness") && e.contains("6 joints"),
        "{e}"
    );
    let s = example("ur10_realistic.toml", "realistic");
    assert!(s.faults.elastic.enabled);
    assert_eq!(s.faults.elastic.per_joint(6).unwrap()[0].len(), 6);
    assert_eq!(Scene::new(&s).unwrap().nominal().nq(), 6);
}
