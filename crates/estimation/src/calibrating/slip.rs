//! A slip being measured: the mean of its registrations' innovations and its information.

use nalgebra::{Isometry3, Matrix6, Vector6};

use super::keyframe::capped;
use super::prior::slip_prior_info;

/// The profiles a slip is measured over (at 1 kHz, 30 ms).
pub(super) const SLIP_PROFILES: usize = 30;

/// The profiles a detected slip's mean spans in all ([`Calibrator::refine_slip`]).
pub(super) const SLIP_REFINE_PROFILES: usize = 300;

/// The most iterations of a slip's registration from the prediction ([`Calibrator::refine`]).
/// Most converge in 5-9; a third creep on along the weak turn by microradians a step to
/// the acquisition's 100 (`realistic` seed 1), which moved a slip's errors by at most
/// 0.0006 deg (seeds 1-7) at 0.3 ms an iteration: a registrar that takes one profile at a
/// time cannot afford them (docs/faults.md).
pub(super) const SLIP_ITERATIONS: usize = 20;

/// A slip being measured: Σ W_j of its registrations' information, Σ d_j and Σ d_j d_jᵀ of
/// their innovations d_j = log(H_j C_j⁻¹) (about the origin), the profiles that did not
/// fit, and a registration the budget cut short, which goes on with the next profile
/// (where it got to, the iterations it did).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SlipEstimate {
    pub(super) info: Matrix6<f64>,
    pub(super) sum: Vector6<f64>,
    pub(super) squares: Matrix6<f64>,
    pub(super) count: usize,
    pub(super) failures: usize,
    pub(super) under_way: Option<(Isometry3<f64>, usize)>,
}

impl SlipEstimate {
    /// A registration's innovation `d` with its information `info`.
    pub(super) fn add(&mut self, info: &Matrix6<f64>, d: &Vector6<f64>) {
        self.info += info;
        self.sum += d;
        self.squares += d * d.transpose();
        self.count += 1;
    }

    /// The slip measured (a left twist [ω; v] of the correction in O): the registrations'
    /// mean, with their summed information under a prior of a holder's plausible slip
    /// ([`SLIP_PRIOR_ROTATION`], [`SLIP_PRIOR_TRANSLATION`]), which keeps the directions
    /// the profiles barely constrain (the turn about a short line) near the prediction.
    /// Not weighted by each registration's own information: that is taken where the
    /// registration ended, and one that ended far along its profile's valley has more of
    /// it there, so the weights follow the errors (on random scenarios the weighted mean
    /// was 0.4-0.6 deg off where the plain one was 0.03; docs/faults.md).
    pub(super) fn mean(&self) -> Vector6<f64> {
        if self.count == 0 {
            return Vector6::zeros();
        }
        let mean = self.sum / self.count as f64;
        (self.info + slip_prior_info())
            .cholesky()
            .map_or(Vector6::zeros(), |c| c.solve(&(self.info * mean)))
    }

    /// The information of [`Self::mean`]: the registrations', capped by the bias floor
    /// `bias` (their patch's, about the origin: profiles of one patch share its bias), and
    /// the prior's; widened by the innovations' own scatter (the covariance of their mean),
    /// which a registration's information misses where its iteration stopped along a
    /// valley of the cost (on one random scenario the turns' variance was four times what
    /// their information gave).
    pub(super) fn information(&self, bias: &Matrix6<f64>) -> Matrix6<f64> {
        let model = capped(&self.info, bias).1 + slip_prior_info();
        let n = self.count as f64;
        if n < 2.0 {
            return model;
        }
        let mean = self.sum / n;
        let scatter = (self.squares / n - mean * mean.transpose()) / (n - 1.0);
        model
            .try_inverse()
            .and_then(|covariance| (covariance + scatter).try_inverse())
            .unwrap_or(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A slip's mean is the registrations' own, not weighted by their information: two
    /// innovations ±a whose information differs tenfold average to none, where the weighted
    /// mean would be 0.82 a; equal innovations give themselves back where the summed
    /// information dwarfs the prior, and the prediction (none) where there is none.
    #[test]
    fn a_slip_is_the_registrations_mean_not_weighted_by_their_information() {
        let a = Vector6::new(2e-3, -1e-3, 5e-4, 3e-4, -2e-4, 1e-4);
        let strong = Matrix6::identity() * 1e12;
        let mut slip = SlipEstimate::default();
        assert_eq!(slip.mean(), Vector6::zeros());
        slip.add(&(strong * 10.0), &a);
        slip.add(&strong, &(-a));
        assert!(slip.mean().norm() < 1e-12 * a.norm(), "{}", slip.mean());
        let mut same = SlipEstimate::default();
        same.add(&(strong * 10.0), &a);
        same.add(&strong, &a);
        assert!(
            (same.mean() - a).norm() < 1e-6 * a.norm(),
            "{}",
            same.mean()
        );
        let mut blind = SlipEstimate::default();
        blind.add(&Matrix6::zeros(), &a);
        assert!(blind.mean().norm() < 1e-12, "{}", blind.mean());
    }
}
