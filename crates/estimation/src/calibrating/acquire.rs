//! Acquisition: registrations far from the answer, from starting hypotheses around the
//! best attempt so far and on a grid around the prediction.

use nalgebra::{Isometry3, Point3, Vector3, Vector6};
use scanservo_icp::{IcpParams, Registration, Status, Variant, register_resumed};

use super::lock::{Acquisition, Attempt, GRID_STARTS, Mode, Stage};
use super::registrar::{Calibrator, registration};
use crate::error::Result;

impl Calibrator {
    /// As much of the acquisition attempt `attempt` as the profile's budget allows (one
    /// iteration at least): exact point-to-point ICP first (closest points and Kabsch,
    /// which cannot slide off along a weakly constrained direction the way a
    /// point-to-plane step from wrong correspondences can), then the scenario's variant
    /// (closest points for one along the beams) from its result; both with the
    /// acquisition's wide gates. The registration of this profile's iterations, and the
    /// attempt if it goes on with the next profile.
    pub(super) fn acquire(
        &mut self,
        mut attempt: Attempt,
    ) -> scanservo_icp::Result<(Registration, Option<Attempt>)> {
        let mut iterations = 0;
        let mut last = None;
        loop {
            let params = match attempt.stage {
                Stage::Coarse => IcpParams {
                    variant: Variant::ExactPointToPoint,
                    ..self.acquire
                },
                Stage::Fine => self.acquire,
            };
            let coarse = attempt.stage == Stage::Coarse && self.budget.bounded();
            if coarse {
                let stride = self.points.len().div_ceil(COARSE_POINTS).max(1);
                self.coarse_points.clear();
                self.coarse_points
                    .extend(self.points.iter().step_by(stride).copied());
            }
            let points = if coarse {
                &self.coarse_points
            } else {
                &self.points
            };
            let left = params.max_iterations - attempt.done;
            let fits = self
                .budget
                .iterations(&self.spent, points.len(), &params, left);
            let n = if iterations == 0 { fits.max(1) } else { fits };
            if let (0, Some(reg)) = (n, last) {
                return Ok((reg, Some(attempt)));
            }
            let chunk = IcpParams {
                max_iterations: n,
                ..params
            };
            let reg = register_resumed(
                &self.target,
                points,
                &attempt.transform,
                &chunk,
                &mut self.ws,
                &mut attempt.prior_sum,
            )?;
            self.spent.add_registration(&reg, points.len(), &chunk);
            attempt.done += reg.iterations;
            iterations += reg.iterations;
            if reg.status.has_estimate() {
                attempt.transform = reg.transform;
            }
            let reg = Registration { iterations, ..reg };
            // Cut short by the budget, not by its own iterations (3.20).
            if reg.status == Status::MaxIterations && attempt.done < params.max_iterations {
                return Ok((reg, Some(attempt)));
            }
            match attempt.stage {
                Stage::Coarse => {
                    (attempt.stage, attempt.done) = (Stage::Fine, 0);
                    attempt.prior_sum = Vector6::zeros();
                    last = Some(reg);
                }
                Stage::Fine => return Ok((reg, None)),
            }
        }
    }
}

/// The points of an acquisition's coarse stage under a finite budget (every few of the
/// profile's): its exact closest points are most of an attempt's price, and the stage only
/// has to bring the pose within the fine stage's reach.
const COARSE_POINTS: usize = 96;

/// The most points of a profile [`Calibrator::rank_grid`] scores the grid's starts with.
const RANK_POINTS: usize = 12;

/// The largest distance of one point [`Calibrator::rank_grid`] counts (m): a spurious
/// point or one beyond the part's edge counts no more than one off by this.
const RANK_CAP: f64 = 0.01;

/// Translations (m, in O) tried around the acquisition's best guess in turn, one per
/// profile: a cold start 15-25 mm off may converge to a wrong minimum (the profile slid
/// along the surface, RMS far above the noise), from which warm starts never leave.
pub(super) const HYPOTHESES: [[f64; 3]; 13] = [
    [0.0, 0.0, 0.0],
    [0.01, 0.0, 0.0],
    [-0.01, 0.0, 0.0],
    [0.0, 0.01, 0.0],
    [0.0, -0.01, 0.0],
    [0.0, 0.0, 0.01],
    [0.0, 0.0, -0.01],
    [0.02, 0.0, 0.0],
    [-0.02, 0.0, 0.0],
    [0.0, 0.02, 0.0],
    [0.0, -0.02, 0.0],
    [0.0, 0.0, 0.02],
    [0.0, 0.0, -0.02],
];

