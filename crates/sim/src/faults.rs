//! Faults and the errors no model has (`[faults]`, docs/faults.md): spurious points,
//! dropouts, an occluding tool, a workpiece that slips in its holder, a mis-mounted sensor,
//! capture-time jitter, and (configured here, made to happen by the plant: see
//! [`crate::elastic`]) elastic joints and a process force. [`FaultsConfig`] says what happens; [`Faults`] makes it happen
//! in the loop (with its own random stream, so a scenario without faults runs as before);
//! [`FaultLog`] follows what happened and what the estimator made of it, for the `faults`
//! section of `summary.json` and the `/events` of the MCAP.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use scanservo_scanner::{BeamStatus, Mesh, Profile, ScannerParams};
use serde::{Deserialize, Serialize};

use crate::elastic::{ElasticConfig, ProcessForceConfig};
use crate::error::{Result, SimError};
use scanservo_estimation::{EstimatorEvent, IcpRecord};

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

fn isometry(translation: [f64; 3], rotation_deg: [f64; 3]) -> Isometry3<f64> {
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
/// [`FaultReport::max_total_error_mm_outside_slips`].
pub const SLIP_RECOVERY: f64 = 0.3;

impl FaultsConfig {
    /// Checks every value; the error names the key. Absurd but well-defined magnitudes
    /// (every point an outlier, every profile dropped, a slip of centimetres) are allowed:
    /// the loop must survive them.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| Err(SimError::Config(format!("`faults.{key}`: {why}")));
        let o = &self.outliers;
        let probability = |v: f64| (0.0..=1.0).contains(&v);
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
        let d = &self.dropouts;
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
        let c = &self.occlusion;
        if !(c.radius > 0.0 && c.radius < 1.0 && c.length > 0.0 && c.length < 10.0) {
            return bad(
                "occlusion.radius / length",
                "must be positive (and below 1 m / 10 m)",
            );
        }
        if !(c.clearance >= 0.0 && c.clearance < 1.0) {
            return bad("occlusion.clearance", "must lie in [0, 1) m");
        }
        for (i, slip) in self.slips.iter().enumerate() {
            let finite = slip
                .translation
                .iter()
                .chain(&slip.rotation_deg)
                .all(|v| v.is_finite());
            if !(slip.at.is_finite() && slip.at >= 0.0 && finite) {
                return bad(
                    &format!("slips[{i}]"),
                    "needs a time >= 0 and a finite translation and rotation",
                );
            }
            if Vector3::from(slip.translation).norm() > 0.5 {
                return bad(&format!("slips[{i}].translation"), "a slip beyond 0.5 m");
            }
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
        }
    }
}
/// The faults a run is given, drawn once from the scenario's seed (its own random stream).
pub struct Faults {
    config: FaultsConfig,
    rng: rand::rngs::Xoshiro256PlusPlus,
    /// The dropouts, sorted and merged: no profile in `[from, to)`.
    dropouts: Vec<(f64, f64)>,
    /// The first dropout not yet over, the dropout in progress (its start), and the next
    /// slip to happen.
    next_dropout: usize,
    dropped_since: Option<f64>,
    next_slip: usize,
    slip: Isometry3<f64>,
    /// The sensor's true pose error (in S), the occluder in W.
    mounting: Isometry3<f64>,
    occluder: Option<Mesh>,
    /// The occluder's start and unit axis in W, for the mask.
    occluder_axis: Option<(Point3<f64>, Vector3<f64>)>,
    jitter: Option<Normal<f64>>,
}

