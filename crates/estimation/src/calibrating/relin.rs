//! What the folded keyframes and a relinearisation spread over profiles keep between
//! profiles ([`super::fold`], [`super::pass`]): buffers sized once.

use nalgebra::{DMatrix, DVector};

use super::state::ArmState;

/// The folded keyframes' quadratic: at θ its right-hand side (the negative gradient) is
/// `rhs - matrix (θ ⊖ at)` and its normal matrix `matrix`.
pub(super) struct Folded {
    /// θ_f: the estimate when the first keyframe was folded (moved with the state's
    /// variables at a slip).
    pub(super) at: ArmState,
    pub(super) matrix: DMatrix<f64>,
    pub(super) rhs: DVector<f64>,
    /// Buffers of a slip's change of variables.
    pub(super) change: DMatrix<f64>,
    pub(super) product: DMatrix<f64>,
    pub(super) offset: DVector<f64>,
}

impl Folded {
    /// Nothing folded yet, for states like `state` (of dimension `dim`).
    pub(super) fn new(state: &ArmState, dim: usize) -> Self {
        Self {
            at: state.clone(),
            matrix: DMatrix::zeros(dim, dim),
            rhs: DVector::zeros(dim),
            change: DMatrix::zeros(dim, dim),
            product: DMatrix::zeros(dim, dim),
            offset: DVector::zeros(dim),
        }
    }
}

/// The pass's buffers, sized once: where it linearises, the window's normal equations it
/// builds, and how far it is.
pub(super) struct Pass {
    /// The window's next keyframe to linearise; None while no pass runs.
    pub(super) next: Option<usize>,
    /// The estimate it linearises at.
    pub(super) at: ArmState,
    pub(super) matrix: DMatrix<f64>,
    pub(super) rhs: DVector<f64>,
}

impl Pass {
    /// No pass, for states like `state` (of dimension `dim`).
    pub(super) fn new(state: &ArmState, dim: usize) -> Self {
        Self {
            next: None,
            at: state.clone(),
            matrix: DMatrix::zeros(dim, dim),
            rhs: DVector::zeros(dim),
        }
    }

    /// Whether a pass runs.
    #[cfg(test)]
    pub(super) fn running(&self) -> bool {
        self.next.is_some()
    }

    /// Abandons the pass (the window's normal equations were rebuilt at once, or the
    /// keyframes changed under it).
    pub(super) fn cancel(&mut self) {
        self.next = None;
    }
}
