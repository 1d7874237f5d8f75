//! Elastic joints and the process force (`[faults.elastic]`, `[faults.process_force]`,
//! docs/faults.md): what deflects the real arm while the controller's model stays rigid.
//!
//! Each joint of the iiwa drives its link through a strain-wave gear and a torque sensor,
//! series elastic elements (Chawda & Niemeyer 2017 measure the deflection between motor and
//! joint). The real arm is the elastic-joint model of Spong (1987): the motor side (inertia
//! B, as the joint's torque loop leaves it apparent) takes the controller's torque, a spring
//! K and a damper D in parallel carry τ_J = K (θ - q) + D (θ̇ - q̇) to the link, and the
//! links move as the rigid model says under τ_J plus the process force's torques. The motor
//! encoders, which the controller reads, measure θ: the arm is where the readings say,
//! minus the deflection under gravity, payload, acceleration and the process (a cell with
//! the torque sensors' compensation subtracts what they measure through its identified
//! stiffness, and is left with that identification's error).

use nalgebra::{Isometry3, Point3, Vector3};
use scanservo_kinematics::{Data, FrameId, Kinematics, Model, Reference, forward_dynamics};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};

/// The joints' transmission stiffness and damping (`[faults.elastic]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ElasticConfig {
    /// Model the joints as elastic. Default false.
    pub enabled: bool,
    /// Stiffness per joint (Nm/rad; N/m for a prismatic joint), or one value for all.
    /// Default the iiwa's, assumed (docs/faults.md): 20000, 20000, 10000, 10000, 5000,
    /// 3000, 3000.
    #[serde(deserialize_with = "one_or_per_joint")]
    pub stiffness: Vec<f64>,
    /// Damping per joint (Nm s/rad; N s/m), or one value for all. Default assumed: 10,
    /// 10, 5, 5, 2, 1, 1 (a damping ratio of about 0.1 of each joint's own mode).
    #[serde(deserialize_with = "one_or_per_joint")]
    pub damping: Vec<f64>,
    /// The motor side's inertia as the joint torque loop leaves it (kg m²; kg), or one
    /// value for all. Default assumed: 0.1, 0.1, 0.05, 0.05, 0.02, 0.01, 0.01.
    #[serde(deserialize_with = "one_or_per_joint")]
    pub motor_inertia: Vec<f64>,
    /// The controller's model carries the motor inertias as armature (they are the drives'
    /// datasheet values; the model stays rigid). Default true.
    pub known_motor_inertia: bool,
    /// The cell compensates the deflection its joint torque sensors measure: the readings
    /// are θ - τ_J / K̂ (and θ̇ - K (θ̇ - q̇) / K̂) with K̂ the identified stiffness. Default
    /// false: the readings are the motor encoders'.
    pub compensation: bool,
    /// How far off the identified stiffness is: K̂ = K (1 + this). Default 0.1. Only K̂ above
    /// K keeps the thesis's controller stable (docs/faults.md: with K̂ <= K the readings are
    /// the links' or beyond, fed back through the springs).
    pub stiffness_error: f64,
}

/// A per-joint value as TOML (or Python) gives it: a list, one number per joint, or one
/// number for all (kept as a list of one, which [`ElasticConfig::per_joint`] expands).
fn one_or_per_joint<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> std::result::Result<Vec<f64>, D::Error> {
    struct OneOrPerJoint;
    impl<'de> serde::de::Visitor<'de> for OneOrPerJoint {
        type Value = Vec<f64>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a number, or a list of numbers (one per joint)")
        }
        fn visit_f64<E: serde::de::Error>(self, v: f64) -> std::result::Result<Self::Value, E> {
            Ok(vec![v])
        }
        fn visit_i64<E: serde::de::Error>(self, v: i64) -> std::result::Result<Self::Value, E> {
            Ok(vec![v as f64])
        }
        fn visit_u64<E: serde::de::Error>(self, v: u64) -> std::result::Result<Self::Value, E> {
            Ok(vec![v as f64])
        }
        fn visit_seq<A: serde::de::SeqAccess<'de>>(
            self,
            mut seq: A,
        ) -> std::result::Result<Self::Value, A::Error> {
            let mut values = Vec::with_capacity(seq.size_hint().unwrap_or(7));
            while let Some(v) = seq.next_element::<f64>()? {
                values.push(v);
            }
            Ok(values)
        }
    }
    deserializer.deserialize_any(OneOrPerJoint)
}

