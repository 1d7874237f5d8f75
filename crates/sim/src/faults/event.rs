//! What happened in a run: a fault injected, or what the estimator made of the profiles.

use scanservo_estimation::EstimatorEvent;
use serde::{Deserialize, Serialize};

/// Something that happened in a run: a fault injected, or what the estimator made of the
/// profiles (`/events` in the MCAP, `faults.events` in the summary).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// When (s): the capture time for the estimator's events.
    pub time_s: f64,
    /// What.
    #[serde(flatten)]
    pub kind: EventKind,
}

/// What an [`Event`] was.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    /// Profiles stopped arriving.
    DropoutBegan,
    /// The first profile after a dropout.
    DropoutEnded {
        /// How long no profile arrived (s).
        duration_s: f64,
    },
    /// The workpiece slipped in its holder.
    Slipped {
        /// By (mm).
        translation_mm: f64,
        /// By (deg).
        rotation_deg: f64,
    },
    /// The estimator locked on (a first lock, or again after a loss).
    LockedOn,
    /// The estimator lost its lock: this many registrations in a row were not used.
    LockLost {
        /// Of them, not fitting the prediction (beyond their covariance, or their RMS).
        rejected: usize,
        /// Of them, without an estimate (too few points, gates (3.21), degenerate).
        failed: usize,
    },
    /// The estimator locked on again far from its prediction: the workpiece moved in its
    /// holder. Its mounting moves by what it measured; what it knows of the arm stays.
    SlipDetected,
    /// No registration was used for longer than `estimator.max_blind_s` after the motion
    /// began: the desired motion decelerates to rest and the run ends.
    Stopped {
        /// For how long none was used (s).
        blind_s: f64,
    },
}

impl EventKind {
    /// Its name, as serialised (`dropout_began`, `locked_on`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            Self::DropoutBegan => "dropout_began",
            Self::DropoutEnded { .. } => "dropout_ended",
            Self::Slipped { .. } => "slipped",
            Self::LockedOn => "locked_on",
            Self::LockLost { .. } => "lock_lost",
            Self::SlipDetected => "slip_detected",
            Self::Stopped { .. } => "stopped",
        }
    }
}

impl From<EstimatorEvent> for EventKind {
    fn from(event: EstimatorEvent) -> Self {
        match event {
            EstimatorEvent::LockedOn => Self::LockedOn,
            EstimatorEvent::LockLost { rejected, failed } => Self::LockLost { rejected, failed },
            EstimatorEvent::SlipDetected => Self::SlipDetected,
        }
    }
}

impl std::fmt::Display for EventKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::DropoutBegan => write!(f, "dropout: profiles stopped arriving"),
            Self::DropoutEnded { duration_s } => {
                write!(f, "dropout over: no profile for {duration_s:.3} s")
            }
            Self::Slipped {
                translation_mm,
                rotation_deg,
            } => write!(
                f,
                "the workpiece slipped in its holder by {translation_mm:.3} mm, {rotation_deg:.3} deg"
            ),
            Self::LockedOn => write!(f, "the estimator locked on"),
            Self::LockLost { rejected, failed } => write!(
                f,
                "the estimator lost its lock: {} registrations in a row unused ({rejected} did \
                 not fit the prediction, {failed} had no estimate)",
                rejected + failed
            ),
            Self::SlipDetected => write!(
                f,
                "the estimator locked on again far from its prediction: a slip of the workpiece"
            ),
            Self::Stopped { blind_s } => write!(
                f,
                "stopped: no registration used for {blind_s:.3} s (`estimator.max_blind_s`); \
                 the motion decelerates to rest"
            ),
        }
    }
}
