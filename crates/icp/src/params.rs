//! Parameters of [`crate::register`]; the defaults are the thesis's Table 3.3.

use serde::{Deserialize, Serialize};

use crate::error::{IcpError, Result};

/// How correspondences are found and which metric is minimised (thesis §3.4 names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// ExPzP: exact closest points on the triangles, point-to-point metric, closed-form
    /// rigid fit (Horn / SVD, eq. 3.5).
    ExactPointToPoint,
    /// ExPzE: exact closest points (BVH), point-to-plane metric: accurate, slower.
    ExactPointToPlane,
    /// ApPzE: nearest face centroid (kd-tree) and that face's plane (§3.2.3): the thesis's
    /// fast method, with a systematic error of a few µm.
    #[default]
    ApproxPointToPlane,
    /// Ours: nearest centroid from the kd-tree, then a walk over neighbouring triangles to
    /// the one that holds the true closest point: ExPzE's accuracy at close to ApPzE's cost.
    RefinedPointToPlane,
    /// Ours, for points measured along known beams ([`crate::register_from`] only): each
    /// point's correspondence is where its beam, from the sensor origin through the point,
    /// first meets the model at the current estimate (projective association), with that
    /// face's plane. The pair then depends on the estimate alone, not on the point's noise
    /// along the beam, so one iteration's step is linear in that noise: unbiased where the
    /// closest point of a noisy point on a curved surface carries its noise into the normal
    /// and the lever arm (a bias of σ² in a short line's weak turn). Needs the model where
    /// the beams hit, so it is for tracking, not for acquisition from far.
    ProjectivePointToPlane,
}

impl Variant {
    /// Whether the variant's correspondences come from the mesh's BVH: exact closest points
    /// or, along the beams, ray casts (built on first use; see
    /// [`crate::Target::prepare_exact`]).
    pub fn uses_bvh(self) -> bool {
        matches!(
            self,
            Self::ExactPointToPoint | Self::ExactPointToPlane | Self::ProjectivePointToPlane
        )
    }

    /// The thesis's short name (ExPzP, ExPzE, ApPzE) or ours (RePzE).
    pub fn short_name(self) -> &'static str {
        match self {
            Self::ExactPointToPoint => "ExPzP",
            Self::ExactPointToPlane => "ExPzE",
            Self::ApproxPointToPlane => "ApPzE",
            Self::RefinedPointToPlane => "RePzE",
            Self::ProjectivePointToPlane => "PrPzE",
        }
    }
    /// Whether the variant needs the points' sensor origin ([`crate::register_from`]).
    pub fn needs_sensor_origin(self) -> bool {
        self == Self::ProjectivePointToPlane
    }

    /// This variant, or for one that pairs along the beams the closest-point one of its
    /// metric (RePzE): for points without a sensor origin, or an estimate far from the
    /// answer, where the beams meet the model elsewhere than the points lie.
    pub fn with_closest_points(self) -> Self {
        if self.needs_sensor_origin() {
            Self::RefinedPointToPlane
        } else {
            self
        }
    }

    /// Every variant that registers points without their sensor origin (the §3.4 study's).
    pub const ALL: [Variant; 4] = [
        Self::ExactPointToPoint,
        Self::ExactPointToPlane,
        Self::ApproxPointToPlane,
        Self::RefinedPointToPlane,
    ];
}

