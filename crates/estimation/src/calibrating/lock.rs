//! What the lock keeps between profiles: the misses in a row, where the current lock
//! began, and the tracking's tuning constants.

use super::slip::SlipEstimate;

/// The tracking ICP's iterations after an update moved the prediction away from the fit.
pub(super) const RECONVERGE_ITERATIONS: usize = 10;

/// How far (m, at the profile's centroid) an update may put the prediction from the
/// registration it used before the next profile is iterated to convergence: beyond the
/// offset one iteration closes.
pub(super) const RECONVERGE_OFFSET: f64 = 1e-4;

/// The registrations the running mean of the tracked RMS residual spans.
pub(super) const RMS_MEMORY: f64 = 50.0;

/// The registrations in a row that a tracking estimator did not use.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Misses {
    /// Not fitting the prediction (the χ² gate, or their RMS).
    pub(super) rejected: usize,
    /// Without an estimate.
    pub(super) failed: usize,
    /// Their profiles registered from the prediction after a confirmed lock, as a slip's
    /// ([`Calibrator::watch_for_slip`]).
    pub(super) slip: SlipEstimate,
}

/// Where a lock-on started: its time, the closed keyframes before it, the first lock-on
/// time before it.
#[derive(Clone, Copy)]
pub(super) struct LockStart {
    pub(super) time: f64,
    pub(super) keyframes: usize,
    pub(super) locked_at: Option<f64>,
}
