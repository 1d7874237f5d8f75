//! What `[faults]` says happens, checked.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::elastic::{ElasticConfig, ProcessForceConfig};
use crate::error::{Result, SimError};

/// Spurious points (`[faults.outliers]`): reflections and dust put points off the surface,
/// most of all on shiny machined parts (Wang 2014, "Outlier formation and removal in 3D
/// laser scanned point clouds", UBC: specular reflections give clusters of them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutlierConfig {
    /// Fraction of each profile's valid points moved off the surface. Default 0.
    pub fraction: f64,
    /// How far along its beam, in front of the surface or behind it, drawn uniformly
    /// between `min_distance` and `max_distance` (m; kept within the measuring range).
    /// Default 0.002.
    pub min_distance: f64,
    /// Default 0.03.
    pub max_distance: f64,
    /// Probability per profile of a burst: the beams next to an edge of the line (a jump
    /// of the range or its end) all off the surface, as multiple reflections there give.
    /// Default 0.
    pub burst_probability: f64,
    /// Beams of a burst. Default 15.
    pub burst_beams: usize,
    /// Active from this time (s). Default 0.
    pub from: f64,
    /// Active until this time (s). Default: the whole run.
    pub until: f64,
}

impl Default for OutlierConfig {
    fn default() -> Self {
        Self {
            fraction: 0.0,
            min_distance: 0.002,
            max_distance: 0.03,
            burst_probability: 0.0,
            burst_beams: 15,
            from: 0.0,
            until: f64::INFINITY,
        }
    }
}

/// Profiles that never arrive and profiles with a gap (`[faults.dropouts]`): a network or
/// trigger hiccup, a beam stretch without a return on a dark or steep patch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DropoutConfig {
    /// Scheduled dropouts, `[from, to]` (s) each: no profile is captured in between.
    pub windows: Vec<[f64; 2]>,
    /// Random dropouts per second (a Poisson process over the run). Default 0.
    pub rate: f64,
    /// Their duration, uniform between these (s). Default 0.01.
    pub min_duration: f64,
    /// Default 0.2.
    pub max_duration: f64,
    /// Probability per profile of a stretch of beams without a return. Default 0.
    pub partial_probability: f64,
    /// The stretch's length, uniform from 1 to this many beams. Default 120.
    pub partial_max_beams: usize,
}

impl Default for DropoutConfig {
    fn default() -> Self {
        Self {
            windows: Vec::new(),
            rate: 0.0,
            min_duration: 0.01,
            max_duration: 0.2,
            partial_probability: 0.0,
            partial_max_beams: 120,
        }
    }
}

/// The stationary tool in the scanner's view (`[faults.occlusion]`): a cylinder along the
/// tool's axis from just behind its contact, which hides part of the line near the contact
/// and returns points of its own. With the thesis's poses (Appendix A.1) the line passes
/// 13 mm from the contact, on the workpiece's side: a tool narrower than about 40 mm stays
/// out of it; the default is a 50 mm spindle nose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OcclusionConfig {
    /// Put the tool in the scene. Default false.
    pub tool: bool,
    /// Its radius (m). Default 0.025.
    pub radius: f64,
    /// Its length (m). Default 0.08.
    pub length: f64,
    /// Gap between the contact point and the cylinder's end (m). Default 0.003.
    pub clearance: f64,
    /// The cell knows its tool: the points within 1 mm of its shape (located with the
    /// configured sensor pose) are dropped before registration, as a region of interest set
    /// in the scanner would. Default true.
    pub mask: bool,
}

impl Default for OcclusionConfig {
    fn default() -> Self {
        Self {
            tool: false,
            radius: 0.025,
            length: 0.08,
            clearance: 0.003,
            mask: true,
        }
    }
}

/// A slip of the workpiece in its holder (`[[faults.slips]]`): from `at` on, the real
/// object frame is the holder's moved by this (in O, rotation about O's origin).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlipConfig {
    /// When (s).
    pub at: f64,
    /// Translation (m). Default [0, 0, -0.0005]: pressed 0.5 mm into the holder (along
    /// O's z, the part's axis).
    #[serde(default = "slip_translation")]
    pub translation: [f64; 3],
    /// Rotation vector (deg). Default [0.3, 0, 0]: tilted about O's x, the course's
    /// direction.
    #[serde(default = "slip_rotation")]
    pub rotation_deg: [f64; 3],
}

fn slip_translation() -> [f64; 3] {
    [0.0, 0.0, -0.0005]
}

fn slip_rotation() -> [f64; 3] {
    [0.3, 0.0, 0.0]
}

/// A pose error: translation (m) and rotation vector (deg).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseError {
    /// Translation (m).
    pub translation: [f64; 3],
    /// Rotation vector (deg).
    pub rotation_deg: [f64; 3],
}

impl PoseError {
    /// The error as a transform.
    pub fn isometry(&self) -> Isometry3<f64> {
        isometry(self.translation, self.rotation_deg)
    }

    /// Its size (mm, deg).
    pub fn size(&self) -> (f64, f64) {
        let iso = self.isometry();
        (
            iso.translation.vector.norm() * 1e3,
            iso.rotation.angle().to_degrees(),
        )
    }
}

pub(super) fn isometry(translation: [f64; 3], rotation_deg: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(Vector3::from(translation)),
        UnitQuaternion::from_scaled_axis(Vector3::from(rotation_deg).map(f64::to_radians)),
    )
}

