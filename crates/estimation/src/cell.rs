//! What a cell has that an estimator needs besides its settings.

use std::sync::Arc;

use nalgebra::Isometry3;
use scanservo_icp::Target;
use scanservo_kinematics::{FrameId, Model};

/// What a cell has that an estimator needs, besides its settings: the arm's nominal model,
/// where the workpiece sits on it, and the workpiece's mesh.
#[derive(Clone)]
pub struct Cell {
    /// The arm's nominal model (with its payload), as the controller has it.
    pub nominal: Arc<Model>,
    /// The frame the workpiece is held by (the flange E).
    pub flange: FrameId,
    /// Pose of the workpiece's frame O on the flange.
    pub iso_e_o: Isometry3<f64>,
    /// The workpiece's mesh, prepared for the ICP (in O).
    pub target: Arc<Target>,
    /// The most valid points a profile has (the scanner's beams): buffers are sized once.
    pub profile_points: usize,
}
