//! The plant: the real robot (the nominal model with the kinematic error (2.25) when the
//! scenario has it; elastic joints and a process force when `[faults]` has them, see
//! [`crate::elastic`]), integrated by RK4 with the torque held over a controller period,
//! and the checks that end a run when its state leaves what a robot can do.

use nalgebra::{DVector, Isometry3, Vector3};
use scanservo_kinematics::{
    Data, FrameId, Kinematics, Model, forward_kinematics, rk4_step, to_isometry,
};

use crate::elastic::{ElasticConfig, ElasticJoints, add_force_torques};
use crate::error::fail;
use crate::error::{Result, SimError};

/// The real arm's state and the model that moves it.
pub struct Plant<'m> {
    model: &'m Model,
    data: Data,
    q: DVector<f64>,
    v: DVector<f64>,
    substeps: usize,
    elastic: Option<Elastic>,
    /// The joint torques of the forces on the arm (the process force), this period.
    external: DVector<f64>,
    /// The torques on the links: command plus external.
    tau_links: DVector<f64>,
    /// The torques commanded over the last period (a rigid arm's joint torque readings).
    tau_commanded: DVector<f64>,
}

/// Elastic joints: their motor sides, and a `Data` for their RK4 and the readings' kinematics.
struct Elastic {
    joints: ElasticJoints,
    data: Data,
}

impl<'m> Plant<'m> {
    /// At rest with the joint readings at `q0`, integrated with `substeps` RK4 steps per
    /// controller period; with `elastic` (if enabled) the links sag from there until the
    /// transmissions carry gravity.
    pub fn new(
        model: &'m Model,
        q0: &[f64],
        substeps: usize,
        elastic: &ElasticConfig,
    ) -> Result<Self> {
        let mut data = Data::new(model);
        let (elastic, q) = if elastic.enabled {
            let (joints, q) = ElasticJoints::at_rest(elastic, model, &mut data, q0)?;
            let data = Data::new(model);
            (Some(Elastic { joints, data }), q)
        } else {
            (None, q0.to_vec())
        };
        Ok(Self {
            model,
            data,
            q: DVector::from_vec(q),
            v: DVector::zeros(q0.len()),
            substeps: substeps.max(1),
            elastic,
            external: DVector::zeros(q0.len()),
            tau_links: DVector::zeros(q0.len()),
            tau_commanded: DVector::zeros(q0.len()),
        })
    }

    /// Joint positions of the links.
    pub fn q(&self) -> &[f64] {
        self.q.as_slice()
    }

    /// Joint velocities of the links.
    pub fn v(&self) -> &[f64] {
        self.v.as_slice()
    }

    /// The forward kinematics of the current state: the real poses, and the first stage of
    /// the next [`Sensed::step`].
    pub fn sense(&mut self, time: f64) -> Result<Sensed<'_>> {
        let fk = forward_kinematics(self.model, &mut self.data, self.q.as_slice())
            .map_err(|e| fail(time, e))?;
        self.external.fill(0.0);
        Ok(Sensed {
            fk,
            q: &mut self.q,
            v: &mut self.v,
            substeps: self.substeps,
            elastic: self.elastic.as_mut(),
            external: &mut self.external,
            tau_links: &mut self.tau_links,
            tau_commanded: &mut self.tau_commanded,
        })
    }
}

/// The plant at one instant: its state and the real poses of that state.
pub struct Sensed<'p> {
    fk: Kinematics<'p>,
    q: &'p mut DVector<f64>,
    v: &'p mut DVector<f64>,
    substeps: usize,
    elastic: Option<&'p mut Elastic>,
    external: &'p mut DVector<f64>,
    tau_links: &'p mut DVector<f64>,
    tau_commanded: &'p mut DVector<f64>,
}