/// Rotations (deg, about x, y, z of the mesh frame) tried with the translations, one per
/// cycle of [`HYPOTHESES`] after a cycle without any: a real arm's error is up to 3° at
/// the flange.
pub(super) const ROTATIONS: [[f64; 3]; 12] = [
    [2.0, 0.0, 0.0],
    [-2.0, 0.0, 0.0],
    [0.0, 2.0, 0.0],
    [0.0, -2.0, 0.0],
    [0.0, 0.0, 2.0],
    [0.0, 0.0, -2.0],
    [4.0, 0.0, 0.0],
    [-4.0, 0.0, 0.0],
    [0.0, 4.0, 0.0],
    [0.0, -4.0, 0.0],
    [0.0, 0.0, 4.0],
    [0.0, 0.0, -4.0],
];

/// Translations (m, in O) of the model's prediction tried in turn on every other attempt:
/// the 5 x 5 x 5 grid at 8 mm spacing without its centre, nearest first (a start within
/// 7 mm of any offset up to 20 mm along each axis).
pub(super) const GRID_HYPOTHESES: [[f64; 3]; GRID_STARTS] = grid_hypotheses();

pub(super) const fn grid_hypotheses() -> [[f64; 3]; GRID_STARTS] {
    let mut out = [[0.0; 3]; GRID_STARTS];
    let mut n = 0;
    // By squared length in grid units (1 to 12), then in index order.
    let mut shell = 1;
    while shell <= 12 {
        let mut i = 0;
        while i < 125 {
            let (a, b, c) = (i / 25 - 2, (i / 5) % 5 - 2, i % 5 - 2);
            if (a * a + b * b + c * c) as usize == shell {
                out[n] = [0.008 * a as f64, 0.008 * b as f64, 0.008 * c as f64];
                n += 1;
            }
            i += 1;
        }
        shell += 1;
    }
    out
}

impl Calibrator {
    /// A profile while acquiring (its state `acquisition`), predicted as `predicted`: the
    /// attempt under way goes on, or the next starting hypothesis is registered; an attempt
    /// that converged with an RMS below `acquisition.lock_rms` locks on.
    pub(super) fn acquire_profile(
        &mut self,
        mut acquisition: Acquisition,
        predicted: &Isometry3<f64>,
        sensor_origin: &Point3<f64>,
        time: f64,
    ) -> Result<(Registration, bool)> {
        if self.budget.bounded() && !acquisition.ranked && !self.points.is_empty() {
            self.rank_grid(predicted);
            acquisition.ranked = true;
        }
        let attempt = match acquisition.under_way.take() {
            Some(attempt) => attempt,
            None => Attempt {
                stage: Stage::Coarse,
                done: 0,
                transform: self.hypothesis(&mut acquisition, *predicted),
                prior_sum: Vector6::zeros(),
            },
        };
        let (reg, under_way) = self
            .acquire(attempt)
            .map_err(|source| registration(time, source))?;
        if under_way.is_some() {
            acquisition.under_way = under_way;
            self.mode = Mode::Acquiring(acquisition);
            return Ok((reg, false));
        }
        let good = reg.status.has_estimate();
        if good && acquisition.best.is_none_or(|(rms, _)| reg.rms < rms) {
            acquisition.best = Some((reg.rms, reg.transform));
        }
        self.mode = Mode::Acquiring(acquisition);
        let locks = self.passes_lock_on(&reg);
        if locks {
            self.lock_on(acquisition.relock, &reg, predicted, sensor_origin, time)?;
        }
        Ok((reg, locks))
    }

    /// The lock-on test: `reg` converged with an RMS below `acquisition.lock_rms`.
    pub(super) fn passes_lock_on(&self, reg: &Registration) -> bool {
        reg.status == Status::Converged && reg.rms < self.params.acquisition.lock_rms
    }

