//! What the folded keyframes and a relinearisation (or fold) spread over profiles keep
//! between profiles ([`super::fold`], [`super::pass`]): buffers sized once.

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
/// builds, the folded quadratic it builds if it folds, and how far it is.
pub(super) struct Pass {
    /// The window's next keyframe to linearise; None while no pass runs.
    pub(super) next: Option<usize>,
    /// The window's oldest keyframes it folds (none for a relinearisation alone).
    pub(super) fold: usize,
    /// Whether the window's equations in use are not the keyframes' until it is done (a
    /// forgotten lock's keyframes are still in them): it is then finished before a solve
    /// uses them, and a pass started in its place goes on replacing them.
    pub(super) replaces: bool,
    /// The estimate it linearises at.
    pub(super) at: ArmState,
    pub(super) matrix: DMatrix<f64>,
    pub(super) rhs: DVector<f64>,
    /// The folded quadratic with the `fold` keyframes added (if it folds).
    pub(super) folded_matrix: DMatrix<f64>,
    pub(super) folded_rhs: DVector<f64>,
}

impl Pass {
    /// No pass, for states like `state` (of dimension `dim`).
    pub(super) fn new(state: &ArmState, dim: usize) -> Self {
        Self {
            next: None,
            fold: 0,
            replaces: false,
            at: state.clone(),
            matrix: DMatrix::zeros(dim, dim),
            rhs: DVector::zeros(dim),
            folded_matrix: DMatrix::zeros(dim, dim),
            folded_rhs: DVector::zeros(dim),
        }
    }

    /// Whether a pass runs.
    pub(super) fn running(&self) -> bool {
        self.next.is_some()
    }

    /// Whether a pass runs that folds.
    pub(super) fn folding(&self) -> bool {
        self.running() && self.fold > 0
    }

    /// Abandons the pass (the window's normal equations were rebuilt at once, or the
    /// keyframes changed under it). One that `replaces` the equations in use leaves the
    /// next one to do so.
    pub(super) fn cancel(&mut self) {
        self.next = None;
    }
}