impl Default for ElasticConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            stiffness: vec![2e4, 2e4, 1e4, 1e4, 5e3, 3e3, 3e3],
            damping: vec![10.0, 10.0, 5.0, 5.0, 2.0, 1.0, 1.0],
            motor_inertia: vec![0.1, 0.1, 0.05, 0.05, 0.02, 0.01, 0.01],
            known_motor_inertia: true,
            compensation: false,
            stiffness_error: 0.1,
        }
    }
}

/// A force the process puts on the workpiece at the contact (`[faults.process_force]`):
/// a spindle pressing, a deburring head. It ramps in linearly over `ramp` from `from` and
/// out over `ramp` from `until`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProcessForceConfig {
    /// The force on the workpiece, in the tool frame T (N). T's z is the surface's outward
    /// normal at the contact, so `[0, 0, -20]` is 20 N along the tool axis into the
    /// surface. Default zero: no force.
    pub force: [f64; 3],
    /// It starts ramping in at (s). Default 0.
    pub from: f64,
    /// Ramp length (s). Default 0.5.
    pub ramp: f64,
    /// It starts ramping out at (s). Default: never.
    pub until: f64,
    /// The cell measures the force at the tool and the controller feeds it forward
    /// (-Jᵀ f on its nominal model). Default false.
    pub feedforward: bool,
    /// The measurement's relative error: it reads (1 + this) times the force. Default 0.02.
    pub measurement_error: f64,
}

impl Default for ProcessForceConfig {
    fn default() -> Self {
        Self {
            force: [0.0; 3],
            from: 0.0,
            ramp: 0.5,
            until: f64::INFINITY,
            feedforward: false,
            measurement_error: 0.02,
        }
    }
}

impl ProcessForceConfig {
    /// The force's fraction applied at `time`, in [0, 1].
    pub fn scale(&self, time: f64) -> f64 {
        let ramp = |t: f64| {
            if self.ramp > 0.0 {
                (t / self.ramp).clamp(0.0, 1.0)
            } else if t >= 0.0 {
                1.0
            } else {
                0.0
            }
        };
        ramp(time - self.from) * (1.0 - ramp(time - self.until))
    }

    /// The force on the workpiece in the base at `time` (N), given T's pose in the base.
    pub fn force_in_base(&self, iso_b_t: &Isometry3<f64>, time: f64) -> Vector3<f64> {
        iso_b_t.rotation * Vector3::from(self.force) * self.scale(time)
    }

    /// Checks every value; the error names the key.
    pub(crate) fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| {
            Err(SimError::Config(format!(
                "`faults.process_force.{key}`: {why}"
            )))
        };
        let f = Vector3::from(self.force).norm();
        if !(f.is_finite() && f <= 1e4) {
            return bad("force", "must be finite and at most 10 kN");
        }
        if !(self.ramp.is_finite() && self.ramp >= 0.0) {
            return bad("ramp", "must be finite and >= 0 s");
        }
        if !(self.from.is_finite() && self.from >= 0.0 && self.until > self.from) {
            return bad("from / until", "need 0 <= from < until");
        }
        if !(self.measurement_error.is_finite() && self.measurement_error.abs() <= 1.0) {
            return bad("measurement_error", "must lie in [-1, 1]");
        }
        Ok(())
    }
}

