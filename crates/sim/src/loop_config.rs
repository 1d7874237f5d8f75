//! The loop's rates and switches (`[loop]`): controller and scanner periods, what runs,
//! and when a registration's result takes effect.

use scanservo_estimation::IcpRecord;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};

/// The most registrations in flight at once (`[loop] icp_latency` over `scan_period`).
pub const MAX_IN_FLIGHT: usize = 16;

/// Where a registration's compute time comes from (`[loop] icp_compute`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ComputeTime {
    /// The wall clock's.
    #[default]
    Measured,
    /// Its work priced by the cost model ([`CostModel`]).
    Modelled,
}

impl ComputeTime {
    /// The compute time of the registration `record` (µs).
    pub fn of(self, record: &IcpRecord) -> f64 {
        match self {
            Self::Measured => record.latency_us,
            Self::Modelled => record.cost_us,
        }
    }
}

/// Rates and switches of the loop (Tables 3.1, 5.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Controller, trajectory, filter and fusion period T_R (s). Default 125e-6.
    pub controller_dt: f64,
    /// Scanner and ICP period (s). Default 0.05.
    pub scan_period: f64,
    /// RK4 sub-steps of the plant per controller period. Default 1.
    pub plant_substeps: usize,
    /// Use the pose estimation (scanner, ICP, filter, fusion). Default true.
    pub estimation: bool,
    /// Add the scanner noise. Default true.
    pub noise: bool,
    /// Apply the model error to the plant. Default true.
    pub model_error: bool,
    /// Simulated time after the path's end (s). Default 2.
    pub settle_time: f64,
    /// Fixed delay before an ICP result takes effect (s). Default 0.
    pub icp_latency: f64,
    /// Also delay each ICP result by its compute time (`icp_compute`: the wall clock's or
    /// the cost model's), as a real system would; with the wall clock's the run depends on
    /// the machine and its load. Default false; `precision` and `realistic`: true.
    pub icp_latency_measured: bool,
    /// With `icp_latency_measured`: the registrar takes one profile at a time, as a single
    /// registration thread does, and a profile that arrives while it still computes an
    /// earlier one is not registered (`faults.busy_profiles`). Without it every profile is
    /// registered, however long the ones before it took. Default false; `precision` and
    /// `realistic`: true.
    pub icp_one_at_a_time: bool,
    /// With `icp_latency_measured`: the measured compute time counts this many times, for a
    /// registrar on a computer faster (< 1) or slower (> 1) than the one the simulation
    /// runs on. Default 1.
    pub icp_compute_scale: f64,
    /// With `icp_latency_measured`: a registration's compute time is the wall clock's
    /// (`measured`, the default) or its work priced by `[estimator.cost]` (`modelled`: the
    /// same on any machine and under any load, so a run that takes one profile at a time
    /// is reproducible; a slower computer is `estimator.cost.scale`; `precision` and
    /// `realistic` use it).
    pub icp_compute: ComputeTime,
    /// Record every this many controller steps (80 = 100 Hz). Default 80.
    pub record_every: usize,
    /// Pull the null space toward the initial configuration instead of q = 0 (4.29).
    /// With the Appendix A.1 poses the path start is far from q = 0 along the self-motion,
    /// and pulling there keeps the arm reconfiguring all run long; its model error then
    /// changes faster than the pose filter follows. Default true.
    pub null_space_to_initial: bool,
    /// Register the profiles on a second thread while the controller runs, where the
    /// estimator can (the calibrating one) and the latency is not measured: `true`, `false`,
    /// or unset (the default) for "if the machine has a second core". The results are the
    /// same either way; with an `icp_latency` of a scan period or more, the registrations
    /// overlap the simulation.
    pub pipelined: Option<bool>,
}

impl LoopConfig {
    /// How many times a registration's measured compute time counts in the loop:
    /// `icp_compute_scale` with `icp_latency_measured`, else 0 (a fixed latency alone).
    pub fn compute_scale(&self) -> f64 {
        if self.icp_latency_measured {
            self.icp_compute_scale
        } else {
            0.0
        }
    }

    /// How many times a registration's measured compute time keeps the registrar from the
    /// next profiles: [`Self::compute_scale`] with `icp_one_at_a_time`, else 0 (every
    /// profile is registered).
    pub fn busy_scale(&self) -> f64 {
        if self.icp_one_at_a_time {
            self.compute_scale()
        } else {
            0.0
        }
    }
}

impl LoopConfig {
    /// Checks the loop's settings; the error names the key.
    pub(crate) fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| Err(SimError::Config(format!("`{key}`: {why}")));
        let r = self;
        if !(r.controller_dt > 0.0 && r.controller_dt <= 0.01) {
            return bad("loop.controller_dt", "must lie in (0, 0.01] s");
        }
        if r.scan_period.is_nan() || r.scan_period < r.controller_dt {
            return bad("loop.scan_period", "must be at least one controller period");
        }
        if r.plant_substeps == 0 || r.record_every == 0 {
            return bad(
                "loop.plant_substeps / loop.record_every",
                "must be at least 1",
            );
        }
        if !(r.settle_time >= 0.0 && r.icp_latency >= 0.0) {
            return bad(
                "loop.settle_time / loop.icp_latency",
                "must be non-negative",
            );
        }
        if !(r.icp_compute_scale.is_finite() && r.icp_compute_scale > 0.0) {
            return bad("loop.icp_compute_scale", "must be positive and finite");
        }
        if r.icp_compute_scale != 1.0 && !r.icp_latency_measured {
            return bad(
                "loop.icp_compute_scale",
                "needs `loop.icp_latency_measured = true` (it scales the measured compute time)",
            );
        }
        if r.icp_one_at_a_time && !r.icp_latency_measured {
            return bad(
                "loop.icp_one_at_a_time",
                "needs `loop.icp_latency_measured = true` (with a fixed latency alone a \
                 registration takes no time, so the registrar is never busy); a registrar \
                 that keeps up with a fixed latency: `icp_latency_measured = false`, \
                 `icp_one_at_a_time = false`, `icp_compute = \"measured\"`",
            );
        }
        if r.icp_compute == ComputeTime::Modelled && !r.icp_latency_measured {
            return bad(
                "loop.icp_compute",
                "needs `loop.icp_latency_measured = true` (without it no compute time \
                 counts); a fixed latency alone: `icp_compute = \"measured\"`",
            );
        }
        if r.icp_compute == ComputeTime::Modelled && r.icp_compute_scale != 1.0 {
            return bad(
                "loop.icp_compute_scale",
                "scales the measured compute time; a modelled one is scaled by \
                 `estimator.cost.scale`",
            );
        }
        if r.icp_latency >= MAX_IN_FLIGHT as f64 * r.scan_period {
            return bad(
                "loop.icp_latency",
                &format!(
                    "must be shorter than {MAX_IN_FLIGHT} x loop.scan_period (registrations in \
                     flight at once)"
                ),
            );
        }
        Ok(())
    }
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            controller_dt: 125e-6,
            scan_period: 0.05,
            plant_substeps: 1,
            estimation: true,
            noise: true,
            model_error: true,
            settle_time: 2.0,
            icp_latency: 0.0,
            icp_latency_measured: false,
            icp_one_at_a_time: false,
            icp_compute_scale: 1.0,
            icp_compute: ComputeTime::Measured,
            record_every: 80,
            null_space_to_initial: true,
            pipelined: None,
        }
    }
}
