//! [`Scenario`]: every parameter of a closed-loop run (docs/scenario.md, thesis Tables 2.1-5.1),
//! read from TOML with the thesis's values as defaults. Unknown keys are errors.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use scanservo_control::{ControllerParams, PoseFilterParams, TrajectoryParams};
use scanservo_icp::{IcpParams, Variant};
use scanservo_scanner::{ScannerParams, WorkpieceParams};
use serde::{Deserialize, Serialize};

use crate::faults::FaultsConfig;
use scanservo_estimation::{Budget, CalibrationParams, CostModel};

use crate::error::{Result, SimError};
pub use crate::loop_config::{ComputeTime, LoopConfig, MAX_IN_FLIGHT};

/// A pose as translation (m) and rotation matrix rows (Appendix A.1 style).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    /// Translation (m).
    pub translation: [f64; 3],
    /// Rotation matrix, row by row.
    pub rotation: [[f64; 3]; 3],
}

impl PoseConfig {
    /// The pose, with the rotation re-orthonormalised (the thesis gives 0.866 for √3/2).
    pub fn isometry(&self, name: &'static str) -> Result<Isometry3<f64>> {
        let m = Matrix3::from_row_slice(&self.rotation.concat());
        if !m
            .iter()
            .chain(self.translation.iter())
            .all(|v| v.is_finite())
        {
            return Err(SimError::Config(format!("pose `{name}` is not finite")));
        }
        let det = m.determinant();
        if !(det > 0.9 && det < 1.1) || (m.transpose() * m - Matrix3::identity()).amax() > 0.01 {
            return Err(SimError::Config(format!(
                "pose `{name}`: the rotation is not a rotation matrix (det {det:.3})"
            )));
        }
        let rot = Rotation3::from_matrix_eps(&m, 1e-12, 100, Rotation3::identity());
        Ok(Isometry3::from_parts(
            Translation3::from(nalgebra::Vector3::from(self.translation)),
            UnitQuaternion::from_rotation_matrix(&rot),
        ))
    }
}

/// Robot and model error (Tables 2.1, 5.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// URDF file; empty for the bundled iiwa 14.
    pub urdf: String,
    /// Base link name.
    pub base_link: String,
    /// Flange link name.
    pub tip_link: String,
    /// Model error ~d_y per joint (m) (2.25). Default 2 mm on all 7.
    pub model_error_d_y: Vec<f64>,
    /// Model error ~q per joint (deg). Default [0, 0, 0, 0.5, 1, 1, 1].
    pub model_error_q_deg: Vec<f64>,
    /// Workpiece mass (kg), carried as payload. Default 2.
    pub workpiece_mass: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            urdf: String::new(),
            base_link: "iiwa_link_0".into(),
            tip_link: "iiwa_link_ee".into(),
            model_error_d_y: vec![0.002; 7],
            model_error_q_deg: vec![0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0],
            workpiece_mass: 2.0,
        }
    }
}

/// The workpiece: a mesh file or the generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkpieceConfig {
    /// Mesh file (STL, OBJ, PLY) in the object frame O; empty for the generated one.
    pub file: String,
    /// Scale of the file's units to m. Default 1e-3 (CAD in mm).
    pub scale: f64,
    /// Generator settings. Default: 1e5 triangles as a cube sphere (`tessellation =
    /// "cube_sphere"`), unlike the generator's own default (geodesic). The scenario's
    /// decisions (holder offset, course, initial configuration) and the results in the README
    /// were worked out on it. The geodesic mesh cuts ApPzE's bias about fivefold (preset
    /// `ideal`: 0.009 mm / 0.03 deg instead of 0.045 mm / 0.19 deg) but moves the course's
    /// start by about 1 mm, which selects an arm configuration whose model error changes
    /// faster under the 50 ms sampling (`estimation`: 0.62 mm / 0.91 deg instead of
    /// 0.51 mm / 0.57 deg) and whose first cold registrations exceed the 5 deg rejection.
    pub generator: WorkpieceParams,
    /// Translation of the mesh in O = E (m). Default [0, 0, -0.087]: the generated solid
    /// (z from 0 to 112 mm) sits in a holder around the flange with its top 25 mm in front
    /// of the flange face. With the Appendix A.1 tool pose a contact 112 mm in front of the
    /// flange would need the elbow (joint 4) at about 123 deg, beyond its 120 deg limit; at
    /// 25 mm it needs about 105 deg.
    pub offset: [f64; 3],
}

