//! The loop runs a 6-joint arm from URDF: the iiwa 14 with its joint 3 locked (a fixed
//! joint at 0), its model error on the remaining six joints. Without estimation the tool
//! misses the course by the model error; with it the error shrinks below a millimetre. The
//! recording has six columns, `/tf` the URDF's link names.

use scanservo::kinematics::IIWA14_URDF;
use scanservo::sim::{Scenario, Scene, simulate};

fn six_joint_scenario(preset: &str) -> Scenario {
    let urdf = IIWA14_URDF.replacen(
        "<joint name=\"iiwa_joint_3\" type=\"revolute\">",
        "<joint name=\"iiwa_joint_3\" type=\"fixed\">",
        1,
    );
    assert_ne!(urdf, IIWA14_URDF);
    let path = std::env::temp_dir().join(format!(
        "scanservo-six-{}-{preset}.urdf",
        std::process::id()
    ));
    std::fs::write(&path, urdf).unwrap();
    let mut s = Scenario::preset(preset).unwrap();
    s.robot.urdf = path.display().to_string();
    s.robot.model_error_d_y = vec![0.002; 6];
    s.robot.model_error_q_deg = vec![0.0, 0.0, 0.5, 1.0, 1.0, 1.0];
    s.trajectory.length = 0.06;
    s
}

#[test]
fn a_six_joint_arm_follows_the_course_with_estimation() {
    let without = Scene::new(&six_joint_scenario("no-estimation")).unwrap();
    assert_eq!(without.nominal.nq(), 6);
    let r = simulate(&without, |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    let model_error = r.summary.max_model_error_mm;
    assert!((3.0..30.0).contains(&model_error), "{model_error}");
    assert!((r.summary.max_total_error_mm - model_error).abs() < 0.2 * model_error);
    assert_eq!(r.recording.joints, 6);
    assert_eq!(r.recording.q.len(), 6 * r.recording.time_s.len());

    let with = Scene::new(&six_joint_scenario("estimation")).unwrap();
    let r = simulate(&with, |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    let s = &r.summary;
    assert!(
        s.icp_runs > 100 && s.icp_rejected == 0,
        "{} runs, {} rejected",
        s.icp_runs,
        s.icp_rejected
    );
    assert!(
        s.max_total_error_mm < 1.0,
        "total {} mm",
        s.max_total_error_mm
    );
    assert!(
        s.max_control_error_mm < 0.1,
        "control {} mm",
        s.max_control_error_mm
    );
}

#[test]
fn model_errors_of_the_wrong_length_name_the_key() {
    let mut s = six_joint_scenario("estimation");
    s.robot.model_error_d_y = vec![0.002; 7];
    let e = Scene::new(&s).err().unwrap().to_string();
    assert!(
        e.contains("model_error_d_y") && e.contains("6 joints"),
        "{e}"
    );
}
