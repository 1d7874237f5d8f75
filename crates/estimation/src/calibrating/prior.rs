//! The priors: of a calibration from nothing, and of a holder's plausible slip.

use nalgebra::{DMatrix, Matrix6, Vector6};
use scanservo_kinematics::{FrameId, Model};

use super::params::CalibrationParams;

/// How many joint compliances the calibrating estimator identifies for the arm `model`
/// with the object on `flange`: one per joint up to the flange if `compliance.prior` > 0.
pub fn identified_compliances(p: &CalibrationParams, model: &Model, flange: FrameId) -> usize {
    if p.compliance.prior > 0.0 {
        model.frames()[flange].body.map_or(0, |b| b + 1)
    } else {
        0
    }
}

/// The prior of a calibration from nothing: 2 mm / 1° (by default) per twist at the base
/// and the joints, wider for the last, the object's mounting, and `compliance.prior` for
/// each of the `compliances`. A rotation about a joint's axis and a translation along it
/// commute with the joint's motion: in the twist after the motion they equal the same in
/// the twist before it, so they are held at zero there (σ = 1e-6): otherwise the estimate
/// wanders along these exact redundancies, which only the prior bounds, and its
/// linearisation with it. (A compliance turns the joint too, but by an amount that changes
/// with its torque: no constant twist is the same.)
pub(super) fn default_prior(
    p: &CalibrationParams,
    model: &Model,
    bodies: usize,
    compliances: usize,
) -> DMatrix<f64> {
    let c0 = 6 * (model.nq() + 1);
    let dim = c0 + compliances;
    let mut info = DMatrix::from_fn(dim, dim, |i, j| {
        if i != j {
            return 0.0;
        }
        if i >= c0 {
            return p.compliance.prior.powi(-2);
        }
        let (rotation, translation) = if i / 6 == bodies {
            (p.prior.object_rotation, p.prior.object_translation)
        } else {
            (p.prior.rotation, p.prior.translation)
        };
        let sd = if i % 6 < 3 { rotation } else { translation };
        1.0 / (sd * sd)
    });
    let held = 1.0 / (1e-6f64 * 1e-6);
    for (j, joint) in model.joints().iter().take(bodies).enumerate() {
        let a = joint.axis();
        let block = a * a.transpose() * held;
        let o = 6 * (j + 1);
        for start in [o, o + 3] {
            let mut view = info.fixed_view_mut::<3, 3>(start, start);
            view += block;
        }
    }
    info
}

/// The information of a holder's plausible slip, about none.
pub(super) fn slip_prior_info() -> Matrix6<f64> {
    let (r, t) = (
        SLIP_PRIOR_ROTATION.powi(-2),
        SLIP_PRIOR_TRANSLATION.powi(-2),
    );
    Matrix6::from_diagonal(&Vector6::new(r, r, r, t, t, t))
}

/// The prior standard deviation of a slip's rotation (rad): half a degree.
pub(super) const SLIP_PRIOR_ROTATION: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// The prior standard deviation of a slip's translation (m).
pub(super) const SLIP_PRIOR_TRANSLATION: f64 = 1e-3;
