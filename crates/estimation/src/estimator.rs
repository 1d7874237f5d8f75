//! What a pose estimator is to the loop that runs it: [`Estimator`], one profile and one
//! period at a time, each result in effect from the next period on (a cell's computer,
//! `scanservo replay`, a notebook); and [`Split`], the same estimator in two halves, so a
//! caller can register the profiles on another thread or hand each result to the output
//! when a latency says it is due (the simulation's scheduler).

use scanservo_kinematics::{Kinematics, Model};

use crate::error::Result;
use crate::measurement::{Estimate, IcpRecord, JointTorques, ProfileMeasurement};

/// A pose estimator: profiles in, the correction `H̄_icp` of the nominal object pose out
/// every controller period (the controller fuses it, (4.14)-(4.17)).
pub trait Estimator {
    /// A profile was taken: register it and say how that went. Its result is in effect
    /// from the next [`Estimator::tick`] on.
    fn measure(&mut self, measurement: &ProfileMeasurement<'_>) -> Result<IcpRecord>;
    /// One controller period starting at `time` (after any `measure` of the same time), with
    /// the nominal forward kinematics of the joint readings now and the joint torques:
    /// the correction to use now.
    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>, torques: JointTorques<'_>) -> Estimate;
    /// The model the controller should use (kinematics and dynamics) with
    /// [`Estimate::residual`], once the estimator has one (a calibrating estimator's: the
    /// nominal model with the identified errors): its Jacobian and J̇ q̇ then include how
    /// the correction changes with q, which fusing a correction as an exogenous pose
    /// (4.14)-(4.17) leaves out.
    fn calibrated_model(&self) -> Option<&Model> {
        None
    }
}

/// An estimator in two halves: the [`Registrar`] takes each profile in turn and leaves what
/// the output needs in an `Update`; the caller hands each update to the [`Output`] when it
/// is due. The output sees the same updates at the same times however fast the registrar
/// runs, so a run is the same on one thread or two. The estimator's own [`Estimator`]
/// methods are these halves with every update applied at once.
pub trait Split {
    /// What one registration tells the output.
    type Update: Send;
    /// The registrar and the output, borrowed apart.
    fn halves(
        &mut self,
    ) -> (
        &mut dyn Registrar<Self::Update>,
        &mut dyn Output<Self::Update>,
    );
}

/// The half of a [`Split`] estimator that registers profiles.
pub trait Registrar<U>: Send {
    /// Registers the profile (in capture order) and writes what it changed into `update`
    /// (a buffer from [`Output::new_update`], reused).
    fn register(
        &mut self,
        measurement: &ProfileMeasurement<'_>,
        update: &mut U,
    ) -> Result<IcpRecord>;
}

/// The half of a [`Split`] estimator that gives the controller its estimate.
pub trait Output<U> {
    /// A buffer for [`Registrar::register`].
    fn new_update(&self) -> U;
    /// A registration's update is due (called in capture order).
    fn apply(&mut self, update: &U);
    /// As [`Estimator::tick`], with the updates due by `time` applied.
    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>, torques: JointTorques<'_>) -> Estimate;
    /// As [`Estimator::calibrated_model`].
    fn calibrated_model(&self) -> Option<&Model>;
}

/// [`Estimator::measure`] of a split estimator: registered, and the update applied at once
/// (`update` a buffer of the output's, kept by the estimator).
pub(crate) fn measure_at_once<U>(
    registrar: &mut dyn Registrar<U>,
    output: &mut dyn Output<U>,
    update: &mut U,
    measurement: &ProfileMeasurement<'_>,
) -> Result<IcpRecord> {
    let record = registrar.register(measurement, update)?;
    output.apply(update);
    Ok(record)
}
