//! Keyframes: the registrations of one patch of the part merged into one measurement of
//! the correction, capped by the bias floor they share.

use nalgebra::{Isometry3, Matrix6, Point3, Vector6};
use scanservo_icp::Registration;

use super::twist::covariance_at_origin;

/// A patch of the part: the registrations of one stretch of the course shorter than the
/// correlation length, merged into one measurement of the correction at the configuration
/// of its first (their noise averages, their shared bias does not).
#[derive(Debug, Clone, Copy)]
pub(super) struct Keyframe {
    /// The nominal object pose at the first registration (the body placements are kept
    /// beside, in `CalibratingEstimator::placements`).
    pub(super) nominal_object: Isometry3<f64>,
    /// The first registration.
    pub(super) reference: Isometry3<f64>,
    /// Where on the part it was (centroid in O).
    pub(super) centroid: Point3<f64>,
    /// Σ W_j and Σ W_j d_j of the registrations j, d_j = log(H_j' H_ref⁻¹) with H_j' moved
    /// to the first configuration by the model.
    pub(super) info_sum: Matrix6<f64>,
    pub(super) weighted_sum: Vector6<f64>,
}

impl Keyframe {
    pub(super) fn new(
        reg: &Registration,
        nominal_object: Isometry3<f64>,
        info: Matrix6<f64>,
    ) -> Self {
        Self {
            nominal_object,
            reference: reg.transform,
            centroid: reg.centroid,
            info_sum: info,
            weighted_sum: Vector6::zeros(),
        }
    }

    /// The merged measurement: its cost ½ Σ |r + d_j|²_{W_j} with r = log(H_ref C⁻¹) is,
    /// up to a constant, ½ rᵀ W r + rᵀ b with W = Σ W_j, b = Σ W_j d_j. With the bias floor
    /// `bias` (a covariance about the patch's centroid, moved to the origin) W becomes
    /// (W⁻¹ + Σ_b)⁻¹ = (1 + W Σ_b)⁻¹ W and b (1 + W Σ_b)⁻¹ b
    /// (the same mean W⁻¹ b), both also for a singular W.
    pub(super) fn measurement(&self, bias: &Matrix6<f64>) -> Measurement {
        let (gain, info) = capped(&self.info_sum, &covariance_at_origin(bias, &self.centroid));
        Measurement {
            reference: self.reference,
            info,
            rhs: gain * self.weighted_sum,
        }
    }
}

/// A keyframe's merged measurement, capped by the bias floor: its cost is ½ rᵀ W r + rᵀ b,
/// r = log(H_ref C⁻¹).
#[derive(Debug, Clone, Copy)]
pub(super) struct Measurement {
    pub(super) reference: Isometry3<f64>,
    pub(super) info: Matrix6<f64>,
    pub(super) rhs: Vector6<f64>,
}

/// A closed keyframe: where it was and what it measured (fixed from its closing on).
#[derive(Debug, Clone, Copy)]
pub(super) struct ClosedKeyframe {
    pub(super) nominal_object: Isometry3<f64>,
    pub(super) measurement: Measurement,
}

/// Information `w` capped by a bias floor `bias` (a covariance): (W⁻¹ + Σ_b)⁻¹ =
/// (1 + W Σ_b)⁻¹ W, also for a singular W; returns the gain (1 + W Σ_b)⁻¹ and the capped
/// information (symmetrised), zeros if the gain does not exist.
pub(super) fn capped(w: &Matrix6<f64>, bias: &Matrix6<f64>) -> (Matrix6<f64>, Matrix6<f64>) {
    match (Matrix6::identity() + w * bias).try_inverse() {
        Some(gain) => {
            let c = gain * w;
            (gain, (c + c.transpose()) * 0.5)
        }
        None => (Matrix6::zeros(), Matrix6::zeros()),
    }
}