impl Faults {
    /// The faults of `config` over a run of `duration` s, drawn from `seed`.
    pub fn new(config: &FaultsConfig, seed: u64, duration: f64) -> Result<Self> {
        config.validate()?;
        // A stream of its own: the scanner's noise is the same with faults or without.
        let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6661_756c_7473);
        let d = &config.dropouts;
        let mut windows: Vec<(f64, f64)> = d.windows.iter().map(|[a, b]| (*a, *b)).collect();
        if d.rate > 0.0 {
            let mut t = 0.0;
            loop {
                t += -(1.0 - rng.random_range(0.0..1.0f64)).ln() / d.rate;
                if t >= duration {
                    break;
                }
                let length = rng.random_range(d.min_duration..=d.max_duration);
                windows.push((t, t + length));
                t += length;
            }
        }
        windows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut dropouts: Vec<(f64, f64)> = Vec::with_capacity(windows.len());
        for (a, b) in windows {
            match dropouts.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => dropouts.push((a, b)),
            }
        }
        let mut slips = config.slips.clone();
        slips.sort_by(|a, b| a.at.total_cmp(&b.at));
        let j = config.timing.jitter;
        Ok(Self {
            config: FaultsConfig {
                slips,
                ..config.clone()
            },
            rng,
            dropouts,
            next_dropout: 0,
            dropped_since: None,
            next_slip: 0,
            slip: Isometry3::identity(),
            mounting: config.mounting.isometry(),
            occluder: None,
            occluder_axis: None,
            jitter: (j > 0.0).then(|| Normal::new(0.0, j).expect("jitter validated finite")),
        })
    }

    /// The occluding tool, a cylinder along the axis `axis` (unit, in W) from `contact`
    /// (the tool point, in W) away from the workpiece, if `[faults.occlusion] tool`.
    pub fn place_occluder(&mut self, contact: &Point3<f64>, axis: &Vector3<f64>) -> Result<()> {
        let c = self.config.occlusion;
        if !c.tool {
            return Ok(());
        }
        let cylinder = cylinder(c.radius, c.length, 24)?;
        // The cylinder's z from the contact along `axis`, starting `clearance` behind it.
        let rotation = UnitQuaternion::rotation_between(&Vector3::z(), axis).unwrap_or_else(|| {
            UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI)
        });
        let start = contact + axis * c.clearance;
        let iso_w_c = Isometry3::from_parts(Translation3::from(start.coords), rotation);
        self.occluder = Some(cylinder.transformed(&iso_w_c));
        self.occluder_axis = Some((start, *axis));
        Ok(())
    }

    /// Drops the points of `profile` within 1 mm of the occluder, located with the
    /// configured sensor pose `iso_w_s` (`[faults.occlusion] mask`); returns how many.
    pub fn mask(&self, iso_w_s: &Isometry3<f64>, profile: &mut Profile) -> usize {
        let c = self.config.occlusion;
        let Some((start, axis)) = self.occluder_axis.filter(|_| c.mask) else {
            return 0;
        };
        const MARGIN: f64 = 1e-3;
        let mut masked = 0;
        for i in 0..profile.points.len() {
            let Some(p) = profile.points[i] else {
                continue;
            };
            let d = iso_w_s * p - start;
            let along = d.dot(&axis);
            let across = (d - axis * along).norm();
            if (-MARGIN..=c.length + MARGIN).contains(&along) && across <= c.radius + MARGIN {
                profile.status[i] = BeamStatus::NoHit;
                profile.points[i] = None;
                profile.distance[i] = f64::NAN;
                masked += 1;
            }
        }
        masked
    }

    /// The sensor's true pose in its configured one.
    pub fn mounting(&self) -> &Isometry3<f64> {
        &self.mounting
    }

    /// The occluder in W, if there is one.
    pub fn occluder(&self) -> Option<&Mesh> {
        self.occluder.as_ref()
    }

    /// The holder's slip at `time` (the real object frame is E · slip; None before the
    /// first), and the event of a slip that happens now (one per period: slips scheduled
    /// at the same time follow each other a controller period apart).
    pub fn slip(&mut self, time: f64) -> (Option<Isometry3<f64>>, Option<Event>) {
        let mut event = None;
        if let Some(s) = self
            .config
            .slips
            .get(self.next_slip)
            .filter(|s| s.at <= time)
        {
            let step = isometry(s.translation, s.rotation_deg);
            self.slip *= step;
            self.next_slip += 1;
            event = Some(Event {
                time_s: time,
                kind: EventKind::Slipped {
                    translation_mm: step.translation.vector.norm() * 1e3,
                    rotation_deg: step.rotation.angle().to_degrees(),
                },
            });
        }
        ((self.next_slip > 0).then_some(self.slip), event)
    }

    /// Whether the profile due at `time` never arrives, and the event of a dropout that
    /// begins or ends now (times in increasing order).
    pub fn dropped(&mut self, time: f64) -> (bool, Option<Event>) {
        while self
            .dropouts
            .get(self.next_dropout)
            .is_some_and(|(_, to)| *to <= time)
        {
            self.next_dropout += 1;
        }
        let inside = self
            .dropouts
            .get(self.next_dropout)
            .is_some_and(|(from, to)| (*from..*to).contains(&time));
        let event = match (inside, self.dropped_since) {
            (true, None) => {
                self.dropped_since = Some(time);
                Some(Event {
                    time_s: time,
                    kind: EventKind::DropoutBegan,
                })
            }
            (false, Some(since)) => {
                self.dropped_since = None;
                Some(Event {
                    time_s: time,
                    kind: EventKind::DropoutEnded {
                        duration_s: time - since,
                    },
                })
            }
            _ => None,
        };
        (inside, event)
    }

    /// The capture-time offset of the next profile (s).
    pub fn jitter(&mut self) -> f64 {
        match &self.jitter {
            Some(normal) => {
                let s = self.config.timing.jitter;
                normal.sample(&mut self.rng).clamp(-3.0 * s, 3.0 * s)
            }
            None => 0.0,
        }
    }

    /// The profile taken at `time` as a real scanner would deliver it: a stretch without
    /// returns, spurious points, a burst at an edge. Returns what was done.
    pub fn corrupt(
        &mut self,
        time: f64,
        scanner: &ScannerParams,
        profile: &mut Profile,
    ) -> Corrupted {
        let mut done = Corrupted::default();
        let n = profile.status.len();
        if n == 0 {
            return done;
        }
        let d = &self.config.dropouts;
        if d.partial_probability > 0.0 && self.rng.random_bool(d.partial_probability) {
            let len = self.rng.random_range(1..=d.partial_max_beams.min(n));
            let start = self.rng.random_range(0..=n - len);
            for i in start..start + len {
                if profile.status[i] == BeamStatus::Valid {
                    done.missing_beams += 1;
                }
                profile.status[i] = BeamStatus::NoHit;
                profile.points[i] = None;
                profile.distance[i] = f64::NAN;
            }
            done.partial = true;
        }
        let o = self.config.outliers;
        if !(o.from..o.until).contains(&time) {
            return done;
        }
        if o.fraction > 0.0 {
            for i in 0..n {
                if profile.status[i] == BeamStatus::Valid && self.rng.random_bool(o.fraction) {
                    self.move_off(scanner, profile, i, &o);
                    done.spurious_points += 1;
                }
            }
        }
        if o.burst_probability > 0.0 && self.rng.random_bool(o.burst_probability) {
            let edges = (0..n).filter(|&i| is_edge(profile, i)).count();
            if edges > 0 {
                let k = self.rng.random_range(0..edges);
                let edge = (0..n).filter(|&i| is_edge(profile, i)).nth(k).unwrap_or(0);
                // Inward from the edge: toward the valid side.
                let inward: isize = if edge + 1 < n && profile.status[edge + 1] == BeamStatus::Valid
                {
                    1
                } else {
                    -1
                };
                let mut i = edge as isize;
                for _ in 0..o.burst_beams {
                    if i < 0 || i >= n as isize || profile.status[i as usize] != BeamStatus::Valid {
                        break;
                    }
                    self.move_off(scanner, profile, i as usize, &o);
                    done.spurious_points += 1;
                    i += inward;
                }
                done.burst = true;
            }
        }
        done
    }

    /// Moves the point of beam `i` along its beam by a random distance, within the range.
    fn move_off(
        &mut self,
        scanner: &ScannerParams,
        profile: &mut Profile,
        i: usize,
        o: &OutlierConfig,
    ) {
        let Some(p) = profile.points[i] else {
            return;
        };
        let distance = p.coords.norm();
        let direction = p.coords / distance;
        // The measuring range along this beam.
        let far = scanner.beam_end(i).norm();
        let near = far * scanner.t_g();
        let off = self.rng.random_range(o.min_distance..=o.max_distance);
        let ahead = self.rng.random_bool(0.5);
        let mut moved = if ahead {
            distance - off
        } else {
            distance + off
        };
        if !(near..=far).contains(&moved) {
            moved = if ahead {
                distance + off
            } else {
                distance - off
            };
        }
        let moved = moved.clamp(near, far);
        profile.points[i] = Some(Point3::from(direction * moved));
        profile.distance[i] = moved;
    }
}