/// Down-weighting of large residuals.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum RobustKernel {
    /// Plain least squares.
    #[default]
    None,
    /// Huber: weight 1 up to `k` (m), `k / |r|` beyond.
    Huber {
        /// Threshold (m).
        k: f64,
    },
    /// Tukey's biweight: `(1 - (r / c)²)²` up to `c` (m), 0 beyond.
    Tukey {
        /// Threshold (m).
        c: f64,
    },
    /// Tukey's biweight with its threshold set each iteration from the residuals:
    /// `c = max(min, factor · 1.4826 · median |r|)` (1.4826 · median |r| estimates σ of
    /// Gaussian residuals; `factor` 4.685 gives 95 % efficiency on them). Outliers (spurious
    /// points of reflections or dust, another part in the line) get no weight once the
    /// registration is near, and far from it the threshold grows with the residuals, so an
    /// acquisition from centimetres still has its correspondences.
    AdaptiveTukey {
        /// Threshold over the robust σ. 4.685 is the classic choice.
        factor: f64,
        /// Least threshold (m): the residuals of a noise-free profile are near zero.
        min: f64,
    },
}

impl RobustKernel {
    /// The kernels by name.
    pub const NAMES: [&'static str; 4] = ["none", "huber", "tukey", "adaptive_tukey"];

    /// The kernel `name` (one of [`Self::NAMES`]) with its usual threshold at the line
    /// scanner's noise, σ = 65 µm (Table 2.2): Huber's 1.345σ and Tukey's 4.685σ, the
    /// constants of 95 % efficiency on Gaussian residuals; the adaptive Tukey's factor
    /// 4.685 and least threshold 50 µm (the `realistic` preset's). None for another name.
    pub fn named(name: &str) -> Option<Self> {
        const SIGMA: f64 = 65e-6;
        Some(match name {
            "none" => Self::None,
            "huber" => Self::Huber { k: 1.345 * SIGMA },
            "tukey" => Self::Tukey { c: 4.685 * SIGMA },
            "adaptive_tukey" => Self::AdaptiveTukey {
                factor: 4.685,
                min: 50e-6,
            },
            _ => return None,
        })
    }

    /// The kernel of one iteration whose residuals have the median magnitude
    /// `median_abs` (m): [`RobustKernel::AdaptiveTukey`] becomes its Tukey, the others stay.
    pub fn at_scale(&self, median_abs: f64) -> Self {
        match *self {
            Self::AdaptiveTukey { factor, min } => Self::Tukey {
                c: (factor * 1.4826 * median_abs).max(min),
            },
            other => other,
        }
    }

    /// Whether the kernel needs the residuals' scale ([`RobustKernel::at_scale`]).
    pub fn is_adaptive(&self) -> bool {
        matches!(self, Self::AdaptiveTukey { .. })
    }

    /// Weight of a residual `r` (m); an adaptive kernel weighs as at its least threshold.
    #[inline]
    pub fn weight(&self, r: f64) -> f64 {
        match *self {
            Self::None => 1.0,
            Self::Huber { k } => {
                let a = r.abs();
                if a <= k { 1.0 } else { k / a }
            }
            Self::Tukey { c } | Self::AdaptiveTukey { min: c, .. } => {
                let u = r / c;
                if u.abs() < 1.0 {
                    (1.0 - u * u).powi(2)
                } else {
                    0.0
                }
            }
        }
    }
}

/// Registration parameters. Defaults: Table 3.3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IcpParams {
    /// Correspondences and metric. Default ApPzE.
    pub variant: Variant,
    /// k_max (3.20). Default 6.
    pub max_iterations: usize,
    /// τ_T,min: a step whose translation (3.17) is below this, with its rotation below
    /// `min_step_rotation`, ends the iteration as converged (3.19) (m). Default 100e-6.
    pub min_step_translation: f64,
    /// τ_R,min (rad), (3.19). Default 0.1 deg.
    pub min_step_rotation: f64,
    /// τ_T,max: a total correction whose translation (3.17) exceeds this is rejected (3.21)
    /// (m). Default 0.05.
    pub max_translation: f64,
    /// τ_R,max (rad), (3.21). Default 5 deg.
    pub max_rotation: f64,
    /// Pairs farther apart than this are dropped (m). Default infinite (none dropped).
    pub max_correspondence_distance: f64,
    /// Robust weighting of the point-to-plane residuals. Default none.
    pub robust: RobustKernel,
    /// Fewer usable correspondences than this gives `TooFewPoints`. Default 6.
    pub min_points: usize,
    /// A direction of the normal matrix whose eigenvalue, relative to the largest, is below
    /// this is reported as weakly constrained (§5.5.1). Default 1e-4.
    pub weak_ratio: f64,
    /// Below this relative eigenvalue the problem is degenerate: the registration stops
    /// with `Degenerate` and returns the initial guess. Default 1e-10.
    pub degenerate_ratio: f64,
    /// Levenberg-Marquardt-style damping of the step: `damping · (rms / L)² · tr(A)` is
    /// added to the scaled normal matrix (L = the points' spread). Far from the answer it
    /// keeps weakly constrained directions (§5.5.1) from overshooting into a rejection; it
    /// vanishes as the residual does, so the converged result is unchanged. A registration
    /// stopped after one step (`max_iterations` 1, from a close prediction) is not
    /// converged: damping shrinks its step along those directions toward the start. 0
    /// gives the thesis's plain Gauss-Newton step. Default 3.
    pub damping: f64,
    /// Weight of a prior that pulls the total correction toward the initial guess:
    /// `prior · tr(A)` times the squared (scaled) correction joins the cost. With a warm
    /// start this keeps directions the profile barely constrains (§5.5.1) near the last
    /// estimate instead of letting noise move them; well-constrained directions are almost
    /// unaffected. 0 (the default) is the thesis's unregularised problem.
    pub prior: f64,
    /// Search correspondences with rayon when there are at least this many points
    /// (`usize::MAX`: always serial). Results are bit-identical either way. Default 2048.
    pub parallel_min_points: usize,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            variant: Variant::ApproxPointToPlane,
            max_iterations: 6,
            min_step_translation: 100e-6,
            min_step_rotation: 0.1f64.to_radians(),
            max_translation: 0.050,
            max_rotation: 5f64.to_radians(),
            max_correspondence_distance: f64::INFINITY,
            robust: RobustKernel::None,
            min_points: 6,
            weak_ratio: 1e-4,
            degenerate_ratio: 1e-10,
            damping: 3.0,
            prior: 0.0,
            parallel_min_points: 2048,
        }
    }
}

