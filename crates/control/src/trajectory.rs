//! The trajectory along the path (§4.1.2): rest for T_init, constant speed v_d, rest (4.3);
//! the path parameter smoothed by the third-order filter (4.4) discretised by zero-order hold
//! (4.5); the desired pose, twist and acceleration of the tool in O (4.6)-(4.8).

use nalgebra::{Isometry3, Rotation3, SVector, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::error::{ControlError, Result};
use crate::path::Path;
use crate::zoh::DiscreteLti;

/// Trajectory parameters; defaults are Tables 4.1 and 5.1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryParams {
    /// Rest before the motion, T_init (s). Default 1.
    pub t_init: f64,
    /// Path speed v_d (m/s). Default 0.007.
    pub speed: f64,
    /// Path length l_p (m), at most the path's own. Default 0.18.
    pub length: f64,
    /// Filter coefficients b_p0, b_p1, b_p2 of (4.4). Default 1000, 300, 30.
    pub filter: [f64; 3],
    /// Sample time T_R (s). Default 125e-6.
    pub dt: f64,
}

impl Default for TrajectoryParams {
    fn default() -> Self {
        Self {
            t_init: 1.0,
            speed: 0.007,
            length: 0.18,
            filter: [1000.0, 300.0, 30.0],
            dt: 125e-6,
        }
    }
}

impl TrajectoryParams {
    /// T_end = T_init + l_p / v_d (4.2).
    pub fn t_end(&self) -> f64 {
        self.t_init + self.length / self.speed
    }

    /// Checks the values on their own (the path's length is checked by [`Trajectory::new`]).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("t_init", self.t_init),
            ("speed", self.speed),
            ("length", self.length),
            ("dt", self.dt),
        ] {
            if !(v.is_finite() && v >= 0.0) || (name != "t_init" && v == 0.0) {
                return Err(ControlError::InvalidParameter {
                    name,
                    value: v,
                    reason: "must be positive and finite",
                });
            }
        }
        if self.filter.iter().any(|b| !(b.is_finite() && *b > 0.0)) {
            return Err(ControlError::InvalidParameter {
                name: "filter",
                value: self.filter[0],
                reason: "coefficients must be positive",
            });
        }
        Ok(())
    }
}

/// Desired output at one instant: the tool pose in O and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Desired {
    /// Desired pose of T (= the contact frame K) in O (4.7).
    pub pose: Isometry3<f64>,
    /// [ḋ_d; ω_d] in O (4.7c).
    pub twist: Vector6<f64>,
    /// [d̈_d; ω̇_d] in O (4.7d).
    pub acceleration: Vector6<f64>,
    /// Filtered path parameter p̄ (m) and its rate (m/s).
    pub p: f64,
    /// ṗ̄ (m/s).
    pub p_dot: f64,
    /// The path's unit tangent ∂π/∂p in O (the x axis of the pose but with a fixed
    /// heading).
    pub tangent: Vector3<f64>,
}

/// A pause of the path parameter: at arc length `at` (m) for `seconds` (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stop {
    /// Arc length of the pause (m), in (0, length).
    pub at: f64,
    /// Its duration (s).
    pub seconds: f64,
}

/// The running trajectory generator: call [`Trajectory::step`] every T_R.
#[derive(Debug, Clone)]
pub struct Trajectory {
    params: TrajectoryParams,
    /// Where the unfiltered parameter starts each stretch at constant speed: (time, p), the
    /// first at T_init; after each stop another.
    stretches: Vec<(f64, f64)>,
    /// When the last stretch reaches the path length.
    t_end: f64,
    /// Since when (s) the unfiltered parameter is held where it was ([`Trajectory::halt`]).
    halted: Option<(f64, f64)>,
    lti: DiscreteLti<3>,
    state: SVector<f64, 3>,
    time: f64,
}

impl Trajectory {
    /// A trajectory at rest at the path start, for a path of at least `params.length`.
    pub fn new(params: TrajectoryParams, path: &Path) -> Result<Self> {
        Self::with_stops(params, path, &[])
    }