/// The keyframes: the window of recent closed ones with their configurations (the nominal
/// body placements and torque readings of their first registration, `bodies` and
/// `compliances` of them per keyframe, in a row), how many older ones were folded
/// ([`super::fold`]), the open one with its configuration, and where the last slip falls
/// among them. Sized once: the window never grows beyond its capacity.
pub(super) struct KeyframeStore {
    bodies: usize,
    compliances: usize,
    /// The window: closed keyframe `folded + k` is `closed[k]`.
    pub(super) closed: Vec<ClosedKeyframe>,
    /// The closed keyframes before the window, folded.
    pub(super) folded: usize,
    placements: Vec<Isometry3<f64>>,
    torques: Vec<f64>,
    /// The open keyframe, which the current registrations join.
    pub(super) open: Option<Keyframe>,
    open_placements: Vec<Isometry3<f64>>,
    open_torques: Vec<f64>,
    /// The closed keyframes before the last slip (counted from the first, folded or not):
    /// they see the correction through it.
    pub(super) slip_from: usize,
}

impl KeyframeStore {
    /// Room for `keyframes` closed keyframes of an arm with `bodies` bodies up to the
    /// workpiece and `compliances` identified compliances.
    pub(super) fn with_capacity(bodies: usize, compliances: usize, keyframes: usize) -> Self {
        Self {
            bodies,
            compliances,
            closed: Vec::with_capacity(keyframes),
            folded: 0,
            placements: Vec::with_capacity(keyframes * bodies),
            torques: Vec::with_capacity(keyframes * compliances),
            open: None,
            open_placements: Vec::with_capacity(bodies),
            open_torques: Vec::with_capacity(compliances),
            slip_from: 0,
        }
    }

    /// The closed keyframes, folded or not.
    pub(super) fn len(&self) -> usize {
        self.folded + self.closed.len()
    }

    /// Whether the window's keyframe `k` came before the last slip.
    pub(super) fn before_slip(&self, k: usize) -> bool {
        self.folded + k < self.slip_from
    }

    /// The window's first `n` keyframes leave it (folded by the caller).
    pub(super) fn drop_oldest(&mut self, n: usize) {
        self.closed.drain(..n);
        self.placements.drain(..n * self.bodies);
        self.torques.drain(..n * self.compliances);
        self.folded += n;
    }

    /// `keyframe` is the open one now, at the configuration `placements`, `torques`.
    pub(super) fn open_at(
        &mut self,
        keyframe: Keyframe,
        placements: &[Isometry3<f64>],
        torques: &[f64],
    ) {
        self.open = Some(keyframe);
        self.open_placements.clear();
        self.open_placements.extend_from_slice(placements);
        self.open_torques.clear();
        self.open_torques.extend_from_slice(torques);
    }

    /// A closed keyframe at the configuration `placements`, `torques`.
    #[cfg(test)]
    pub(super) fn push_closed(
        &mut self,
        keyframe: ClosedKeyframe,
        placements: &[Isometry3<f64>],
        torques: &[f64],
    ) {
        self.closed.push(keyframe);
        self.placements.extend_from_slice(placements);
        self.torques.extend_from_slice(torques);
    }

    /// Moves the open keyframe to the closed ones, its measurement capped by the bias floor
    /// `bias`; false if none was open.
    pub(super) fn close(&mut self, bias: &Matrix6<f64>) -> bool {
        let Some(open) = self.open.take() else {
            return false;
        };
        self.closed.push(ClosedKeyframe {
            nominal_object: open.nominal_object,
            measurement: open.measurement(bias),
        });
        self.placements.extend_from_slice(&self.open_placements);
        self.torques.extend_from_slice(&self.open_torques);
        true
    }

    /// Forgets the closed keyframes from the `n`-th on (none folded: the caller folds
    /// only those of a confirmed lock), and the open one.
    pub(super) fn truncate(&mut self, n: usize) {
        debug_assert!(n >= self.folded, "a folded keyframe cannot be forgotten");
        let n = n.saturating_sub(self.folded);
        self.open = None;
        self.closed.truncate(n);
        self.placements.truncate(n * self.bodies);
        self.torques.truncate(n * self.compliances);
    }

    /// The open keyframe's configuration: body placements, torque readings.
    pub(super) fn open_configuration(&self) -> (&[Isometry3<f64>], &[f64]) {
        (&self.open_placements, &self.open_torques)
    }

    /// The window's keyframe `k`'s configuration.
    pub(super) fn closed_configuration(&self, k: usize) -> (&[Isometry3<f64>], &[f64]) {
        (
            &self.placements[k * self.bodies..(k + 1) * self.bodies],
            &self.torques[k * self.compliances..(k + 1) * self.compliances],
        )
    }
}