impl Default for WorkpieceConfig {
    fn default() -> Self {
        Self {
            file: String::new(),
            scale: 1e-3,
            generator: WorkpieceParams {
                tessellation: scanservo_scanner::Tessellation::CubeSphere,
                ..WorkpieceParams::default()
            },
            offset: [0.0, 0.0, -0.087],
        }
    }
}

/// The kind of course (docs/scenario.md, "Courses").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CourseKind {
    /// From `start` along `direction` over the surface, `trajectory.length` long (§5.1.1).
    #[default]
    Line,
    /// Straight legs between `waypoints` with their corners rounded by `corner_radius`,
    /// projected onto the surface along `project_along`.
    Polyline,
    /// A smooth spline through `waypoints`, each of its samples on the closest point of
    /// the surface.
    Spline,
    /// `passes` parallel passes of `pass_length` from `start` along `direction`, each the
    /// step `pass_step` from the one before, back and forth, joined by half-circle turns of
    /// diameter |`pass_step`|; projected onto the surface along `project_along`.
    Raster,
}

/// Where the contact frame's x axis points along the course.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadingRule {
    /// Along the course's tangent: the tool turns with the course (seams).
    Tangent,
    /// Along `heading_direction` in O, in the surface's tangent plane (rasters).
    Fixed,
}

/// The course over the workpiece (§5.1.1 and docs/scenario.md, "Courses"). Points are in
/// O, in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathConfig {
    /// `line` (the default), `polyline`, `spline` or `raster`.
    pub kind: CourseKind,
    /// `line` and `raster`: start point above the surface in O (m); projected onto it.
    /// Default [-0.09, 0, 0.1].
    pub start: [f64; 3],
    /// `line` and `raster`: direction in O (of the first pass). Default +x.
    pub direction: [f64; 3],
    /// Sample spacing of the course (m). Default 0.002.
    pub spacing: f64,
    /// `polyline` and `spline`: the waypoints on the part in O (m), at least 2. Empty with
    /// `file`.
    pub waypoints: Vec<[f64; 3]>,
    /// `polyline` and `spline`: a CSV file of waypoints instead, one `x,y,z` row each (m, in
    /// O; a header row and `#` comments are skipped). Relative to the working directory.
    pub file: String,
    /// How far a waypoint (or the raster's start) may lie off the surface (m). Default 0.005.
    pub max_offset: f64,
    /// `polyline`: radius of the arcs that round its corners (m). Default 0.01.
    pub corner_radius: f64,
    /// `polyline` and `raster`: the direction along which the drawing is projected onto
    /// the surface (toward it); unset (the default): against the surface normal at the
    /// first waypoint (`polyline`) or the start (`raster`).
    pub project_along: Option<[f64; 3]>,
    /// `raster`: number of passes. Default 10.
    pub passes: usize,
    /// `raster`: length of each pass (m). Default 0.16.
    pub pass_length: f64,
    /// `raster`: from one pass to the next in O (m), across `direction`. Default
    /// [0, 0.008, 0].
    pub pass_step: [f64; 3],
    /// The contact frame's heading: `tangent` or `fixed`; unset (the default): `fixed` for
    /// `raster`, `tangent` for the others.
    pub heading: Option<HeadingRule>,
    /// With `heading = "fixed"`: the heading in O; unset: `direction`.
    pub heading_direction: Option<[f64; 3]>,
    /// Rest at each interior waypoint (`polyline`, `spline`) or at the end of each pass but
    /// the last (`raster`), s. Default 0.
    pub dwell: f64,
    /// The tightest turn the tool may take: the course's radius of curvature is checked
    /// against it (m). Default 0.002.
    pub min_turn_radius: f64,
}