/// What [`Faults::corrupt`] did to a profile.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Corrupted {
    /// Points moved off the surface.
    pub spurious_points: usize,
    /// Valid beams blanked by a partial profile.
    pub missing_beams: usize,
    /// The profile had a stretch without returns.
    pub partial: bool,
    /// The profile had a burst at an edge.
    pub burst: bool,
    /// Points dropped as the known tool's.
    pub masked_points: usize,
}

/// A valid beam next to an invalid one or to a jump of the range by more than 1 mm.
fn is_edge(profile: &Profile, i: usize) -> bool {
    if profile.status[i] != BeamStatus::Valid {
        return false;
    }
    let n = profile.status.len();
    [i.checked_sub(1), (i + 1 < n).then_some(i + 1)]
        .into_iter()
        .any(|j| match j {
            None => true,
            Some(j) => {
                profile.status[j] != BeamStatus::Valid
                    || (profile.distance[j] - profile.distance[i]).abs() > 1e-3
            }
        })
}

/// A closed cylinder of `radius` and `length` along +z from the origin, `segments` around.
pub(crate) fn cylinder(radius: f64, length: f64, segments: u32) -> Result<Mesh> {
    let mut vertices = Vec::with_capacity(2 * segments as usize + 2);
    for k in 0..segments {
        let a = std::f64::consts::TAU * k as f64 / segments as f64;
        let (x, y) = (radius * a.cos(), radius * a.sin());
        vertices.push(Point3::new(x, y, 0.0));
        vertices.push(Point3::new(x, y, length));
    }
    let (bottom, top) = (2 * segments, 2 * segments + 1);
    vertices.push(Point3::new(0.0, 0.0, 0.0));
    vertices.push(Point3::new(0.0, 0.0, length));
    let mut triangles = Vec::with_capacity(4 * segments as usize);
    for k in 0..segments {
        let (a0, a1) = (2 * k, 2 * k + 1);
        let (b0, b1) = (2 * ((k + 1) % segments), 2 * ((k + 1) % segments) + 1);
        triangles.push([a0, b0, b1]);
        triangles.push([a0, b1, a1]);
        triangles.push([bottom, b0, a0]);
        triangles.push([top, a1, b1]);
    }
    Mesh::new(vertices, triangles).map_err(|e| SimError::Setup(format!("the occluding tool: {e}")))
}

