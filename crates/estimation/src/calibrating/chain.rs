//! Where the object sits on the chain: its pose X_θ O through the error transforms, and
//! the correction C(q; θ) = (X_θ O)⁻¹ (X_nom O) of both halves.

use nalgebra::Isometry3;
use scanservo_kinematics::{FrameId, Kinematics, Result as KinResult, to_isometry};

/// The object pose X_θ O of the error transforms `errors` (base first) along the nominal
/// body placements `parents` (each in its parent), the flange's placement on the last body
/// `tip` and the object on the flange `iso_e_o`; `each(i, frame)` sees the frame after each
/// error Eᵢ.
pub(super) fn object_pose(
    errors: &[Isometry3<f64>],
    parents: impl Iterator<Item = Isometry3<f64>>,
    tip: &Isometry3<f64>,
    iso_e_o: &Isometry3<f64>,
    mut each: impl FnMut(usize, &Isometry3<f64>),
) -> Isometry3<f64> {
    let mut x = errors[0];
    each(0, &x);
    for (body, iso_parent_body) in parents.enumerate() {
        x = x * iso_parent_body * errors[body + 1];
        each(body + 1, &x);
    }
    x * tip * iso_e_o
}

/// Where the object sits on the chain, for the predictions of both halves.
#[derive(Clone, Copy)]
pub(super) struct ObjectChain {
    pub(super) flange: FrameId,
    pub(super) iso_e_o: Isometry3<f64>,
    /// The bodies up to the one the flange frame is fixed to, and its placement there.
    pub(super) bodies: usize,
    pub(super) tip_placement: Isometry3<f64>,
}

impl ObjectChain {
    /// The nominal object pose of the nominal kinematics `nominal`.
    pub(super) fn nominal_object(&self, nominal: &Kinematics<'_>) -> KinResult<Isometry3<f64>> {
        Ok(nominal.frame_pose(self.flange)? * self.iso_e_o)
    }

    /// The nominal body placements (each in its parent) of `nominal`.
    pub(super) fn parents<'k>(
        &self,
        nominal: &'k Kinematics<'_>,
    ) -> impl Iterator<Item = Isometry3<f64>> + 'k {
        let bodies = self.bodies;
        nominal
            .data()
            .iso_parent_body
            .iter()
            .take(bodies)
            .map(to_isometry)
    }

    /// The correction C(q; θ) of the error transforms `errors` for `nominal`.
    pub(super) fn correction(
        &self,
        errors: &[Isometry3<f64>],
        nominal: &Kinematics<'_>,
    ) -> KinResult<Isometry3<f64>> {
        let nominal_object = self.nominal_object(nominal)?;
        let object = object_pose(
            errors,
            self.parents(nominal),
            &self.tip_placement,
            &self.iso_e_o,
            |_, _| {},
        );
        Ok(object.inverse() * nominal_object)
    }
}
