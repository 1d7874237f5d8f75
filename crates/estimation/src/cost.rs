//! The work of a registration and what it costs: counted as it is done ([`Work`]), priced by
//! a model of the computer ([`CostModel`]), and bounded per profile ([`Budget`]). The model
//! makes the compute time of a run a function of its work alone, so a run that takes one
//! profile at a time is the same on any machine and under any load; its prices are a
//! reference computer's (this project's 2-core test machine), calibrated against measured
//! compute times (docs/performance.md has the command).

use scanservo_icp::{IcpParams, Registration, Variant};
use serde::{Deserialize, Serialize};

use crate::error::{EstimationError, Result};

/// The work one profile's registration did, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Work {
    /// Correspondence searches by exact closest point on the mesh (a point in an iteration
    /// each: ExPzP, ExPzE).
    pub exact: u64,
    /// Searches by nearest centroid, refined or not (ApPzE, RePzE).
    pub centroid: u64,
    /// Beams cast at the whole mesh (PrPzE).
    pub beams: u64,
    /// Beams that met the mesh near where they met it at the last search, found by a walk
    /// across it (PrPzE).
    pub walked_beams: u64,
    /// Keyframes linearised at the estimate (relinearisation, folds).
    pub keyframes: u64,
    /// Gauss-Newton iterations over the state.
    pub solves: u64,
}

impl Work {
    /// Counts the correspondence searches of `reg`, a registration of `points` points with
    /// `params`: every point in every iteration.
    pub fn add_registration(&mut self, reg: &Registration, points: usize, params: &IcpParams) {
        let searches = (reg.iterations * points) as u64;
        match params.variant {
            Variant::ExactPointToPoint | Variant::ExactPointToPlane => self.exact += searches,
            Variant::ApproxPointToPlane | Variant::RefinedPointToPlane => self.centroid += searches,
            Variant::ProjectivePointToPlane => {
                let cast = reg.cast_beams as u64;
                self.beams += cast;
                self.walked_beams += searches.saturating_sub(cast);
            }
        }
    }
}

/// Prices of work on the reference computer (µs per unit;
/// `[estimator.cost]`). The defaults are calibrated on this project's test machine for the
/// KUKA iiwa's 50-parameter state and meshes of 10k-60k triangles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostModel {
    /// Every registered profile: its points moved into O, the prediction and its Jacobian,
    /// the keyframe's bookkeeping.
    pub profile_us: f64,
    /// An exact closest-point search.
    pub exact_us: f64,
    /// A nearest-centroid search.
    pub centroid_us: f64,
    /// A beam cast at the whole mesh.
    pub beam_us: f64,
    /// A beam walked from its last triangle.
    pub walked_beam_us: f64,
    /// A keyframe linearised.
    pub keyframe_us: f64,
    /// A Gauss-Newton iteration of the state.
    pub solve_us: f64,
    /// The computer the estimator runs on is this many times slower than the reference
    /// one (> 1) or faster (< 1).
    pub scale: f64,
}

impl Default for CostModel {
    fn default() -> Self {
        Self {
            profile_us: 15.0,
            exact_us: 0.47,
            centroid_us: 0.15,
            beam_us: 0.8,
            walked_beam_us: 0.1,
            keyframe_us: 5.3,
            solve_us: 10.0,
            scale: 1.0,
        }
    }
}

impl CostModel {
    /// The compute time of `work` on the computer modelled (µs).
    pub fn cost_us(&self, work: &Work) -> f64 {
        let w = work;
        self.scale
            * (self.profile_us
                + self.exact_us * w.exact as f64
                + self.centroid_us * w.centroid as f64
                + self.beam_us * w.beams as f64
                + self.walked_beam_us * w.walked_beams as f64
                + self.keyframe_us * w.keyframes as f64
                + self.solve_us * w.solves as f64)
    }

    /// The price of one iteration of a registration of `points` points with `params` (µs),
    /// its beams walked (as nearly all are from a prediction micrometres off).
    pub fn iteration_us(&self, points: usize, params: &IcpParams) -> f64 {
        let per_point = match params.variant {
            Variant::ExactPointToPoint | Variant::ExactPointToPlane => self.exact_us,
            Variant::ApproxPointToPlane | Variant::RefinedPointToPlane => self.centroid_us,
            Variant::ProjectivePointToPlane => self.walked_beam_us,
        };
        self.scale * per_point * points as f64
    }

    /// Checks the prices; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let prices = [
            ("profile_us", self.profile_us),
            ("exact_us", self.exact_us),
            ("centroid_us", self.centroid_us),
            ("beam_us", self.beam_us),
            ("walked_beam_us", self.walked_beam_us),
            ("keyframe_us", self.keyframe_us),
            ("solve_us", self.solve_us),
        ];
        if let Some((key, _)) = prices.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(EstimationError::Config(format!(
                "`estimator.cost.{key}` must be finite and non-negative"
            )));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(EstimationError::Config(
                "`estimator.cost.scale` must be positive and finite".into(),
            ));
        }
        Ok(())
    }
}

