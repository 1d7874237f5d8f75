//! The plant: the real robot (the nominal model with the kinematic error (2.25) when the
//! scenario has it), integrated by RK4 with the torque held over a controller period, and
//! the checks that end a run when its state leaves what a robot can do.

use nalgebra::{DVector, Isometry3};
use scanservo_kinematics::{
    Data, FrameId, Model, forward_kinematics, frame_pose, rk4_step, rk4_step_after_fk, to_isometry,
};

use crate::error::{Result, SimError};
use crate::sim::fail;

/// The real arm's state and the model that moves it.
pub struct Plant<'m> {
    model: &'m Model,
    data: Data,
    q: DVector<f64>,
    v: DVector<f64>,
    substeps: usize,
    /// `data` holds the forward kinematics of the current `q` (from [`Plant::sense`]): the
    /// first RK4 stage of [`Plant::step`] reuses it.
    sensed: bool,
}

impl<'m> Plant<'m> {
    /// At rest at `q0`, integrated with `substeps` RK4 steps per controller period.
    pub fn new(model: &'m Model, q0: &[f64], substeps: usize) -> Self {
        Self {
            model,
            data: Data::new(model),
            q: DVector::from_column_slice(q0),
            v: DVector::zeros(q0.len()),
            substeps: substeps.max(1),
            sensed: false,
        }
    }

    /// Joint positions (the encoders' reading).
    pub fn q(&self) -> &[f64] {
        self.q.as_slice()
    }

    /// Joint velocities.
    pub fn v(&self) -> &[f64] {
        self.v.as_slice()
    }

    /// The real pose of `frame` in the base, by forward kinematics of the current state.
    pub fn sense(&mut self, frame: FrameId, time: f64) -> Result<Isometry3<f64>> {
        forward_kinematics(self.model, &mut self.data, self.q.as_slice())
            .map_err(|e| fail(time, e))?;
        self.sensed = true;
        frame_pose(self.model, &self.data, frame).map_err(|e| fail(time, e))
    }

    /// The real body poses in the base from the last [`Plant::sense`], into `out`.
    pub fn body_poses(&self, out: &mut Vec<Isometry3<f64>>) {
        out.clear();
        out.extend(self.data.iso_base_body.iter().map(to_isometry));
    }

    /// Integrates one controller period `dt` with the torques `tau` held; `time` is the
    /// period's start. Fails with [`SimError::NonFinite`] or [`SimError::JointLimit`].
    pub fn step(&mut self, tau: &[f64], dt: f64, time: f64) -> Result<()> {
        let h = dt / self.substeps as f64;
        let (model, data) = (self.model, &mut self.data);
        let (q, v) = (self.q.as_mut_slice(), self.v.as_mut_slice());
        if self.sensed {
            rk4_step_after_fk(model, data, q, v, tau, h)
        } else {
            rk4_step(model, data, q, v, tau, h)
        }
        .map_err(|e| fail(time, e))?;
        self.sensed = false;
        for _ in 1..self.substeps {
            rk4_step(model, data, q, v, tau, h).map_err(|e| fail(time, e))?;
        }
        if !q.iter().chain(v.iter()).all(|x| x.is_finite()) {
            return Err(SimError::NonFinite {
                time,
                what: "the joint state".into(),
            });
        }
        for (i, j) in model.joints.iter().enumerate() {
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