/// A dropout and how the estimator came back from it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DropoutReport {
    /// From (s).
    pub from_s: f64,
    /// To: the first profile back (s); None if the run ended first.
    pub to_s: Option<f64>,
    /// From the first profile back to the first registration the estimator used (s).
    pub relock_delay_s: Option<f64>,
}

/// A slip and its detection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlipReport {
    /// When it happened (s).
    pub at_s: f64,
    /// By (mm).
    pub translation_mm: f64,
    /// By (deg).
    pub rotation_deg: f64,
    /// When the estimator's detection took effect (its profile's capture plus the
    /// latency, s); None if it was not detected (the thesis's estimator simply follows).
    pub detected_s: Option<f64>,
    /// `detected_s - at_s`.
    pub detection_delay_s: Option<f64>,
    /// The capture of the first profile after the slip (s): later than `at_s` by up to a
    /// profile period, or by a dropout the slip fell into; None if none came.
    pub first_profile_s: Option<f64>,
    /// `detected_s - first_profile_s`: the delay the estimator is responsible for.
    pub delay_since_first_profile_s: Option<f64>,
}

/// A time the estimate was lost (the controller held the last calibration meanwhile).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossReport {
    /// From (the capture of the registration that lost it, s).
    pub from_s: f64,
    /// To (the capture of the registration that locked on again, s); None if not.
    pub to_s: Option<f64>,
    /// Why.
    pub why: String,
}

