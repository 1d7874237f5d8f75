//! The arm: its nominal model (the controller's: URDF or the iiwa, gravity in its base, the
//! workpiece as its payload, the drives' rotor inertias where known) and the real one (the
//! plant's: the nominal with the kinematic error (2.25) when `[loop] model_error`).

use nalgebra::{Isometry3, Vector3};
use scanservo_kinematics::{Inertia, Model, STANDARD_GRAVITY};
use scanservo_scanner::Mesh;

use crate::error::{Result, SimError};
use crate::scenario::Scenario;

/// The joint counts the loop runs (the controller's matrices are sized at compile time).
pub(crate) const SUPPORTED_JOINTS: [usize; 2] = [6, 7];

/// The arm of `scenario`'s `[robot]`, checked: a joint count the loop runs.
pub(super) fn load(scenario: &Scenario) -> Result<Model> {
    let r = &scenario.robot;
    let nominal = if r.urdf.is_empty() {
        Model::iiwa14()
    } else {
        Model::from_urdf_file(&r.urdf, &r.base_link, &r.tip_link)
            .map_err(SimError::part("the URDF"))?
    };
    let nq = nominal.nq();
    if !SUPPORTED_JOINTS.contains(&nq) {
        return Err(SimError::Setup(format!(
            "the task-space controller runs arms of {SUPPORTED_JOINTS:?} joints; the chain \
             `{}` -> `{}` has {nq}",
            r.base_link, r.tip_link
        )));
    }
    Ok(nominal)
}

/// The nominal and the real model of the arm `nominal` (from [`load`]) mounted at `iso_w_b`
/// and carrying `mesh`, the model errors checked: one per joint.
pub(super) fn models(
    scenario: &Scenario,
    mut nominal: Model,
    iso_w_b: &Isometry3<f64>,
    mesh: &Mesh,
) -> Result<(Model, Model)> {
    let r = &scenario.robot;
    let nq = nominal.nq();
    // The simulation's keys, one per joint; a cell (`replay`) has no use for them.
    for (key, values) in [
        ("robot.model_error_d_y", &r.model_error_d_y),
        ("robot.model_error_q_deg", &r.model_error_q_deg),
    ] {
        if values.len() != nq {
            return Err(SimError::Config(format!(
                "`{key}` has {} values, the arm has {nq} joints",
                values.len()
            )));
        }
    }
    nominal.set_gravity(iso_w_b.rotation.inverse() * Vector3::new(0.0, 0.0, -STANDARD_GRAVITY));
    // The workpiece is the payload (O = E).
    let props = mesh
        .mass_properties(r.workpiece_mass)
        .map_err(SimError::part("the workpiece's mass properties"))?;
    let payload = Inertia::new(props.mass, props.com.coords, props.inertia_com);
    nominal = nominal
        .with_payload(payload)
        .map_err(SimError::part("the payload"))?;
    let real = if scenario.run.model_error {
        let dq: Vec<f64> = r.model_error_q_deg.iter().map(|d| d.to_radians()).collect();
        nominal
            .with_kinematic_errors(&r.model_error_d_y, &dq)
            .map_err(SimError::part("the model error"))?
    } else {
        nominal.clone()
    };
    // Elastic joints checked for this arm; the controller knows its drives' rotor
    // inertias (the real arm carries them on its motor sides, crate::elastic).
    let e = &scenario.faults.elastic;
    if e.enabled {
        let [_, _, motor_inertia] = e.per_joint(nq)?;
        if e.known_motor_inertia {
            nominal = nominal
                .with_armature(&motor_inertia)
                .map_err(SimError::part("the motor inertias"))?;
        }
    }
    Ok((nominal, real))
}
