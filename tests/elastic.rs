//! Elastic joints and the process force (`[faults.elastic]`, `[faults.process_force]`):
//! the coupled link and motor dynamics conserve energy, come to rest where the
//! transmissions carry gravity and the force (K (θ - q) = g(q) - Jᵀ f, computed apart), and
//! in the closed loop the deflection is an error the scanner sees and the rigid model not.

use nalgebra::Vector3;
use scanservo::kinematics::{
    Data, Model, Reference, gravity, kinetic_energy, point_jacobian, potential_energy,
};
use scanservo::sim::{ElasticConfig, Plant, Scenario, Scene, simulate};

const DT: f64 = 125e-6;

fn iiwa() -> (Model, Vec<f64>) {
    (Model::iiwa14(), vec![0.3, -0.6, 0.2, 1.4, -0.3, 0.8, 0.1])
}

fn elastic(damping: f64) -> ElasticConfig {
    ElasticConfig {
        enabled: true,
        damping: vec![damping],
        ..ElasticConfig::default()
    }
}

#[test]
fn links_motors_and_springs_conserve_energy() {
    let (model, q0) = iiwa();
    let config = elastic(0.0);
    let mut plant = Plant::new(&model, &q0, 1, &config).unwrap();
    let mut data = Data::new(&model);
    let (k, b) = (&config.stiffness, &config.motor_inertia);
    let mut energy = |plant: &mut Plant<'_>| {
        let (q, v) = (plant.q().to_vec(), plant.v().to_vec());
        let links = kinetic_energy(&model, &mut data, &q, &v).unwrap()
            + potential_energy(&model, &mut data, &q).unwrap();
        let sensed = plant.sense(0.0).unwrap();
        let (theta, omega) = (sensed.q(), sensed.v());
        let motors: f64 = (0..7)
            .map(|i| 0.5 * b[i] * omega[i] * omega[i] + 0.5 * k[i] * (theta[i] - q[i]).powi(2))
            .sum();
        (links + motors, motors)
    };
    let (e0, _) = energy(&mut plant);
    // No torque on the motors: the springs swing them and the links fall.
    let mut swing: f64 = 0.0;
    for step in 0..1600 {
        let sensed = plant.sense(step as f64 * DT).unwrap();
        sensed.step(&[0.0; 7], DT, step as f64 * DT).unwrap();
        let (e, motors) = energy(&mut plant);
        swing = swing.max(motors);
        assert!(
            (e - e0).abs() < 1e-6 * swing.max(1.0),
            "step {step}: energy {e} J, was {e0} J"
        );
    }
    assert!(swing > 0.1, "the motors must have swung ({swing} J)");
}

#[test]
fn at_rest_the_transmissions_carry_gravity_and_the_force() {
    let (model, q0) = iiwa();
    let config = elastic(5.0);
    let mut plant = Plant::new(&model, &q0, 1, &config).unwrap();
    // Links at rest from the start: K (θ - q) = g(q) with θ = q0.
    let mut data = Data::new(&model);
    let g = gravity(&model, &mut data, plant.q()).unwrap().clone();
    for i in 0..7 {
        let spring = config.stiffness[i] * (q0[i] - plant.q()[i]);
        assert!(
            (spring - g[i]).abs() < 1e-9 * g.amax().max(1.0),
            "joint {}",
            i + 1
        );
    }
    // Held by a PD on the readings with gravity compensation, pushed at the flange.
    let (flange, offset, force) = (
        model.tip(),
        Vector3::new(0.0, 0.0, 0.1),
        Vector3::new(5.0, -20.0, 8.0),
    );
    let mut data_ctrl = Data::new(&model);
    let mut tau = [0.0; 7];
    for step in 0..48_000 {
        let t = step as f64 * DT;
        let mut sensed = plant.sense(t).unwrap();
        let g = gravity(&model, &mut data_ctrl, sensed.q()).unwrap();
        for i in 0..7 {
            tau[i] = g[i] + 300.0 * (q0[i] - sensed.q()[i]) - 30.0 * sensed.v()[i];
        }
        sensed.push(flange, &offset, &force, t).unwrap();
        sensed.step(&tau, DT, t).unwrap();
    }
    assert!(
        plant.v().iter().all(|v| v.abs() < 1e-7),
        "not at rest: {:?}",
        plant.v()
    );
    let q = plant.q().to_vec();
    let theta = plant.sense(6.0).unwrap().q().to_vec();
    let g = gravity(&model, &mut data, &q).unwrap().clone();
    point_jacobian(
        &model,
        &mut data,
        &q,
        flange,
        &offset,
        Reference::BaseAligned,
    )
    .unwrap();
    let jt_f = data.jacobian.fixed_rows::<3>(0).transpose() * force;
    for i in 0..7 {
        let spring = config.stiffness[i] * (theta[i] - q[i]);
        let want = g[i] - jt_f[i];
        assert!(
            (spring - want).abs() < 1e-5 * want.abs().max(1.0),
            "joint {}: the spring carries {spring} Nm, gravity and the force {want} Nm",
            i + 1
        );
    }
}