impl Sensed<'_> {
    /// Joint positions as read: the links'; with elastic joints the motor encoders' (less
    /// the deflection the torque sensors measure, when compensating).
    pub fn q(&self) -> &[f64] {
        match &self.elastic {
            Some(e) => e.joints.q(),
            None => self.q.as_slice(),
        }
    }

    /// Joint velocities as read.
    pub fn v(&self) -> &[f64] {
        match &self.elastic {
            Some(e) => e.joints.v(),
            None => self.v.as_slice(),
        }
    }

    /// Joint torque readings: with elastic joints the torque sensors' (the transmissions'
    /// torques), with rigid ones the torques commanded over the last period (zero before
    /// the first).
    pub fn joint_torques(&self) -> &[f64] {
        match &self.elastic {
            Some(e) => e.joints.tau(),
            None => self.tau_commanded.as_slice(),
        }
    }

    /// A force `force` (N, in the base) on the point `offset` of `frame` (in its
    /// coordinates) for this period: the joints feel Jᵀ f.
    pub fn push(
        &mut self,
        frame: FrameId,
        offset: &Vector3<f64>,
        force: &Vector3<f64>,
        time: f64,
    ) -> Result<()> {
        let external = self.external.as_mut_slice();
        add_force_torques(&mut self.fk, frame, offset, force, 1.0, external)
            .map_err(|e| fail(time, e))
    }

    /// How far the elastic joints put `frame` from where the real arm's kinematics at the
    /// readings would (mm, deg); None with rigid joints.
    pub fn deflection(&mut self, frame: FrameId, time: f64) -> Result<Option<(f64, f64)>> {
        let Some(e) = self.elastic.as_deref_mut() else {
            return Ok(None);
        };
        let model = self.fk.model();
        let read = forward_kinematics(model, &mut e.data, e.joints.q())
            .and_then(|fk| fk.frame_pose(frame))
            .map_err(|e| fail(time, e))?;
        let real = self.fk.frame_pose(frame).map_err(|e| fail(time, e))?;
        let off = real.inverse() * read;
        Ok(Some((
            off.translation.vector.norm() * 1e3,
            off.rotation.angle().to_degrees(),
        )))
    }

    /// The real pose of `frame` in the base.
    pub fn frame_pose(&self, frame: FrameId, time: f64) -> Result<Isometry3<f64>> {
        self.fk.frame_pose(frame).map_err(|e| fail(time, e))
    }

    /// The real body poses in the base, into `out`.
    pub fn body_poses(&self, out: &mut Vec<Isometry3<f64>>) {
        out.clear();
        out.extend(self.fk.data().iso_base_body.iter().map(to_isometry));
    }

    /// Integrates one controller period `dt` with the torques `tau` held (and the
    /// forces [`Sensed::push`]ed); `time` is the period's start. The first RK4 stage reuses
    /// these poses. Fails with [`SimError::NonFinite`] or [`SimError::JointLimit`].
    pub fn step(self, tau: &[f64], dt: f64, time: f64) -> Result<()> {
        let model = self.fk.model();
        let h = dt / self.substeps as f64;
        self.tau_commanded.copy_from_slice(tau);
        let (q, v) = (self.q.as_mut_slice(), self.v.as_mut_slice());
        if let Some(e) = self.elastic {
            // The motors take the torques, the transmissions drive the links.
            for _ in 0..self.substeps {
                e.joints
                    .rk4_step(model, &mut e.data, q, v, tau, self.external.as_slice(), h)
                    .map_err(|e| fail(time, e))?;
            }
            e.joints.read(q, v);
        } else {
            for ((l, t), e) in self.tau_links.iter_mut().zip(tau).zip(self.external.iter()) {
                *l = t + e;
            }
            let tau_links = self.tau_links.as_slice();
            let data = self
                .fk
                .rk4_step(q, v, tau_links, h)
                .map_err(|e| fail(time, e))?;
            for _ in 1..self.substeps {
                rk4_step(model, data, q, v, tau_links, h).map_err(|e| fail(time, e))?;
            }
        }
        if !q.iter().chain(v.iter()).all(|x| x.is_finite()) {
            return Err(SimError::NonFinite {
                time,
                what: "the joint state".into(),
            });
        }
        for (i, j) in model.joints().iter().enumerate() {
            if q[i] < j.lower || q[i] > j.upper {
                return Err(SimError::JointLimit {
                    time,
                    joint: i + 1,
                    position: q[i],
                });
            }
        }
        Ok(())
    }
}
