//! What the lock keeps between profiles: the misses in a row, where the current lock
//! began, and the tracking's tuning constants.

use super::slip::SlipEstimate;

/// The tracking ICP's iterations after an update moved the prediction away from the fit.
pub(super) const RECONVERGE_ITERATIONS: usize = 10;

/// How far (m, at the profile's centroid) an update may put the prediction from the
/// registration it used before the next profile is iterated to convergence: beyond the
/// offset one iteration closes.
pub(super) const RECONVERGE_OFFSET: f64 = 1e-4;

/// The tracking ICP's rotation gate (rad) until a lock is confirmed, under a finite
/// budget, beyond the thesis's 0.05 (3.21): a lock-on from one profile leaves the turn
/// about its line free to degrees, and one step from there turned by 3-4° on `realistic`,
/// where the thesis's gate lost 5 of 7 first locks of a registrar taking one profile at a
/// time. The translation's gate stays: with the acquisition's (0.1 m) a registration slid
/// off the part passed the young lock's loose χ² gate and swung the arm off its course.
pub(super) const UNCONFIRMED_MAX_ROTATION: f64 = 0.2;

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
#[derive(Debug, Clone, Copy)]
pub(super) struct LockStart {
    pub(super) time: f64,
    pub(super) keyframes: usize,
    pub(super) locked_at: Option<f64>,
}

/// What the registrar does with the next profile: the lock's state, each variant owning
/// what only it needs.
// One per estimator, never in a collection: boxing the tracking's slip estimates would
// allocate at every lock-on instead.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub(super) enum Mode {
    /// No lock: registrations far from the answer, from starting hypotheses.
    Acquiring(Acquisition),
    /// Locked on again after a confirmed lock was lost: the profiles measure whether the
    /// workpiece moved in its holder before tracking resumes ([`SlipEstimate`]).
    MeasuringSlip(SlipEstimate),
    /// Locked: one registration from the prediction per profile, gated against it.
    Tracking(Tracking),
}

/// The acquisition's state: its best registration so far (RMS, transform), its attempts,
/// the one under way when a profile's budget ended it, and whether a confirmed lock was
/// lost before it (the next lock-on then measures a slip).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Acquisition {
    pub(super) best: Option<(f64, nalgebra::Isometry3<f64>)>,
    pub(super) attempts: usize,
    pub(super) under_way: Option<Attempt>,
    pub(super) relock: bool,
    /// Whether the grid's starts are in the order [`rank_grid`] gave them (under a finite
    /// budget).
    ///
    /// [`rank_grid`]: super::registrar::Calibrator::rank_grid
    pub(super) ranked: bool,
}

/// An acquisition attempt's stage: exact point-to-point first, then the scenario's variant
/// ([`super::registrar::Calibrator::acquire`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Stage {
    Coarse,
    Fine,
}

/// An acquisition attempt that goes on with the next profile: its stage, the iterations
/// done in it, and where they got to (the correction H, which changes by micrometres
/// between profiles while the arm's error is what it is), toward the stage's start.
#[derive(Debug, Clone, Copy)]
pub(super) struct Attempt {
    pub(super) stage: Stage,
    pub(super) done: usize,
    pub(super) transform: nalgebra::Isometry3<f64>,
    /// The stage's steps so far, which its prior pulls back
    /// ([`scanservo_icp::register_resumed`]).
    pub(super) prior_sum: nalgebra::Vector6<f64>,
}

/// The tracking's state: where the lock began, the misses in a row, whether the prediction
/// may be farther from the next profile than one iteration closes (the last update moved
/// it away from the registration it used, or profiles were missing: a dropout, while the
/// arm moved on the model's prediction alone; tracked profiles are then iterated to
/// convergence until one is used), and a detected slip still measured on
/// ([`super::registrar::Calibrator::refine_slip`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct Tracking {
    pub(super) lock: LockStart,
    pub(super) misses: Misses,
    pub(super) prediction_moved: bool,
    pub(super) slip_refining: Option<SlipEstimate>,
}

/// How many starts the acquisition's grid has ([`super::acquire::GRID_HYPOTHESES`]).
pub(super) const GRID_STARTS: usize = 124;

/// The acquisition grid's starts in the order tried under a finite budget, and their
/// scores ([`super::registrar::Calibrator::rank_grid`]): buffers sized once.
pub(super) struct GridRank {
    pub(super) order: Vec<usize>,
    pub(super) scores: Vec<f64>,
}

impl GridRank {
    /// The grid's own order.
    pub(super) fn new() -> Self {
        Self {
            order: (0..GRID_STARTS).collect(),
            scores: vec![0.0; GRID_STARTS],
        }
    }
}
