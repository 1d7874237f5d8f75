//! The prediction of the correction C(q, τ; θ̂) at a configuration, and its Jacobian with
//! respect to the state (a left twist of the correction in O).

use nalgebra::{Isometry3, Matrix6xX, Vector6};

use super::chain::{ObjectChain, object_pose};
use super::state::ArmState;
use super::twist::adjoint;

/// The object on the chain and the buffers of a prediction (no allocation per call):
/// `deflected` the errors of the last prediction with the joints' deflections, `frames`
/// the chain after each, `jac` its Jacobian.
pub(super) struct Predictor {
    pub(super) chain: ObjectChain,
    /// The unit twists of the joints whose compliance is identified.
    pub(super) joint_twists: Vec<Vector6<f64>>,
    pub(super) deflected: Vec<Isometry3<f64>>,
    pub(super) frames: Vec<Isometry3<f64>>,
    pub(super) jac: Matrix6xX<f64>,
}

impl Predictor {
    /// The correction C(q, τ; θ) of the state `state` from the nominal body placements
    /// `parents` (each in its parent), the torque readings `torques` and the nominal object
    /// pose, and (if `jacobian`) its derivative with respect to the state as a left twist
    /// in `self.jac`.
    pub(super) fn predict(
        &mut self,
        state: &ArmState,
        parents: &[Isometry3<f64>],
        torques: &[f64],
        nominal_object: &Isometry3<f64>,
        jacobian: bool,
    ) -> Isometry3<f64> {
        state.deflected(&self.joint_twists, torques, &mut self.deflected);
        let frames = &mut self.frames;
        let object = object_pose(
            &self.deflected,
            parents.iter().copied(),
            &self.chain.tip_placement,
            &self.chain.iso_e_o,
            |i, x| {
                frames[i] = *x;
            },
        );
        if jacobian {
            self.jac.fill(0.0);
            // E_i ← E_i exp(δ): the object moves by exp(Ad_{G⁻¹} δ) on the right, G = frame_i⁻¹
            // object; the correction C = object⁻¹ nominal by exp(-Ad_{G⁻¹} δ) on the left.
            for i in 0..=self.chain.bodies {
                let g_inv = object.inverse() * self.frames[i];
                let block = -adjoint(&g_inv);
                self.jac.fixed_view_mut::<6, 6>(0, 6 * i).copy_from(&block);
            }
            // cⱼ ← cⱼ + ε turns Eⱼ₊₁' by exp(-sⱼ ε τⱼ) on the left, which is
            // exp(-Ad_{Eⱼ₊₁'⁻¹} sⱼ ε τⱼ) on its right.
            let c0 = 6 * state.errors.len();
            for (j, (s, tau)) in self.joint_twists.iter().zip(torques).enumerate() {
                let before =
                    object.inverse() * self.frames[j + 1] * self.deflected[j + 1].inverse();
                let col = (adjoint(&before) * s) * *tau;
                self.jac.column_mut(c0 + j).copy_from(&col);
            }
        }
        object.inverse() * nominal_object
    }
}