impl ElasticConfig {
    /// Stiffness, damping and motor inertia of an arm of `nq` joints (one value stands for
    /// all), checked; the error names the key.
    pub fn per_joint(&self, nq: usize) -> Result<[Vec<f64>; 3]> {
        let expand = |key: &str, values: &[f64], positive: bool| -> Result<Vec<f64>> {
            let bad = |why: String| SimError::Config(format!("`faults.elastic.{key}`: {why}"));
            let values = match values.len() {
                1 => vec![values[0]; nq],
                n if n == nq => values.to_vec(),
                n => {
                    return Err(bad(format!(
                        "has {n} values, the arm has {nq} joints (give {nq}, or one for all)"
                    )));
                }
            };
            if let Some((i, v)) = values
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_finite() && (**v > 0.0 || (!positive && **v == 0.0))))
            {
                let need = if positive { "> 0" } else { ">= 0" };
                return Err(bad(format!(
                    "joint {} is {v}, must be finite and {need}",
                    i + 1
                )));
            }
            Ok(values)
        };
        let e = self.stiffness_error;
        if !(e.is_finite() && e > -0.9 && e < 10.0) {
            return Err(SimError::Config(format!(
                "`faults.elastic.stiffness_error` = {e}: must lie in (-0.9, 10)"
            )));
        }
        Ok([
            expand("stiffness", &self.stiffness, true)?,
            expand("damping", &self.damping, false)?,
            expand("motor_inertia", &self.motor_inertia, true)?,
        ])
    }
}

/// The motor sides of elastic joints and the RK4 of the whole arm, links and motors.
/// Allocates nothing after `new`.
pub struct ElasticJoints {
    stiffness: Vec<f64>,
    damping: Vec<f64>,
    motor_inertia: Vec<f64>,
    /// Motor positions θ and velocities θ̇ (reduced to the joint side).
    theta: Vec<f64>,
    omega: Vec<f64>,
    /// The identified stiffness K̂ if the readings are compensated, and the readings.
    identified: Option<Vec<f64>>,
    readings_q: Vec<f64>,
    readings_v: Vec<f64>,
    /// The joint torque sensors' readings τ_J.
    readings_tau: Vec<f64>,
    /// RK4 scratch: the stage state [q, q̇, θ, θ̇], the four slopes, the link torques.
    stage: Vec<f64>,
    slopes: [Vec<f64>; 4],
    tau_links: Vec<f64>,
}

impl ElasticJoints {
    /// At rest with the readings (the motors) at `q0`, the links where the transmissions
    /// carry gravity: q = q0 - K⁻¹ g(q), by fixed-point iteration (a contraction where the
    /// joints are stiff enough to hold the arm; an error where they are not). Returns the
    /// joints and the links' `q`.
    pub fn at_rest(
        config: &ElasticConfig,
        model: &Model,
        data: &mut Data,
        q0: &[f64],
    ) -> Result<(Self, Vec<f64>)> {
        let n = q0.len();
        let [stiffness, damping, motor_inertia] = config.per_joint(n)?;
        let mut q = q0.to_vec();
        let mut change = f64::INFINITY;
        for _ in 0..100 {
            let g = scanservo_kinematics::gravity(model, data, &q)
                .map_err(SimError::part("the elastic arm's rest"))?;
            change = 0.0;
            for i in 0..n {
                let next = q0[i] - g[i] / stiffness[i];
                change = f64::max(change, (next - q[i]).abs());
                q[i] = next;
            }
            if change < 1e-12 {
                break;
            }
        }
        if change.is_nan() || change >= 1e-12 {
            return Err(SimError::Config(format!(
                "`faults.elastic.stiffness`: too low to hold the arm against gravity at its \
                 initial configuration (the sag does not settle: {change:.1e} rad still moving)"
            )));
        }
        let identified = config.compensation.then(|| {
            stiffness
                .iter()
                .map(|k| k * (1.0 + config.stiffness_error))
                .collect()
        });
        let mut joints = Self {
            stiffness,
            damping,
            motor_inertia,
            theta: q0.to_vec(),
            omega: vec![0.0; n],
            identified,
            readings_q: vec![0.0; n],
            readings_v: vec![0.0; n],
            readings_tau: vec![0.0; n],
            stage: vec![0.0; 4 * n],
            slopes: std::array::from_fn(|_| vec![0.0; 4 * n]),
            tau_links: vec![0.0; n],
        };
        joints.read(&q, &vec![0.0; n]);
        Ok((joints, q))
    }