impl PathConfig {
    /// Checks the values on their own (the course itself is checked when it is built on
    /// the surface); the error names the key.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| Err(SimError::Config(format!("`path.{key}`: {why}")));
        if !(self.spacing > 0.0 && self.spacing < 0.02) {
            return bad("spacing", "must lie in (0, 0.02) m");
        }
        let vectors = [
            ("start", Some(self.start)),
            ("direction", Some(self.direction)),
            ("pass_step", Some(self.pass_step)),
            ("project_along", self.project_along),
            ("heading_direction", self.heading_direction),
        ];
        for (key, v) in vectors {
            if v.is_some_and(|v| !v.iter().all(|c| c.is_finite())) {
                return bad(key, "must be finite");
            }
        }
        let positive = [
            ("max_offset", self.max_offset),
            ("corner_radius", self.corner_radius),
            ("pass_length", self.pass_length),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(key, "must be positive and finite");
            }
        }
        if !(self.dwell.is_finite() && self.dwell >= 0.0) {
            return bad("dwell", "must be zero or positive (s)");
        }
        if !(self.min_turn_radius.is_finite() && self.min_turn_radius >= 0.0) {
            return bad("min_turn_radius", "must be zero or positive (m)");
        }
        let drawn = matches!(self.kind, CourseKind::Polyline | CourseKind::Spline);
        if !drawn && (!self.waypoints.is_empty() || !self.file.is_empty()) {
            return bad(
                "waypoints",
                "only a `polyline` or `spline` course has waypoints",
            );
        }
        if self.kind == CourseKind::Raster && !(1..=10_000).contains(&self.passes) {
            return bad("passes", "must lie in 1 ..= 10000");
        }
        if self.heading_direction.is_some() && self.heading == Some(HeadingRule::Tangent) {
            return bad("heading_direction", "applies to `heading = \"fixed\"` only");
        }
        Ok(())
    }
}

impl Default for PathConfig {
    fn default() -> Self {
        Self {
            kind: CourseKind::Line,
            start: [-0.09, 0.0, 0.1],
            direction: [1.0, 0.0, 0.0],
            spacing: 0.002,
            waypoints: Vec::new(),
            file: String::new(),
            max_offset: 0.005,
            corner_radius: 0.01,
            project_along: None,
            passes: 10,
            pass_length: 0.16,
            pass_step: [0.0, 0.008, 0.0],
            heading: None,
            heading_direction: None,
            dwell: 0.0,
            min_turn_radius: 0.002,
        }
    }
}

/// Poses of base, tool and sensor in W (Appendix A.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PosesConfig {
    /// Robot base B (mounted upside down).
    pub base: PoseConfig,
    /// Stationary tool T.
    pub tool: PoseConfig,
    /// Line scanner S.
    pub sensor: PoseConfig,
}

impl Default for PosesConfig {
    fn default() -> Self {
        Self {
            base: PoseConfig {
                translation: [0.0, 0.0, 1.9],
                rotation: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            },
            tool: PoseConfig {
                translation: [-0.65, 0.0, 1.5],
                rotation: [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
            },
            sensor: PoseConfig {
                translation: [-0.8578, 0.0, 1.635],
                rotation: [[0.0, 0.866, 0.5], [-1.0, 0.0, 0.0], [0.0, -0.5, 0.866]],
            },
        }
    }
}

/// Which pose estimator the loop runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// The thesis's: ICP per profile, latency, the pose filter (3.23)-(3.26).
    #[default]
    Thesis,
    /// Ours: the kinematic error learnt online, the correction predicted from q
    /// ([`scanservo_estimation::CalibratingEstimator`]).
    Calibrating,
}

