//! The calibrating estimator judged against the truth of a simulated run: its report in
//! `summary.json` with the real arm's error twists and compliances, and how well its final
//! model predicts the real contact frame over the run. The only part of the simulation
//! besides the plant that reads the real model.

use nalgebra::Isometry3;
use scanservo_control::Trajectory;
use scanservo_estimation::CalibratingEstimator;
use scanservo_estimation::calibrating::twist::twist_of;
use scanservo_kinematics::{Data, Model, forward_kinematics, to_isometry};

use crate::error::{Result, SimError};
use crate::metrics::frame_error;
use crate::recorder::Recording;
use crate::scenario::Scenario;
use crate::scene::Scene;
use crate::summary::CalibrationReport;

/// The report of `summary.json` of `estimator` after the run `recording` of `scene`: what
/// it identified, their spread, the truth, and how well the final model predicts the real
/// contact frame over the run (its joint readings, the contact frames of the course
/// replayed).
pub(crate) fn report(
    estimator: &CalibratingEstimator,
    scene: &Scene,
    recording: &Recording,
) -> Result<CalibrationReport> {
    let (twists, sd) = estimator.identified();
    let (compliance, compliance_sd) = estimator.compliance();
    let (course_error_mm, course_error_deg) = course_error(estimator, scene, recording)?;
    Ok(CalibrationReport {
        locked_at_s: estimator.locked_at(),
        twists,
        sd,
        compliance_truth: true_compliance(
            scene.scenario(),
            scene.nominal().nq(),
            compliance.len(),
        )?,
        compliance,
        compliance_sd,
        truth: true_twists(scene.nominal(), scene.real(), estimator.bodies()),
        course_error_mm,
        course_error_deg,
    })
}

/// What fails in the report: the course replayed, the kinematics of a recorded reading.
const REPORT: &str = "the calibration report";

/// The largest error (mm, deg) of the real contact frame as the final model of `estimator`
/// predicts it from the recorded joint readings of the run.
fn course_error(
    estimator: &CalibratingEstimator,
    scene: &Scene,
    recording: &Recording,
) -> Result<(f64, f64)> {
    let s = &scene.scenario();
    let mut course = Trajectory::new(s.trajectory, scene.path()).map_err(SimError::part(REPORT))?;
    let mut steps = 0;
    let (mut nominal, mut real) = (Data::new(scene.nominal()), Data::new(scene.real()));
    let (mut worst_mm, mut worst_deg) = (0.0f64, 0.0f64);
    let object = |fk: &scanservo_kinematics::Kinematics<'_>| {
        Ok::<_, SimError>(
            fk.frame_pose(scene.setup().flange)
                .map_err(SimError::part(REPORT))?
                * scene.setup().iso_e_o,
        )
    };
    let samples = recording.q.chunks_exact(scene.nominal().nq());
    for (time, q) in recording.time_s.iter().zip(samples) {
        // The loop's period k has stepped the trajectory k + 1 times.
        let k = (time / s.run.controller_dt).round() as usize;
        while steps <= k {
            course.step();
            steps += 1;
        }
        let iso_o_k = course.desired(scene.path()).pose;
        let fk =
            forward_kinematics(scene.nominal(), &mut nominal, q).map_err(SimError::part(REPORT))?;
        let predicted = estimator
            .geometric_correction(&fk)
            .map_err(SimError::part(REPORT))?;
        let iso_b_o_nominal = object(&fk)?;
        let fk_real =
            forward_kinematics(scene.real(), &mut real, q).map_err(SimError::part(REPORT))?;
        let iso_b_o_real = object(&fk_real)?;
        let (mm, deg) = frame_error(
            &(iso_b_o_nominal * predicted.inverse() * iso_o_k),
            &(iso_b_o_real * iso_o_k),
        );
        worst_mm = worst_mm.max(mm);
        worst_deg = worst_deg.max(deg);
    }
    Ok((worst_mm, worst_deg))
}

/// The error twists that turn `nominal` into `real` (kinematic errors of the joints'
/// placements and offsets), for the first `bodies` joints: a placement error of joint j
/// goes to the twist before it, `P'ⱼ Pⱼ⁻¹`, an offset δⱼ to the twist after its motion,
/// `Mⱼ(δⱼ)`.
pub(crate) fn true_twists(nominal: &Model, real: &Model, bodies: usize) -> Vec<[f64; 6]> {
    let (jn, jr) = (nominal.joints(), real.joints());
    let placement_error = |j: usize| {
        if j < bodies {
            to_isometry(&jr[j].placement) * to_isometry(&jn[j].placement).inverse()
        } else {
            Isometry3::identity()
        }
    };
    let motion = |j: usize| {
        // transform(q) = placement · motion(q + offset): the motion by δ alone.
        let delta = jr[j].q_offset - jn[j].q_offset;
        to_isometry(&jn[j].placement).inverse()
            * to_isometry(&jn[j].transform(delta - jn[j].q_offset))
    };
    std::iter::once(placement_error(0))
        .chain((0..bodies).map(|j| motion(j) * placement_error(j + 1)))
        .map(|e| twist_of(&e))
        .collect()
}

