//! Serial-chain robot kinematics and dynamics for scanservo.
//!
//! A [`Model`] (immutable, from URDF or [`Model::iiwa14`]) and a [`Data`] (every buffer,
//! allocated once) as in Pinocchio. The algorithms are free functions that write into
//! `data` and allocate nothing:
//!
//! - [`forward_kinematics`], [`frame_jacobian`] / [`point_jacobian`],
//!   [`point_bias_acceleration`] (`J̇ q̇`), [`point_velocity`];
//! - [`rnea`] (inverse dynamics), [`gravity`], [`nonlinear_effects`], [`crba`] (mass
//!   matrix), [`forward_dynamics`];
//! - [`inverse_kinematics`] (damped least squares, null-space pull, joint limits).
//!
//! The thesis's model error (2.25) is [`Model::with_kinematic_errors`], the carried
//! workpiece [`Model::with_payload`].
//!
//! ```
//! use scanservo_kinematics::{Data, Model, tip_pose};
//! let model = Model::iiwa14();
//! let mut data = Data::new(&model);
//! let flange = tip_pose(&model, &mut data, &[0.0; 7]).unwrap();
//! assert!((flange.translation.z - 1.332).abs() < 1e-12);
//! ```
#![warn(missing_docs)]

mod data;
mod dynamics;
mod error;
mod forward_pass;
mod ik;
mod inertia;
mod kinematics;
mod model;
mod trig;
mod urdf;

pub use data::Data;
pub use dynamics::{
    crba, forward_dynamics, gravity, kinetic_energy, nonlinear_effects, potential_energy, rk4_step,
    rnea,
};
pub use error::{KinematicsError, Result};
pub use ik::{IkParams, inverse_kinematics};
pub use inertia::Inertia;
pub use kinematics::{
    Kinematics, Reference, forward_kinematics, frame_jacobian, frame_pose, point_bias_acceleration,
    point_jacobian, point_velocity, tip_pose, to_isometry,
};
pub use model::{Frame, FrameId, Joint, JointType, Model, STANDARD_GRAVITY};
pub use urdf::IIWA14_URDF;