/// The estimator and its settings (`[estimator]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Which estimator. Default `thesis`.
    pub kind: EstimatorKind,
    /// Settings of the calibrating estimator (`[estimator.calibration]`).
    pub calibration: CalibrationParams,
    /// A `calibration.json` of an earlier run for the calibrating estimator to start from
    /// (what it learnt becomes the prior). Empty (the default): start from the nominal
    /// model.
    pub start_from: String,
    /// The longest the arm moves on blind with the calibrating estimator (s): once the
    /// motion has started (T_init) and no registration was used for longer than this (the
    /// workpiece lost and not found again, the sensor silent), the desired motion
    /// decelerates to rest where it is and the run ends there, marked `stopped` in the
    /// summary. Default 0.5 (the longest dropout `realistic` draws is 0.2 s); `inf` never
    /// stops. The thesis's filter has no lock to lose: it holds its last pose through
    /// the registrations its gates (3.21) reject, as in the thesis, and never stops.
    pub max_blind_s: f64,
    /// The calibrating estimator's compute budget per profile (µs): an acquisition attempt
    /// that does not fit goes on with the next profile, priced by `[estimator.cost]`. Unset
    /// (the default): one scan period for a registrar that takes one profile at a time
    /// (`[loop] icp_one_at_a_time`), none for one that keeps up; `inf`: no bound.
    pub budget_us: Option<f64>,
    /// The prices of the estimators' work on the computer they run on (µs per unit): what
    /// the budget is measured in, and each registration's `cost_us` (the scheduler's
    /// compute time with `[loop] icp_compute = "modelled"`).
    pub cost: CostModel,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::default(),
            calibration: CalibrationParams::default(),
            start_from: String::new(),
            max_blind_s: 0.5,
            budget_us: None,
            cost: CostModel::default(),
        }
    }
}

impl EstimatorConfig {
    /// The budget of a profile in the loop `run` ([`Self::budget_us`]).
    pub fn budget(&self, run: &LoopConfig) -> Budget {
        let default = if run.icp_one_at_a_time {
            run.scan_period * 1e6
        } else {
            f64::INFINITY
        };
        Budget {
            us: self.budget_us.unwrap_or(default),
            cost: self.cost,
        }
    }
}

/// Everything a run needs. `Scenario::default()` is the thesis's §5.3 (estimation) run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Name of the preset this came from.
    pub preset: String,
    /// Seed of the scanner noise.
    pub seed: u64,
    /// Robot, model error, payload.
    pub robot: RobotConfig,
    /// The workpiece.
    pub workpiece: WorkpieceConfig,
    /// The course.
    pub path: PathConfig,
    /// Poses in W.
    pub poses: PosesConfig,
    /// Scanner (Table 2.2).
    pub scanner: ScannerParams,
    /// ICP (Table 3.3).
    pub icp: IcpParams,
    /// Pose filter (Table 3.2).
    pub filter: PoseFilterParams,
    /// Trajectory (Table 4.1).
    pub trajectory: TrajectoryParams,
    /// Controller (Table 5.1).
    pub controller: ControllerParams,
    /// The pose estimator.
    pub estimator: EstimatorConfig,
    /// Loop rates and switches.
    #[serde(rename = "loop")]
    pub run: LoopConfig,
    /// Faults and unmodelled errors (all off but in `realistic`).
    pub faults: FaultsConfig,
}

/// The presets of the thesis's chapter 5.
pub const PRESETS: [&str; 8] = [
    "estimation",
    "no-estimation",
    "pd",
    "ideal",
    "noise-only",
    "model-error-only",
    "precision",
    "realistic",
];

impl Scenario {
    /// A preset: `estimation` (§5.3), `no-estimation` (§5.2), `pd` (§5.4, PD without
    /// estimation), `ideal` (§5.5.1), `noise-only` (§5.5.2), `model-error-only` (§5.5.3);
    /// ours: `precision`, the thesis's scenario with the calibrating estimator
    /// (docs/estimation.md), and `realistic`, `precision` in a cell with every fault of
    /// docs/faults.md.
    pub fn preset(name: &str) -> Result<Self> {
        let mut s = Self {
            preset: name.to_string(),
            seed: 1,
            ..Self::default()
        };
        // Ours on top of the thesis's ApPzE: a weak prior toward the warm start keeps the
        // directions a profile barely constrains from following the noise (see IcpParams).
        s.icp.prior = 1e-3;
        match name {
            "estimation" => {}
            "no-estimation" => s.run.estimation = false,
            "pd" => {
                s.run.estimation = false;
                s.controller = ControllerParams::pd();
            }
            "ideal" => {
                s.run.noise = false;
                s.run.model_error = false;
            }
            "noise-only" => s.run.model_error = false,
            "model-error-only" => s.run.noise = false,
            "precision" | "realistic" => {
                s.estimator.kind = EstimatorKind::Calibrating;
                // The estimator's tracking ICP, a profile every millisecond.
                s.icp = scanservo_estimation::calibrating::tracking_icp(&s.icp);
                s.run.scan_period = 0.001;
                // A real cell's profile reaches the estimator after its exposure and
                // transfer, its result the controller after the registration: 2 ms in all
                // (two profiles in flight), which lets the registrations run on a second
                // core beside the simulation (`[loop] pipelined`).
                s.run.icp_latency = 0.002;
                // A cell with one computer: the registrar takes one profile at a time
                // within a budget of one scan period, each result due its compute time
                // after the 2 ms, that time the cost model's price of the work
                // (`[estimator.cost]`, calibrated against the wall clock) so that a run is
                // the same on any machine and under any load.
                s.run.icp_latency_measured = true;
                s.run.icp_one_at_a_time = true;
                s.run.icp_compute = ComputeTime::Modelled;
                if name == "realistic" {
                    s.realistic();
                }
            }
            _ => {
                return Err(SimError::Config(format!(
                    "unknown preset `{name}`; one of {}",
                    PRESETS.join(", ")
                )));
            }
        }
        Ok(s)
    }