impl IcpParams {
    /// The defaults with another variant.
    pub fn with_variant(variant: Variant) -> Self {
        Self {
            variant,
            ..Self::default()
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value, reason| {
            Err(IcpError::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if self.max_iterations == 0 {
            return bad("max_iterations", 0.0, "at least 1");
        }
        for (name, v) in [
            ("min_step_translation", self.min_step_translation),
            ("min_step_rotation", self.min_step_rotation),
            ("max_translation", self.max_translation),
            ("max_rotation", self.max_rotation),
            (
                "max_correspondence_distance",
                self.max_correspondence_distance,
            ),
            ("damping", self.damping),
            ("prior", self.prior),
        ] {
            if v.is_nan() || v < 0.0 {
                return bad(name, v, "must be non-negative");
            }
        }
        if self.min_points < 6 {
            return bad(
                "min_points",
                self.min_points as f64,
                "six points at least fix a pose",
            );
        }
        if !(self.degenerate_ratio >= 0.0
            && self.weak_ratio >= self.degenerate_ratio
            && self.weak_ratio < 1.0)
        {
            return bad(
                "weak_ratio",
                self.weak_ratio,
                "needs 0 <= degenerate_ratio <= weak_ratio < 1",
            );
        }
        match self.robust {
            RobustKernel::Huber { k: t }
            | RobustKernel::Tukey { c: t }
            | RobustKernel::AdaptiveTukey { min: t, .. }
            | RobustKernel::AdaptiveTukey { factor: t, .. }
                if !(t > 0.0 && t.is_finite()) =>
            {
                return bad("robust", t, "the threshold must be positive");
            }
            _ => {}
        }
        Ok(())
    }
}
