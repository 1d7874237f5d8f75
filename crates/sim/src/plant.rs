//! The plant: the real robot (the nominal model with the kinematic error (2.25) when the
//! scenario has it), integrated by RK4 with the torque held over a controller period, and
//! the checks that end a run when its state leaves what a robot can do.

use nalgebra::{DVector, Isometry3};
use scanservo_kinematics::{
    Data, FrameId, Kinematics, Model, forward_kinematics, rk4_step, to_isometry,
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

    /// The forward kinematics of the current state: the real poses, and the first stage of
    /// the next [`Sensed::step`].
    pub fn sense(&mut self, time: f64) -> Result<Sensed<'_>> {
        let fk = forward_kinematics(self.model, &mut self.data, self.q.as_slice())
            .map_err(|e| fail(time, e))?;
        Ok(Sensed {
            fk,
            q: &mut self.q,
            v: &mut self.v,
            substeps: self.substeps,
        })
    }
}

/// The plant at one instant: its state and the real poses of that state.
pub struct Sensed<'p> {
    fk: Kinematics<'p>,
    q: &'p mut DVector<f64>,
    v: &'p mut DVector<f64>,
    substeps: usize,
}

impl Sensed<'_> {
    /// Joint positions.
    pub fn q(&self) -> &[f64] {
        self.q.as_slice()
    }

    /// Joint velocities.
    pub fn v(&self) -> &[f64] {
        self.v.as_slice()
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

    /// Integrates one controller period `dt` with the torques `tau` held; `time` is the
    /// period's start. The first RK4 stage reuses these poses. Fails with
    /// [`SimError::NonFinite`] or [`SimError::JointLimit`].
    pub fn step(self, tau: &[f64], dt: f64, time: f64) -> Result<()> {
        let model = self.fk.model();
        let h = dt / self.substeps as f64;
        let (q, v) = (self.q.as_mut_slice(), self.v.as_mut_slice());
        let data = self.fk.rk4_step(q, v, tau, h).map_err(|e| fail(time, e))?;
        for _ in 1..self.substeps {
            rk4_step(model, data, q, v, tau, h).map_err(|e| fail(time, e))?;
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