    /// The cell of `realistic` (docs/faults.md has where each number comes from): spurious
    /// points and bursts of them, random dropouts and partial profiles, the tool in the
    /// line, a slip of the workpiece, the residual mounting error of a calibrated sensor,
    /// capture jitter, elastic joints with torque sensing and a 20 N process force; robust
    /// weights in the ICP against the outliers, and the estimator's settings for an
    /// elastic arm.
    fn realistic(&mut self) {
        // Tracking and slips along the beams (PrPzE, once a lock held; closest points
        // before): the line the tool cuts short biases closest points' weak turn by the
        // noise, which the estimate followed while the arm rested after a slip, and which
        // a slip measured with them kept (docs/faults.md).
        self.icp.variant = Variant::ProjectivePointToPlane;
        // One undamped step: damping shrinks the one step from the prediction along the
        // directions a profile barely constrains, so each registration reports the
        // prediction there with a measurement's information, a prior in disguise that the
        // estimate left slowly after a slip at rest (91 of 100 random scenarios within
        // 0.1 mm / 0.1 deg against 88 damped). `precision` keeps it: on an elastic arm
        // whose compliance it does not identify, that prior held the mismatch out of the
        // weakly observed errors (docs/faults.md).
        self.icp.damping = 0.0;
        self.icp.robust = scanservo_icp::RobustKernel::AdaptiveTukey {
            factor: 4.685,
            min: 5e-5,
        };
        // With robust weights the inliers' RMS is below the noise's σ (46 µm median, at
        // most 58 µm while tracking, where the plain one is 51): a wrong minimum whose
        // outliers the weights hide passes 100 µm (98 µm seen, on a line the tool cut
        // short), so the lock-on asks for 1.5 times the median.
        self.estimator.calibration.acquisition.lock_rms = 7e-5;
        let f = &mut self.faults;
        f.outliers.fraction = 0.03;
        f.outliers.burst_probability = 0.05;
        f.dropouts.rate = 0.2;
        f.dropouts.partial_probability = 0.02;
        f.occlusion.tool = true;
        f.slips = vec![crate::faults::SlipConfig {
            at: 12.0,
            translation: [0.0, 0.0, -0.0005],
            rotation_deg: [0.3, 0.0, 0.0],
        }];
        f.mounting = crate::faults::PoseError {
            translation: [1e-5, 0.0, 0.0],
            rotation_deg: [0.0, 0.0, 0.005],
        };
        f.timing.jitter = 1e-4;
        // An elastic arm whose torque sensors' deflection is compensated through a
        // stiffness identified 10 % high (the defaults), the drives' rotor inertias known,
        // and a process force along the tool axis into the surface, measured at the tool
        // and fed forward.
        f.elastic.enabled = true;
        f.elastic.compensation = true;
        f.process_force.force = [0.0, 0.0, -20.0];
        f.process_force.from = 0.2;
        f.process_force.feedforward = true;
        // What the compensation leaves: the joints' compliance identified (what is left is
        // 1/K - 1/K̂, 5e-6 to 3e-5 rad/Nm here); a bias floor for what the model still
        // misses, so the θ̂ solves do not fit it with weakly observed parameters; the
        // lock-on's step blended in rather than swinging the elastic arm at once.
        let c = &mut self.estimator.calibration;
        c.compliance.prior = 1e-5;
        c.keyframes.bias_sigma_translation = 2e-5;
        c.keyframes.bias_sigma_rotation = 3e-4;
        c.output.lock_on_time_constant = 0.15;
    }