/// Capture timing (`[faults.timing]`). The registration's own compute time as a further
/// delay is `[loop] icp_latency_measured`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimingConfig {
    /// Standard deviation of the capture-time jitter (s): each profile is paired with the
    /// joint readings of a moment this far off (Gaussian, cut at 3 σ). Default 0.
    pub jitter: f64,
}

/// Every fault of a run (`[faults]`); all off by default.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultsConfig {
    /// Spurious points.
    pub outliers: OutlierConfig,
    /// Missing and partial profiles.
    pub dropouts: DropoutConfig,
    /// The tool as an occluder.
    pub occlusion: OcclusionConfig,
    /// Slips of the workpiece, each at its time.
    pub slips: Vec<SlipConfig>,
    /// The sensor's true pose is the configured one times this (in S); the estimator
    /// knows only the configured one.
    pub mounting: PoseError,
    /// Capture timing.
    pub timing: TimingConfig,
    /// Elastic joints (the arm's number of joints is checked with the arm).
    pub elastic: ElasticConfig,
    /// A force of the process at the contact.
    pub process_force: ProcessForceConfig,
}

/// How long after a slip the total error is not held to the accuracy (s), in
/// [`super::FaultReport::max_total_error_mm_outside_slips`].
pub const SLIP_RECOVERY: f64 = 0.3;

impl FaultsConfig {
    /// Checks every value; the error names the key. Absurd but well-defined magnitudes
    /// (every point an outlier, every profile dropped, a slip of centimetres) are allowed:
    /// the loop must survive them.
    pub fn validate(&self) -> Result<()> {
        self.outliers.validate()?;
        self.dropouts.validate()?;
        self.occlusion.validate()?;
        for (i, slip) in self.slips.iter().enumerate() {
            slip.validate(i)?;
        }
        let m = &self.mounting;
        let (mm, deg) = (
            Vector3::from(m.translation).norm() * 1e3,
            Vector3::from(m.rotation_deg).norm(),
        );
        if !(mm.is_finite() && deg.is_finite() && mm < 100.0 && deg < 45.0) {
            return bad(
                "mounting",
                "must be finite, below 100 mm and 45 deg (a sensor that far off is not mounted)",
            );
        }
        let j = self.timing.jitter;
        if !(j.is_finite() && (0.0..0.1).contains(&j)) {
            return bad("timing.jitter", "must lie in [0, 0.1) s");
        }
        self.process_force.validate()
    }
}

/// A bad `[faults]` value: its key and what it must be.
fn bad(key: &str, why: &str) -> Result<()> {
    Err(SimError::Config(format!("`faults.{key}`: {why}")))
}

/// Whether `v` is a probability.
fn probability(v: f64) -> bool {
    (0.0..=1.0).contains(&v)
}

impl OutlierConfig {
    fn validate(&self) -> Result<()> {
        let o = self;
        if !probability(o.fraction) {
            return bad("outliers.fraction", "must lie in [0, 1]");
        }
        if !probability(o.burst_probability) {
            return bad("outliers.burst_probability", "must lie in [0, 1]");
        }
        if !(o.min_distance >= 0.0 && o.max_distance >= o.min_distance && o.max_distance < 1.0) {
            return bad(
                "outliers.min_distance / max_distance",
                "need 0 <= min_distance <= max_distance < 1 m",
            );
        }
        if !(o.from >= 0.0 && o.until > o.from) {
            return bad("outliers.from / until", "need 0 <= from < until");
        }
        Ok(())
    }
}

impl DropoutConfig {
    fn validate(&self) -> Result<()> {
        let d = self;
        if !(d.rate.is_finite() && d.rate >= 0.0 && d.rate <= 1000.0) {
            return bad("dropouts.rate", "must lie in [0, 1000] per second");
        }
        if !(d.min_duration > 0.0 && d.max_duration >= d.min_duration && d.max_duration < 1e6) {
            return bad(
                "dropouts.min_duration / max_duration",
                "need 0 < min_duration <= max_duration",
            );
        }
        if let Some(w) = d
            .windows
            .iter()
            .find(|[a, b]| !(a.is_finite() && b.is_finite() && *a >= 0.0 && b > a))
        {
            return bad(
                "dropouts.windows",
                &format!("[{}, {}] is not a window: need 0 <= from < to", w[0], w[1]),
            );
        }
        if !probability(d.partial_probability) {
            return bad("dropouts.partial_probability", "must lie in [0, 1]");
        }
        if d.partial_max_beams == 0 {
            return bad("dropouts.partial_max_beams", "must be at least 1");
        }
        Ok(())
    }
}

impl OcclusionConfig {
    fn validate(&self) -> Result<()> {
        let c = self;
        if !(c.radius > 0.0 && c.radius < 1.0 && c.length > 0.0 && c.length < 10.0) {
            return bad(
                "occlusion.radius / length",
                "must be positive (and below 1 m / 10 m)",
            );
        }
        if !(c.clearance >= 0.0 && c.clearance < 1.0) {
            return bad("occlusion.clearance", "must lie in [0, 1) m");
        }
        Ok(())
    }
}

impl SlipConfig {
    /// Checks slip `i` of `[[faults.slips]]`.
    fn validate(&self, i: usize) -> Result<()> {
        let finite = self
            .translation
            .iter()
            .chain(&self.rotation_deg)
            .all(|v| v.is_finite());
        if !(self.at.is_finite() && self.at >= 0.0 && finite) {
            return bad(
                &format!("slips[{i}]"),
                "needs a time >= 0 and a finite translation and rotation",
            );
        }
        if Vector3::from(self.translation).norm() > 0.5 {
            return bad(&format!("slips[{i}].translation"), "a slip beyond 0.5 m");
        }
        Ok(())
    }
}