/// How much work a profile's registration may do: `us` of the computer `cost` models.
/// Work that does not fit (an acquisition attempt's iterations, a slip's) goes on with
/// the next profile; a profile always gets one iteration, however small the budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    /// µs per profile; infinite: no bound (every registration runs to its end).
    pub us: f64,
    /// The prices.
    pub cost: CostModel,
}

impl Default for Budget {
    fn default() -> Self {
        Self {
            us: f64::INFINITY,
            cost: CostModel::default(),
        }
    }
}

impl Budget {
    /// Checks the budget and its prices; the error names the key.
    pub fn validate(&self) -> Result<()> {
        if self.us.is_nan() || self.us <= 0.0 {
            return Err(EstimationError::Config(format!(
                "`estimator.budget_us` must be positive (got {})",
                self.us
            )));
        }
        self.cost.validate()
    }

    /// Whether the budget bounds a profile's work: a registrar that takes one profile at a
    /// time, whose unfinished work waits for the next profiles.
    pub fn bounded(&self) -> bool {
        self.us.is_finite()
    }

    /// How many iterations of a registration of `points` points with `params` fit in what
    /// is left of the budget after `spent` (none if it is spent), at most `max`.
    pub fn iterations(&self, spent: &Work, points: usize, params: &IcpParams, max: usize) -> usize {
        self.units(spent, self.cost.iteration_us(points, params), max)
    }

    /// How many keyframes can be linearised in what is left of the budget after `spent`
    /// (none if it is spent), at most `max`.
    pub fn keyframes(&self, spent: &Work, max: usize) -> usize {
        self.units(spent, self.cost.scale * self.cost.keyframe_us, max)
    }

    /// How many units of `each` µs fit in what is left after `spent` (none if it is
    /// spent), at most `max`.
    pub fn units(&self, spent: &Work, each: f64, max: usize) -> usize {
        let left = self.us - self.cost.cost_us(spent);
        if left.is_infinite() || each <= 0.0 {
            return max;
        }
        ((left / each).floor().max(0.0) as usize).min(max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The price of some work is the sum of its units' prices, times the computer's scale;
    /// a budget's iterations are what is left over one iteration's price, rounded down, at
    /// most the cap, none once it is spent; an infinite budget gives the cap.
    #[test]
    fn work_is_priced_unit_by_unit_and_the_budget_rounds_down() {
        let cost = CostModel {
            scale: 2.0,
            ..CostModel::default()
        };
        let work = Work {
            exact: 100,
            centroid: 200,
            beams: 10,
            walked_beams: 300,
            keyframes: 4,
            solves: 3,
        };
        let want = 2.0
            * (cost.profile_us
                + 100.0 * cost.exact_us
                + 200.0 * cost.centroid_us
                + 10.0 * cost.beam_us
                + 300.0 * cost.walked_beam_us
                + 4.0 * cost.keyframe_us
                + 3.0 * cost.solve_us);
        assert!((cost.cost_us(&work) - want).abs() < 1e-9 * want);
        let params = IcpParams::with_variant(Variant::ExactPointToPoint);
        let budget = Budget { us: 1000.0, cost };
        // 1000 - 2 x 15 left, 2 x 0.47 x 100 = 94 an iteration: 10.3.
        let none = Work::default();
        assert_eq!(budget.iterations(&none, 100, &params, 50), 10);
        assert_eq!(budget.iterations(&none, 100, &params, 4), 4);
        let spent = Work {
            keyframes: 1000,
            ..Work::default()
        };
        assert_eq!(budget.iterations(&spent, 100, &params, 50), 0);
        assert_eq!(budget.keyframes(&spent, 64), 0);
        // (1000 - 30) / (2 x 5.3) = 91.5: the cap of 64.
        assert_eq!(budget.keyframes(&none, 64), 64);
        assert_eq!(budget.keyframes(&none, 100), 91);
        let unbounded = Budget::default();
        assert_eq!(unbounded.iterations(&spent, 100, &params, 50), 50);
    }

    /// A budget or a price out of range is refused, naming its key.
    #[test]
    fn bad_budgets_and_prices_name_the_key() {
        let bad_budget = |us: f64| Budget {
            us,
            cost: CostModel::default(),
        };
        for us in [0.0, -1.0, f64::NAN] {
            let e = bad_budget(us).validate().unwrap_err().to_string();
            assert!(e.contains("estimator.budget_us"), "{e}");
        }
        assert!(bad_budget(f64::INFINITY).validate().is_ok());
        let e = CostModel {
            walked_beam_us: -0.1,
            ..CostModel::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("estimator.cost.walked_beam_us"), "{e}");
        let e = CostModel {
            scale: f64::INFINITY,
            ..CostModel::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("estimator.cost.scale"), "{e}");
    }
}