    /// Orders the grid's starts ([`GRID_HYPOTHESES`] around the prediction `predicted`) by
    /// how near the surface every few of the profile's points lie from each: their mean
    /// squared distance (in `grid.scores`), each capped at [`RANK_CAP`]; ties in the grid's
    /// order. Under a finite budget an attempt takes about 10 profiles, and in the grid's
    /// own order, nearest first, a model error 20 mm off waited a second for its start. A
    /// point of the true surface moved by δ lies within |δ| of it, so the start nearest
    /// the truth scores low, and a start millimetres above or below the surface high;
    /// along the surface the score tells less. As many points as the budget leaves,
    /// [`RANK_POINTS`] at most.
    pub(super) fn rank_grid(&mut self, predicted: &Isometry3<f64>) {
        let cost = &self.budget.cost;
        let per_point = cost.scale * cost.exact_us * GRID_HYPOTHESES.len() as f64;
        let points = self
            .budget
            .units(&self.spent, per_point, RANK_POINTS)
            .clamp(1, RANK_POINTS);
        let stride = self.points.len().div_ceil(points).max(1);
        let scored = self.points.iter().step_by(stride).count();
        self.target.prepare_exact();
        for (score, [x, y, z]) in self.grid.scores.iter_mut().zip(GRID_HYPOTHESES) {
            let start = Isometry3::translation(x, y, z) * predicted;
            let sum: f64 = self
                .points
                .iter()
                .step_by(stride)
                .map(|p| {
                    let q = (start * p).coords;
                    let (c, _) = self.target.closest_point_exact(&q);
                    (c - q).norm_squared().min(RANK_CAP * RANK_CAP)
                })
                .sum();
            *score = sum / scored.max(1) as f64;
        }
        self.spent.exact += (scored * GRID_HYPOTHESES.len()) as u64;
        let scores = &self.grid.scores;
        for (k, slot) in self.grid.order.iter_mut().enumerate() {
            *slot = k;
        }
        self.grid
            .order
            .sort_unstable_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(a.cmp(&b)));
    }

    /// The start of the next acquisition attempt. Odd attempts: the best registration so
    /// far (or the model's prediction `predicted`) moved by the next of [`HYPOTHESES`];
    /// after each full cycle of them, also turned about the profile's centroid by the next
    /// of [`ROTATIONS`] (a wrong minimum the translations all fall back into may be one a
    /// rotation leaves). Even attempts: the prediction moved by the next of
    /// [`GRID_HYPOTHESES`], under a finite budget in [`Self::rank_grid`]'s order.
    pub(super) fn hypothesis(
        &self,
        acquisition: &mut Acquisition,
        predicted: Isometry3<f64>,
    ) -> Isometry3<f64> {
        acquisition.attempts += 1;
        // Every other attempt starts from the grid around the prediction: the chain of
        // best-so-far starts can stay among wrong minima that are all far from the truth.
        if acquisition.attempts.is_multiple_of(2) {
            let k = (acquisition.attempts / 2 - 1) % GRID_HYPOTHESES.len();
            let k = if acquisition.ranked {
                self.grid.order[k]
            } else {
                k
            };
            let [x, y, z] = GRID_HYPOTHESES[k];
            return Isometry3::translation(x, y, z) * predicted;
        }
        let attempt = acquisition.attempts / 2;
        let base = acquisition.best.map_or(predicted, |(_, t)| t);
        let [x, y, z] = HYPOTHESES[attempt % HYPOTHESES.len()];
        let cycle = (attempt / HYPOTHESES.len()) % (ROTATIONS.len() + 1);
        let turn = match cycle.checked_sub(1).map(|k| ROTATIONS[k]) {
            Some([rx, ry, rz]) if !self.points.is_empty() => {
                let sum = self
                    .points
                    .iter()
                    .fold(Vector3::zeros(), |a, p| a + p.coords);
                let c = (base * Point3::from(sum / self.points.len() as f64)).coords;
                let rotation = Isometry3::rotation(Vector3::new(rx, ry, rz).map(f64::to_radians));
                Isometry3::translation(c.x, c.y, c.z)
                    * rotation
                    * Isometry3::translation(-c.x, -c.y, -c.z)
            }
            _ => Isometry3::identity(),
        };
        Isometry3::translation(x, y, z) * turn * base
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The acquisition's grid: every offset of the 5 x 5 x 5 lattice at 8 mm but the centre,
    /// once each, nearest first; so any offset within ±20 mm per axis has a start within
    /// 4√3 mm of it.
    #[test]
    fn the_grid_of_starts_covers_the_cube_nearest_first() {
        let grid: Vec<Vector3<f64>> = GRID_HYPOTHESES.iter().map(|&v| v.into()).collect();
        assert!(grid.windows(2).all(|w| w[0].norm() <= w[1].norm() + 1e-15));
        for (i, a) in grid.iter().enumerate() {
            assert!(a.norm() > 0.0 && a.amax() <= 0.016 + 1e-15, "{a}");
            assert!(
                grid[i + 1..].iter().all(|b| (a - b).norm() > 1e-6),
                "twice: {a}"
            );
        }
        let mut rng = 7u64;
        for _ in 0..1000 {
            let mut draw = || {
                rng = rng
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.04
            };
            let offset = Vector3::new(draw(), draw(), draw());
            let nearest = std::iter::once(Vector3::zeros())
                .chain(grid.iter().copied())
                .map(|g| (g - offset).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(
                nearest <= 0.004 * 3f64.sqrt() + 1e-12,
                "{offset}: {nearest}"
            );
        }
    }
}