fn run(preset: &str, toml: &str) -> scanservo::sim::RunResult {
    let scenario = Scenario::from_toml(toml, preset).unwrap();
    let run = simulate(&Scene::new(&scenario).unwrap(), |_| true);
    assert!(run.error.is_none(), "{preset}: {:?}", run.error);
    run
}

#[test]
fn the_scanner_sees_the_deflection_the_rigid_model_does_not() {
    let elastic = "[faults.elastic]\nenabled = true\n";
    // Without estimation the flange is off by the deflection under gravity and payload
    // (millimetres) on top of the model error (2.25), and the controller's error stays
    // what it was: the readings are where it wants them.
    let rigid = run("no-estimation", "").summary;
    let blind = run("no-estimation", elastic).summary;
    let f = &blind.faults;
    assert!(
        f.max_deflection_mm > 1.0 && f.max_deflection_deg > 0.1,
        "{f:?}"
    );
    assert_eq!(rigid.faults.max_deflection_mm, 0.0);
    assert!(blind.max_control_error_mm < 2.0 * rigid.max_control_error_mm + 0.01);
    assert!((blind.max_total_error_mm - rigid.max_total_error_mm).abs() > 0.1);
    // The thesis's estimator measures it away with the rest of the model error, once it
    // has locked on (the larger offset at the start delays that: docs/faults.md).
    let seen = run("estimation", elastic);
    let lock = seen.summary.lock_time_s.expect("it locks on");
    let r = &seen.recording;
    let after: f64 = (0..r.time_s.len())
        .filter(|&i| r.time_s[i] > lock + 1.0)
        .map(|i| r.total_error_mm[i])
        .fold(0.0, f64::max);
    assert!(after < 1.0, "{after} mm after {lock} s + 1 s");
}

#[test]
fn bad_elastic_settings_name_their_key() {
    for (toml, key) in [
        (
            "[faults.elastic]\nenabled = true\nstiffness = [1e4, 1e4]",
            "faults.elastic.stiffness",
        ),
        (
            "[faults.elastic]\nenabled = true\nmotor_inertia = [-1.0]",
            "faults.elastic.motor_inertia",
        ),
        (
            "[faults.process_force]\nramp = -1.0",
            "faults.process_force.ramp",
        ),
        (
            "[faults.process_force]\nforce = [0, 0, 1e9]",
            "faults.process_force.force",
        ),
    ] {
        let err = Scenario::from_toml(toml, "precision")
            .and_then(|s| Scene::new(&s).map(|_| ()))
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{toml}: {err}");
    }
}

#[test]
fn compensated_readings_with_the_exact_stiffness_are_the_links() {
    // Without damping the torque sensors measure K (θ - q): with K̂ = K the compensated
    // readings are the link positions themselves, whatever the arm does.
    let (model, q0) = iiwa();
    let config = ElasticConfig {
        compensation: true,
        stiffness_error: 0.0,
        ..elastic(0.0)
    };
    let mut plant = Plant::new(&model, &q0, 1, &config).unwrap();
    for step in 0..800 {
        let t = step as f64 * DT;
        let sensed = plant.sense(t).unwrap();
        sensed
            .step(&[3.0, -5.0, 1.0, 2.0, 0.5, -0.5, 0.2], DT, t)
            .unwrap();
        let (q, v) = (plant.q().to_vec(), plant.v().to_vec());
        let sensed = plant.sense(t + DT).unwrap();
        for i in 0..7 {
            assert!(
                (sensed.q()[i] - q[i]).abs() < 1e-12,
                "step {step} joint {}",
                i + 1
            );
            assert!(
                (sensed.v()[i] - v[i]).abs() < 1e-9,
                "step {step} joint {}",
                i + 1
            );
        }
    }
}