    /// The joint position readings: the motor encoders', compensated if so configured.
    pub fn q(&self) -> &[f64] {
        &self.readings_q
    }

    /// The joint velocity readings.
    pub fn v(&self) -> &[f64] {
        &self.readings_v
    }

    /// The joint torque sensors' readings: the transmissions' torques τ_J.
    pub fn tau(&self) -> &[f64] {
        &self.readings_tau
    }

    /// The readings of the links at (q, q̇): the torque sensors', and the motor side, less
    /// the deflection the torque sensors measure through the identified stiffness when
    /// compensating.
    pub fn read(&mut self, q: &[f64], v: &[f64]) {
        for i in 0..q.len() {
            let (theta, omega) = (self.theta[i], self.omega[i]);
            let tau_j = self.joint_torque(i, q[i], v[i], theta, omega);
            self.readings_tau[i] = tau_j;
            (self.readings_q[i], self.readings_v[i]) = match &self.identified {
                Some(k_hat) => {
                    let spring_rate = self.stiffness[i] * (omega - v[i]);
                    (theta - tau_j / k_hat[i], omega - spring_rate / k_hat[i])
                }
                None => (theta, omega),
            };
        }
    }

    /// The transmissions' torque τ_J at links (q, q̇) and motors (θ, θ̇).
    fn joint_torque(&self, i: usize, q: f64, v: f64, theta: f64, omega: f64) -> f64 {
        self.stiffness[i] * (theta - q) + self.damping[i] * (omega - v)
    }

    /// One RK4 step of length `h` of links and motors, the motor torques `tau` and the
    /// link torques `external` held: links M q̈ + c + g = τ_J + τ_ext, motors
    /// B θ̈ = τ - τ_J. In place on the links' `q`, `v` and the motors.
    #[allow(clippy::too_many_arguments)]
    pub fn rk4_step(
        &mut self,
        model: &Model,
        data: &mut Data,
        q: &mut [f64],
        v: &mut [f64],
        tau: &[f64],
        external: &[f64],
        h: f64,
    ) -> scanservo_kinematics::Result<()> {
        let n = q.len();
        let weights = [0.5 * h, 0.5 * h, h];
        for s in 0..4 {
            // The stage's state: x + w k_{s-1}.
            let (w, k) = match s {
                0 => (0.0, None),
                _ => (weights[s - 1], Some(&self.slopes[s - 1])),
            };
            for i in 0..n {
                let dx = |j: usize| k.map_or(0.0, |k| w * k[j]);
                self.stage[i] = q[i] + dx(i);
                self.stage[n + i] = v[i] + dx(n + i);
                self.stage[2 * n + i] = self.theta[i] + dx(2 * n + i);
                self.stage[3 * n + i] = self.omega[i] + dx(3 * n + i);
            }
            for i in 0..n {
                let st = &self.stage;
                let tau_j = self.joint_torque(i, st[i], st[n + i], st[2 * n + i], st[3 * n + i]);
                self.tau_links[i] = tau_j + external[i];
                let k = &mut self.slopes[s];
                k[i] = st[n + i];
                k[2 * n + i] = st[3 * n + i];
                k[3 * n + i] = (tau[i] - tau_j) / self.motor_inertia[i];
            }
            let (sq, sv) = self.stage[..2 * n].split_at(n);
            let qdd = forward_dynamics(model, data, sq, sv, &self.tau_links)?;
            self.slopes[s][n..2 * n].copy_from_slice(&qdd.as_slice()[..n]);
        }
        let [k1, k2, k3, k4] = &self.slopes;
        let step = |j: usize| h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        for i in 0..n {
            q[i] += step(i);
            v[i] += step(n + i);
            self.theta[i] += step(2 * n + i);
            self.omega[i] += step(3 * n + i);
        }
        Ok(())
    }
}