/// The `faults` section of `summary.json`: what was injected and what the estimator did.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultReport {
    /// Points moved off the surface (spread and in bursts).
    pub spurious_points: usize,
    /// Profiles with a burst at an edge.
    pub bursts: usize,
    /// Profiles with a stretch of beams without returns, and the valid beams it blanked.
    pub partial_profiles: usize,
    /// Valid beams blanked.
    pub missing_beams: usize,
    /// Points dropped as the known tool's (`[faults.occlusion] mask`).
    pub masked_points: usize,
    /// Profiles that never arrived.
    pub dropped_profiles: usize,
    /// Each dropout.
    pub dropouts: Vec<DropoutReport>,
    /// The longest dropout (s).
    pub longest_dropout_s: f64,
    /// Each slip.
    pub slips: Vec<SlipReport>,
    /// The sensor's mounting error (mm, deg).
    pub mounting_error_mm: f64,
    /// Its rotation (deg).
    pub mounting_error_deg: f64,
    /// The largest capture-time offset drawn (s).
    pub max_jitter_s: f64,
    /// Registrations the estimator did not use (no estimate, or rejected against its
    /// prediction).
    pub unused_registrations: usize,
    /// Profiles that arrived while the registrar still computed an earlier one and were not
    /// registered (`[loop] icp_one_at_a_time`; 0 without it).
    pub busy_profiles: usize,
    /// Times the estimate was lost.
    pub losses: Vec<LossReport>,
    /// The largest distance elastic joints put the flange from where the real arm's
    /// kinematics at the readings say (mm); 0 with rigid joints.
    pub max_deflection_mm: f64,
    /// Its largest rotation (deg).
    pub max_deflection_deg: f64,
    /// The largest process force (N).
    pub max_process_force_n: f64,
    /// Max total error over t >= T_init, except within [`SLIP_RECOVERY`] after a slip (mm).
    pub max_total_error_mm_outside_slips: f64,
    /// The same in deg.
    pub max_total_error_deg_outside_slips: f64,
    /// Everything that happened, in order.
    pub events: Vec<Event>,
}

/// Builds the [`FaultReport`] during a run.
#[derive(Debug, Default)]
pub struct FaultLog {
    report: FaultReport,
    latency: f64,
    /// A dropout ended and its first profile back: waiting for the first used registration.
    back: Option<(usize, Option<f64>)>,
    slip_times: Vec<f64>,
}

impl FaultLog {
    /// For a run of the faults `config` whose results take effect `latency` after capture.
    pub fn new(latency: f64, config: &FaultsConfig) -> Self {
        let (mm, deg) = config.mounting.size();
        Self {
            report: FaultReport {
                mounting_error_mm: mm,
                mounting_error_deg: deg,
                ..FaultReport::default()
            },
            latency,
            back: None,
            slip_times: config.slips.iter().map(|s| s.at).collect(),
        }
    }

    /// A fault happened (a dropout began or ended, a slip).
    pub fn injected(&mut self, event: &Event) {
        let r = &mut self.report;
        let t = event.time_s;
        match event.kind {
            EventKind::DropoutBegan => r.dropouts.push(DropoutReport {
                from_s: t,
                to_s: None,
                relock_delay_s: None,
            }),
            EventKind::DropoutEnded { duration_s } => {
                if let Some(d) = r.dropouts.last_mut() {
                    d.to_s = Some(t);
                }
                r.longest_dropout_s = r.longest_dropout_s.max(duration_s);
                self.back = Some((r.dropouts.len().saturating_sub(1), None));
            }
            EventKind::Slipped {
                translation_mm,
                rotation_deg,
            } => r.slips.push(SlipReport {
                at_s: t,
                translation_mm,
                rotation_deg,
                detected_s: None,
                detection_delay_s: None,
                first_profile_s: None,
                delay_since_first_profile_s: None,
            }),
            _ => {}
        }
        r.events.push(*event);
    }

    /// The flange's deflection by elastic joints this period (mm, deg; None if rigid) and
    /// the process force's magnitude (N).
    pub fn deformed(&mut self, deflection: Option<(f64, f64)>, force: f64) {
        let r = &mut self.report;
        if let Some((mm, deg)) = deflection {
            r.max_deflection_mm = r.max_deflection_mm.max(mm);
            r.max_deflection_deg = r.max_deflection_deg.max(deg);
        }
        r.max_process_force_n = r.max_process_force_n.max(force);
    }