    /// As [`Trajectory::new`], pausing at each of `stops` (in increasing arc length): the
    /// unfiltered parameter (4.3) rests there for the stop's seconds.
    pub fn with_stops(params: TrajectoryParams, path: &Path, stops: &[Stop]) -> Result<Self> {
        params.validate()?;
        let mut stretches = vec![(params.t_init, 0.0)];
        let mut last = 0.0;
        for (k, stop) in stops.iter().enumerate() {
            let fine = stop.at > last
                && stop.at < params.length
                && stop.seconds.is_finite()
                && stop.seconds >= 0.0;
            if !fine {
                return Err(ControlError::Path(format!(
                    "stop {k} ({} s at {} m) is not after the one before, within the length \
                     {} m, and of a finite non-negative duration",
                    stop.seconds, stop.at, params.length
                )));
            }
            let (t0, p0) = stretches[stretches.len() - 1];
            stretches.push((t0 + (stop.at - p0) / params.speed + stop.seconds, stop.at));
            last = stop.at;
        }
        let (t0, p0) = stretches[stretches.len() - 1];
        let t_end = if stops.is_empty() {
            params.t_end()
        } else {
            t0 + (params.length - p0) / params.speed
        };
        if params.length > path.length() + 1e-12 {
            return Err(ControlError::InvalidParameter {
                name: "length",
                value: params.length,
                reason: "longer than the path",
            });
        }
        Ok(Self {
            lti: DiscreteLti::low_pass(params.filter, params.dt),
            stretches,
            t_end,
            halted: None,
            params,
            state: SVector::zeros(),
            time: 0.0,
        })
    }

    /// The unfiltered path parameter p(t) (4.3), resting at each stop, and from a halt on
    /// where it was then.
    pub fn raw_parameter(&self, t: f64) -> f64 {
        if let Some((_, p)) = self.halted.filter(|(since, _)| t >= *since) {
            return p;
        }
        self.planned_parameter(t)
    }

    /// p(t) of the plan, without a halt.
    fn planned_parameter(&self, t: f64) -> f64 {
        if t <= self.params.t_init {
            0.0
        } else if t <= self.t_end {
            // The stretch that started last before t; a stop's rest is the time between
            // reaching its arc length and the next stretch's start.
            let k = self.stretches.partition_point(|s| s.0 <= t) - 1;
            let (t0, p0) = self.stretches[k];
            let p = p0 + self.params.speed * (t - t0);
            match self.stretches.get(k + 1) {
                Some(&(_, stop)) => p.min(stop),
                None => p,
            }
        } else {
            self.params.length
        }
    }

    /// When the unfiltered parameter reaches the path's length: T_end of (4.2) plus the
    /// stops (s).
    pub fn t_end(&self) -> f64 {
        self.t_end
    }

    /// Stops the motion where it is now: the unfiltered parameter holds its value from
    /// now on, so the filter (4.4) brings the desired motion to rest smoothly, its speed
    /// falling monotonically (the filter's poles are real: (s + 10)³ by default), within
    /// a few of its time constants and about `speed` x 0.3 s farther along the path. A
    /// second call keeps the first halt.
    pub fn halt(&mut self) {
        if self.halted.is_none() {
            self.halted = Some((self.time, self.planned_parameter(self.time)));
        }
    }

    /// When the motion was halted ([`Trajectory::halt`]), if it was.
    pub fn halted_at(&self) -> Option<f64> {
        self.halted.map(|(t, _)| t)
    }

    /// Elapsed time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Parameters.
    pub fn params(&self) -> &TrajectoryParams {
        &self.params
    }

    /// Advances by T_R (4.5a) with the held input p(t_k). Allocates nothing.
    pub fn step(&mut self) {
        let u = self.raw_parameter(self.time);
        self.state = self.lti.step(&self.state, u);
        self.time += self.params.dt;
    }

    /// [p̄, ṗ̄, p̈̄] now.
    pub fn parameter(&self) -> [f64; 3] {
        [self.state[0], self.state[1], self.state[2]]
    }

    /// The desired output now (4.6)-(4.8).
    pub fn desired(&self, path: &Path) -> Desired {
        let [p, pd, pdd] = self.parameter();
        let f = path.frame(p.clamp(0.0, self.params.length));
        let lin_v = f.d_position * pd;
        let ang_v = f.omega * pd;
        let lin_a = f.dd_position * pd * pd + f.d_position * pdd;
        let ang_a = f.d_omega * pd * pd + f.omega * pdd;
        let rot =
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(f.rotation));
        Desired {
            pose: Isometry3::from_parts(Translation3::from(f.position), rot),
            twist: Vector6::new(lin_v.x, lin_v.y, lin_v.z, ang_v.x, ang_v.y, ang_v.z),
            acceleration: Vector6::new(lin_a.x, lin_a.y, lin_a.z, ang_a.x, ang_a.y, ang_a.z),
            p,
            p_dot: pd,
            tangent: f.d_position,
        }
    }
}

/// Helper for tests and reports: |v| of the linear part.
pub fn linear_speed(twist: &Vector6<f64>) -> f64 {
    Vector3::new(twist[0], twist[1], twist[2]).norm()
}