    /// Parses TOML on top of a preset's defaults (`preset` key or `base`).
    pub fn from_toml(text: &str, base: &str) -> Result<Self> {
        let value: toml::Table =
            toml::from_str(text).map_err(|e| SimError::Config(e.to_string()))?;
        Self::from_table(value, base)
    }

    /// As [`Scenario::from_toml`], from keys already parsed (the Python layer's dicts).
    pub fn from_table(value: toml::Table, base: &str) -> Result<Self> {
        let preset = value
            .get("preset")
            .and_then(|v| v.as_str())
            .unwrap_or(base)
            .to_string();
        let mut merged = toml::Table::try_from(Self::preset(&preset)?)
            .map_err(|e| SimError::Config(e.to_string()))?;
        merge(&mut merged, value);
        let s: Self = merged
            .try_into()
            .map_err(|e: toml::de::Error| SimError::Config(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    /// The scenario as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot serialise: {e}"))
    }

    /// Checks values that serde cannot; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| Err(SimError::Config(format!("`{key}`: {why}")));
        self.estimator.calibration.validate()?;
        self.faults.validate()?;
        let blind = self.estimator.max_blind_s;
        if blind.is_nan() || blind <= 0.0 {
            return bad(
                "estimator.max_blind_s",
                "must be positive (inf: never stop)",
            );
        }
        if !self.estimator.start_from.is_empty()
            && self.estimator.kind != EstimatorKind::Calibrating
        {
            return bad(
                "estimator.start_from",
                "only the calibrating estimator (`kind = \"calibrating\"`) starts from a calibration",
            );
        }
        if self.icp.variant.needs_sensor_origin()
            && self.estimator.kind != EstimatorKind::Calibrating
        {
            return bad(
                "icp.variant",
                &format!(
                    "`{}` registers along the beams, which only the calibrating estimator \
                     (`kind = \"calibrating\"`) does; the thesis's registers plain profiles",
                    self.icp.variant.short_name()
                ),
            );
        }
        self.run.validate()?;
        // After the loop's: the default budget is its scan period.
        self.estimator.budget(&self.run).validate()?;
        let r = &self.run;
        if self.robot.workpiece_mass.is_nan() || self.robot.workpiece_mass <= 0.0 {
            return bad("robot.workpiece_mass", "must be positive");
        }
        self.path.validate()?;
        if (self.filter.dt - r.controller_dt).abs() > 1e-15
            || (self.trajectory.dt - r.controller_dt).abs() > 1e-15
            || (self.controller.dt - r.controller_dt).abs() > 1e-15
        {
            return bad(
                "filter.dt / trajectory.dt / controller.dt",
                "must equal loop.controller_dt",
            );
        }
        self.trajectory
            .validate()
            .map_err(|e| SimError::Config(format!("`trajectory`: {e}")))?;
        self.scanner
            .validate()
            .map_err(|e| SimError::Config(format!("`scanner`: {e}")))?;
        self.icp
            .validate()
            .map_err(|e| SimError::Config(format!("`icp`: {e}")))?;
        for (name, p) in [
            ("poses.base", &self.poses.base),
            ("poses.tool", &self.poses.tool),
            ("poses.sensor", &self.poses.sensor),
        ] {
            p.isometry(name)
                .map(|_| ())
                .map_err(|e| SimError::Config(format!("`{name}`: {e}")))?;
        }
        Ok(())
    }

    /// Controller periods between two profiles.
    pub fn scan_every(&self) -> usize {
        ((self.run.scan_period / self.run.controller_dt).round() as usize).max(1)
    }
}

/// Merges TOML table `from` into `into`, tables key by key, other values replaced.
pub(crate) fn merge(into: &mut toml::Table, from: toml::Table) {
    for (k, v) in from {
        match (into.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}