    /// A profile that never arrived.
    pub fn dropped(&mut self) {
        self.report.dropped_profiles += 1;
    }

    /// A profile that arrived while the registrar was busy, not registered.
    pub fn busy(&mut self) {
        self.report.busy_profiles += 1;
    }

    /// What [`Faults::corrupt`] did to a profile, and the capture's time offset.
    pub fn corrupted(&mut self, c: &Corrupted, jitter: f64) {
        let r = &mut self.report;
        r.spurious_points += c.spurious_points;
        r.missing_beams += c.missing_beams;
        r.masked_points += c.masked_points;
        r.partial_profiles += usize::from(c.partial);
        r.bursts += usize::from(c.burst);
        r.max_jitter_s = r.max_jitter_s.max(jitter.abs());
    }

    /// A registration: whether the estimator used it, and its event (returned, to record).
    pub fn registered(&mut self, record: &IcpRecord) -> Option<Event> {
        let r = &mut self.report;
        let t = record.time_s;
        if !record.accepted {
            r.unused_registrations += 1;
        }
        // Registered after the slip, a profile may still have been captured before it.
        let after = |s: &&mut SlipReport| s.first_profile_s.is_none() && s.at_s <= t;
        for slip in r.slips.iter_mut().filter(after) {
            slip.first_profile_s = Some(t);
        }
        if let Some((i, first)) = self.back {
            let first = first.unwrap_or(t);
            self.back = if record.accepted {
                if let Some(d) = r.dropouts.get_mut(i) {
                    d.relock_delay_s = Some(t - first);
                }
                None
            } else {
                Some((i, Some(first)))
            };
        }
        let kind = EventKind::from(record.event?);
        match kind {
            EventKind::LockLost { rejected, failed } => r.losses.push(LossReport {
                from_s: t,
                to_s: None,
                why: format!(
                    "{} registrations in a row unused: {rejected} did not fit the prediction \
                     (beyond their covariance or their RMS), {failed} had no estimate",
                    rejected + failed
                ),
            }),
            EventKind::LockedOn | EventKind::SlipDetected => {
                if let Some(loss) = r.losses.last_mut().filter(|l| l.to_s.is_none()) {
                    loss.to_s = Some(t);
                }
            }
            _ => {}
        }
        if kind == EventKind::SlipDetected {
            let effective = t + self.latency;
            if let Some(slip) = r
                .slips
                .iter_mut()
                .rev()
                .find(|s| s.detected_s.is_none() && s.at_s <= effective)
            {
                slip.detected_s = Some(effective);
                slip.detection_delay_s = Some(effective - slip.at_s);
                slip.delay_since_first_profile_s = slip.first_profile_s.map(|f| effective - f);
            }
        }
        let event = Event { time_s: t, kind };
        r.events.push(event);
        Some(event)
    }

    /// The total error (mm, deg) at `time` >= T_init.
    pub fn total_error(&mut self, time: f64, (mm, deg): (f64, f64)) {
        if self
            .slip_times
            .iter()
            .any(|&at| (at..at + SLIP_RECOVERY).contains(&time))
        {
            return;
        }
        let r = &mut self.report;
        r.max_total_error_mm_outside_slips = r.max_total_error_mm_outside_slips.max(mm);
        r.max_total_error_deg_outside_slips = r.max_total_error_deg_outside_slips.max(deg);
    }

    /// The report.
    pub fn report(&self) -> FaultReport {
        self.report.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::EventKind;

    #[test]
    fn event_names_are_the_serialised_kinds() {
        let kinds = [
            EventKind::DropoutBegan,
            EventKind::DropoutEnded { duration_s: 0.2 },
            EventKind::Slipped {
                translation_mm: 0.5,
                rotation_deg: 0.1,
            },
            EventKind::LockedOn,
            EventKind::LockLost {
                rejected: 2,
                failed: 1,
            },
            EventKind::SlipDetected,
        ];
        for kind in kinds {
            let value = serde_json::to_value(kind).unwrap();
            assert_eq!(value["kind"], kind.name());
            assert!(!kind.to_string().is_empty());
        }
        assert!(kinds[4].to_string().contains("3 registrations"));
    }
}