#[test]
fn a_compensated_elastic_arm_under_a_measured_force_stays_within_the_target() {
    // examples/elastic.toml: the torque sensors' compensation uses a stiffness 10 % off,
    // the force sensor reads 2 % high. Seed 3 was not among those measured while building
    // (1 and 7: 0.027-0.049 mm, 0.041-0.050 deg).
    let example = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/elastic.toml");
    let toml = format!("seed = 3\n{}", std::fs::read_to_string(example).unwrap());
    let s = run("precision", &toml).summary;
    assert!(s.faults.max_deflection_mm > 0.5, "{:?}", s.faults);
    assert_eq!(s.faults.max_process_force_n.round(), 20.0);
    assert!(
        s.max_total_error_mm <= 0.1 && s.max_total_error_deg <= 0.1,
        "{} mm, {} deg",
        s.max_total_error_mm,
        s.max_total_error_deg
    );
    // The same force not fed forward: the PID's null space lets it move the arm.
    let unfed = run(
        "precision",
        "seed = 3\n[faults.process_force]\nforce = [0, 0, -20]\nfrom = 0.2\n",
    );
    assert!(
        unfed.summary.max_control_error_mm > 0.15,
        "{}",
        unfed.summary.max_control_error_mm
    );
}

#[test]
fn an_uncompensated_elastic_arm_keeps_the_target_with_its_compliance_identified() {
    // examples/elastic.toml (its lock-on blended in over 0.15 s) without the torque
    // sensors' compensation: the readings miss the whole deflection (1/K up to 3.3e-4
    // rad/Nm), which the estimator identifies (docs/faults.md; seeds 1, 3 and 7 measured
    // while building: 0.053-0.056 mm, 0.023 deg; this seed 0.053 / 0.022). Without the
    // compliance this seed lost its lock 5 times and reached 0.122 mm.
    let example = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/elastic.toml");
    let toml = format!(
        "seed = 5\n{}\n[estimator.calibration]\ncompliance.prior = 5e-5\n\
         keyframes.bias_sigma_translation = 2e-5\nkeyframes.bias_sigma_rotation = 3e-4\n",
        std::fs::read_to_string(example)
            .unwrap()
            .replace("compensation = true", "compensation = false")
    );
    let s = run("precision", &toml).summary;
    assert!(s.faults.max_deflection_mm > 1.0, "{:?}", s.faults);
    assert!(s.faults.losses.is_empty(), "{:?}", s.faults.losses);
    assert!(
        s.max_total_error_mm <= 0.1 && s.max_total_error_deg <= 0.1,
        "{} mm, {} deg",
        s.max_total_error_mm,
        s.max_total_error_deg
    );
    // Joints 1-5 bear the gravity and force torques that make their compliance
    // observable: each within 5 % of 1/K (joints 6 and 7 carry little; 25 % seen).
    let c = s.calibration.expect("a calibration report");
    for j in 0..5 {
        let (got, truth) = (c.compliance[j], c.compliance_truth[j]);
        assert!(
            (got - truth).abs() <= 0.05 * truth,
            "joint {}: {got:e} against {truth:e}",
            j + 1
        );
    }
}

#[test]
fn a_process_force_is_fed_forward_through_the_calibrated_axes() {
    // A rigid arm at 30 mm/s under 20 N, read exactly: fed forward through the nominal
    // model's joint axes (off by the model error, the code before) the moment left over
    // held the orientation 0.130 deg off the path; through the calibrated model's 0.016.
    let s = run(
        "precision",
        "seed = 3\n[trajectory]\nspeed = 0.03\n[faults.process_force]\nforce = [0, 0, -20]\n\
         from = 0.2\nfeedforward = true\nmeasurement_error = 0.0\n",
    )
    .summary;
    assert_eq!(s.faults.max_process_force_n.round(), 20.0);
    assert!(
        s.max_control_error_deg <= 0.05 && s.max_control_error_mm <= 0.05,
        "{} mm, {} deg",
        s.max_control_error_mm,
        s.max_control_error_deg
    );
}

#[test]
fn joints_too_soft_to_hold_the_arm_are_refused_by_name() {
    let scenario = Scenario::from_toml(
        "[faults.elastic]\nenabled = true\nstiffness = [1.0]\n",
        "ideal",
    )
    .unwrap();
    let run = simulate(&Scene::new(&scenario).unwrap(), |_| true);
    let err = run.error.expect("refused").to_string();
    assert!(
        err.contains("faults.elastic.stiffness") && err.contains("too low"),
        "{err}"
    );
}