/// Adds the joint torques Jᵀ f of a force `force` (in the base) on the point `offset` of
/// `frame` (in its coordinates), times `scale`, to `out`.
pub(crate) fn add_force_torques(
    fk: &mut Kinematics<'_>,
    frame: FrameId,
    offset: &Vector3<f64>,
    force: &Vector3<f64>,
    scale: f64,
    out: &mut [f64],
) -> scanservo_kinematics::Result<()> {
    fk.point_jacobian(frame, offset, Reference::BaseAligned)?;
    let j = &fk.data().jacobian;
    for (i, tau) in out.iter_mut().enumerate() {
        *tau += scale * (j[(0, i)] * force.x + j[(1, i)] * force.y + j[(2, i)] * force.z);
    }
    Ok(())
}

/// The contact point (T's origin) in flange coordinates, for the process force's lever.
pub(crate) fn contact_on_flange(
    iso_b_e: &Isometry3<f64>,
    iso_b_t: &Isometry3<f64>,
) -> Vector3<f64> {
    (iso_b_e.inverse() * Point3::from(iso_b_t.translation.vector)).coords
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_settings_name_their_key() {
        let config = ElasticConfig {
            enabled: true,
            ..ElasticConfig::default()
        };
        let err = config.per_joint(6).unwrap_err().to_string();
        assert!(
            err.contains("faults.elastic.stiffness") && err.contains("6 joints"),
            "{err}"
        );
        let zero = ElasticConfig {
            stiffness: vec![1e4, 0.0, 1e4, 1e4, 1e4, 1e4, 1e4],
            ..config.clone()
        };
        let err = zero.per_joint(7).unwrap_err().to_string();
        assert!(err.contains("joint 2"), "{err}");
        let nan = ElasticConfig {
            damping: vec![f64::NAN],
            ..config
        };
        assert!(
            nan.per_joint(7)
                .unwrap_err()
                .to_string()
                .contains("damping")
        );
        let force = ProcessForceConfig {
            force: [0.0, 0.0, f64::INFINITY],
            ..ProcessForceConfig::default()
        };
        assert!(
            force
                .validate()
                .unwrap_err()
                .to_string()
                .contains("process_force.force")
        );
    }

    /// A per-joint key takes a list or one number for all (an integer too); anything else
    /// is refused with what it takes.
    #[test]
    fn a_per_joint_key_takes_one_number_for_all() {
        let parse = |text: &str| toml::from_str::<ElasticConfig>(text);
        let one = parse("damping = 2.5\nstiffness = 20000\n").unwrap();
        assert_eq!((one.damping, one.stiffness), (vec![2.5], vec![2e4]));
        assert_eq!(one.motor_inertia, ElasticConfig::default().motor_inertia);
        let all = parse("motor_inertia = [0.1, 0.1, 0.05, 0.05, 0.02, 0.01, 1]\n").unwrap();
        assert_eq!(all.motor_inertia[6], 1.0);
        assert_eq!(all.per_joint(7).unwrap()[2], all.motor_inertia);
        let expanded = ElasticConfig {
            damping: vec![2.5],
            ..all
        }
        .per_joint(7)
        .unwrap();
        assert_eq!(expanded[1], vec![2.5; 7]);
        let err = parse("damping = \"high\"\n").unwrap_err().to_string();
        assert!(err.contains("a number, or a list of numbers"), "{err}");
    }

    #[test]
    fn the_force_ramps_in_and_out() {
        let f = ProcessForceConfig {
            force: [0.0, 0.0, -20.0],
            from: 1.0,
            ramp: 0.5,
            until: 3.0,
            ..ProcessForceConfig::default()
        };
        let scales: Vec<f64> = [0.0, 1.0, 1.25, 1.5, 2.0, 3.25, 3.5, 9.0]
            .iter()
            .map(|&t| f.scale(t))
            .collect();
        assert_eq!(scales, [0.0, 0.0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.0]);
        let step = ProcessForceConfig { ramp: 0.0, ..f };
        assert_eq!((step.scale(0.99), step.scale(1.0)), (0.0, 1.0));
        let iso = Isometry3::rotation(Vector3::x() * std::f64::consts::PI);
        let fb = f.force_in_base(&iso, 2.0);
        assert!((fb - Vector3::new(0.0, 0.0, 20.0)).norm() < 1e-12);
    }
}