/// The real arm's compliance of the first `count` joints (of `nq`) as the estimator
/// identifies it (simulation only): what the readings miss of an elastic joint's
/// deflection τ_J / K, 1/K - 1/K̂ with the torque sensors' compensation (K̂ its identified
/// stiffness), 1/K without; 0 for rigid joints.
pub(crate) fn true_compliance(s: &Scenario, nq: usize, count: usize) -> Result<Vec<f64>> {
    let e = &s.faults.elastic;
    if !e.enabled {
        return Ok(vec![0.0; count]);
    }
    let [stiffness, _, _] = e.per_joint(nq)?;
    let compensated = if e.compensation {
        1.0 / (1.0 + e.stiffness_error)
    } else {
        0.0
    };
    Ok(stiffness
        .iter()
        .take(count)
        .map(|k| (1.0 - compensated) / k)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use scanservo_control::tool_output;
    use scanservo_estimation::Calibration;
    use scanservo_estimation::calibrating::twist::transform_of;
    use scanservo_kinematics::Kinematics;

    /// How far a transform is from the identity: its translation (m) plus its angle (rad).
    fn far(t: &Isometry3<f64>) -> f64 {
        t.translation.vector.norm() + t.rotation.angle()
    }

    /// The workpiece's pose in the base of the kinematics `fk`.
    fn object(scene: &Scene, fk: &Kinematics<'_>) -> Isometry3<f64> {
        fk.frame_pose(scene.setup().flange).unwrap() * scene.setup().iso_e_o
    }

    /// The scene's calibrating estimator started from the error twists `twists` and the
    /// compliances `compliance` (tightly: the prior is the state).
    fn started_from(
        scene: &Scene,
        twists: Vec<[f64; 6]>,
        compliance: Vec<f64>,
    ) -> CalibratingEstimator {
        let dim = 6 * twists.len() + compliance.len();
        let start = Calibration {
            twists,
            compliance,
            information: (0..dim)
                .map(|i| (0..dim).map(|j| if i == j { 1e12 } else { 0.0 }).collect())
                .collect(),
        };
        let s = &scene.scenario();
        CalibratingEstimator::new(&scene.cell(), s.icp, s.estimator.calibration, Some(&start))
            .unwrap()
    }

    /// The true twists of a scene's kinematic errors predict its true correction exactly,
    /// at configurations far from the start: the model covers (2.25) and the truth in the
    /// report is right.
    #[test]
    fn true_twists_predict_the_true_correction() {
        let mut scenario = Scenario::preset("estimation").unwrap();
        // Errors at every joint, placements and offsets.
        scenario.robot.model_error_d_y = vec![1e-3, -2e-3, 1.5e-3, 2e-3, -1e-3, 0.5e-3, -1.5e-3];
        scenario.robot.model_error_q_deg = vec![0.5, -1.0, 0.8, 1.0, -0.7, 0.3, 1.0];
        let scene = Scene::new(&scenario).unwrap();
        let truth = true_twists(scene.nominal(), scene.real(), scene.nominal().nq());
        let est = started_from(&scene, truth, vec![]);
        let (mut nominal, mut real) = (Data::new(scene.nominal()), Data::new(scene.real()));
        for k in 0..5 {
            let q: Vec<f64> = scene
                .q0()
                .iter()
                .enumerate()
                .map(|(i, q)| q + 0.5 * ((3 * k + i) as f64).sin())
                .collect();
            let fk = forward_kinematics(scene.nominal(), &mut nominal, &q).unwrap();
            let predicted = est.geometric_correction(&fk).unwrap();
            let o_nominal = object(&scene, &fk);
            let fk_real = forward_kinematics(scene.real(), &mut real, &q).unwrap();
            let o_real = object(&scene, &fk_real);
            let truth = o_real.inverse() * o_nominal;
            let e = far(&(truth * predicted.inverse()));
            assert!(e < 1e-12, "q #{k}: {e}");
            // ... and the model error there is of the size the twists must explain.
            assert!(truth.translation.vector.norm() > 1e-3);
        }
    }

    /// The calibrated model with the true errors is the real arm for the controller: the
    /// same tool output, Jacobian and J̇ q̇ (4.9)-(4.10), although its body frames differ
    /// from the real model's where the errors are redundant.
    #[test]
    fn calibrated_model_with_the_true_errors_moves_as_the_real_arm() {
        let mut scenario = Scenario::preset("estimation").unwrap();
        scenario.robot.model_error_d_y = vec![1e-3, -2e-3, 1.5e-3, 2e-3, -1e-3, 0.5e-3, -1.5e-3];
        scenario.robot.model_error_q_deg = vec![0.5, -1.0, 0.8, 1.0, -0.7, 0.3, 1.0];
        let scene = Scene::new(&scenario).unwrap();
        let bodies = scene.nominal().nq();
        let errors: Vec<_> = true_twists(scene.nominal(), scene.real(), bodies)
            .iter()
            .map(transform_of)
            .collect();
        let mut calibrated = scene.nominal().clone();
        calibrated
            .set_placement_errors(scene.nominal(), &errors)
            .unwrap();
        let (mut dc, mut dr) = (Data::new(&calibrated), Data::new(scene.real()));
        for k in 0..5 {
            let q: Vec<f64> = (0..7)
                .map(|i| scene.q0()[i] + 0.5 * ((3 * k + i) as f64).sin())
                .collect();
            let qd: Vec<f64> = (0..7)
                .map(|i| 0.3 * ((5 * k + 2 * i) as f64).cos())
                .collect();
            let c = tool_output::<7>(&calibrated, &mut dc, scene.setup(), &q, &qd).unwrap();
            let r = tool_output::<7>(scene.real(), &mut dr, scene.setup(), &q, &qd).unwrap();
            let pose = far(&(c.pose * r.pose.inverse()));
            assert!(pose < 1e-12, "q #{k}: pose {pose}");
            assert!((c.jacobian - r.jacobian).amax() < 1e-12, "q #{k}: J");
            assert!((c.bias - r.bias).amax() < 1e-10, "q #{k}: J̇ q̇");
        }
        // Wrong sizes and non-finite errors are refused, naming them.
        let mut m = scene.nominal().clone();
        let e = m
            .set_placement_errors(scene.nominal(), &errors[..7])
            .unwrap_err();
        assert!(e.to_string().contains("placement errors"), "{e}");
        let mut bad = errors.clone();
        bad[3].translation.vector.x = f64::NAN;
        let e = m.set_placement_errors(scene.nominal(), &bad).unwrap_err();
        assert!(e.to_string().contains("placement error 3"), "{e}");
    }

    /// An elastic arm at rest whose readings are compensated through a stiffness 10 % high:
    /// the prediction with the true compliances (1/K - 1/K̂, [`true_compliance`]) at the
    /// readings and the torque sensors' torques is the correction of the links' real pose,
    /// to rounding; with none it is off by the deflection the compensation leaves.
    #[test]
    fn the_true_compliance_predicts_the_compensated_elastic_links() {
        let mut scenario = Scenario::from_toml(
            "[faults.elastic]\nenabled = true\ncompensation = true\n\
             [estimator.calibration]\ncompliance.prior = 1e-5\n",
            "precision",
        )
        .unwrap();
        scenario.run.model_error = false;
        let scene = Scene::new(&scenario).unwrap();
        let truth = true_compliance(&scenario, 7, 7).unwrap();
        assert!((truth[1] - (1.0 / 2e4 - 1.0 / 2.2e4)).abs() < 1e-15);
        let mut est = started_from(&scene, vec![[0.0; 6]; 8], truth);
        let mut rigid = started_from(&scene, vec![[0.0; 6]; 8], vec![0.0; 7]);
        let mut data = Data::new(scene.real());
        let (joints, q_links) = crate::elastic::ElasticJoints::at_rest(
            &scenario.faults.elastic,
            scene.real(),
            &mut data,
            scene.q0(),
        )
        .unwrap();
        let fk = forward_kinematics(scene.nominal(), &mut data, joints.q()).unwrap();
        let read_object = object(&scene, &fk);
        let predicted = est.correction_at(&fk, joints.tau()).unwrap();
        let fk_links = forward_kinematics(scene.nominal(), &mut data, &q_links).unwrap();
        let truth = object(&scene, &fk_links).inverse() * read_object;
        let off = far(&(predicted * truth.inverse()));
        assert!(off < 1e-12, "{off}");
        let fk = forward_kinematics(scene.nominal(), &mut data, joints.q()).unwrap();
        let rigid = rigid.correction_at(&fk, joints.tau()).unwrap();
        let off = far(&(rigid * truth.inverse()));
        assert!(off > 1e-5, "the deflection left is {off}");
    }
}
