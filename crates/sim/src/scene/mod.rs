//! The scene a run is built from: the models (nominal and real), the workpiece and its ICP
//! target, the course on its surface, the poses of base, tool and sensor, the initial
//! configuration.

use std::sync::Arc;

use nalgebra::Isometry3;
use scanservo_control::{Path, Setup, Trajectory};
use scanservo_estimation::calibrating::identified_compliances;
use scanservo_estimation::{CalibratingEstimator, Calibration, Cell, FilteringEstimator};
use scanservo_icp::Target;
use scanservo_kinematics::Model;
use scanservo_scanner::Mesh;

use crate::error::{Result, SimError};
use crate::scenario::Scenario;

mod course;
mod drawing;
mod robot;
mod start;
mod surface;
mod workpiece;

pub use course::{Course, Section};
pub(crate) use robot::SUPPORTED_JOINTS;
pub use workpiece::Workpieces;

/// Everything built once for a run.
pub struct Scene {
    /// The scenario.
    scenario: Scenario,
    /// Controller model (nominal).
    nominal: Arc<Model>,
    /// Plant model (real: model error applied when enabled).
    real: Model,
    /// The workpiece mesh in O, scanned by the scanner and shared with the ICP target.
    mesh: Arc<Mesh>,
    /// ICP target of the workpiece (shared by the scenes of a [`Workpieces`] cache).
    target: Arc<Target>,
    /// The course on the workpiece.
    course: Course,
    /// Poses of base, tool and sensor in W.
    setup: Setup,
    /// Pose of S in W.
    iso_w_s: Isometry3<f64>,
    /// Pose of T in B (fixed: base and tool are stationary), for the loop's process force.
    iso_b_t: Isometry3<f64>,
    /// The initial joint configuration (IK onto the path start).
    q0: Vec<f64>,
    /// The calibration the calibrating estimator starts from (`[estimator] start_from`).
    calibration: Option<Calibration>,
}

impl Scene {
    /// Builds models, workpiece, path and the initial configuration.
    pub fn new(scenario: &Scenario) -> Result<Self> {
        Self::with_workpieces(scenario, &Workpieces::new())
    }

    /// As [`Scene::new`], the workpiece taken from (or added to) `workpieces`.
    pub fn with_workpieces(scenario: &Scenario, workpieces: &Workpieces) -> Result<Self> {
        scenario.validate()?;
        let nominal = robot::load(scenario)?;
        let calibration = start_calibration(scenario, &nominal)?;
        let iso_w_b = scenario.poses.base.isometry("poses.base")?;
        let iso_w_t = scenario.poses.tool.isometry("poses.tool")?;
        let iso_w_s = scenario.poses.sensor.isometry("poses.sensor")?;
        let (mesh, target) = workpieces.get(&scenario.workpiece)?;
        let (nominal, real) = robot::models(scenario, nominal, &iso_w_b, &mesh)?;
        let course = course::course(scenario, &mesh)?;
        // The scene's scenario follows the whole course (a line's is its own length).
        let mut scenario = scenario.clone();
        scenario.trajectory.length = course.length;
        let setup = Setup {
            iso_w_b,
            iso_w_t,
            iso_e_o: Isometry3::identity(),
            flange: nominal.tip(),
        };
        let q0 = start::initial_configuration(&nominal, &course, &setup)?;
        Ok(Self {
            scenario,
            nominal: Arc::new(nominal),
            real,
            mesh,
            target,
            course,
            setup,
            iso_w_s,
            iso_b_t: setup.iso_w_b.inverse() * setup.iso_w_t,
            q0,
            calibration,
        })
    }
}

impl Scene {
    /// What the scene's cell gives an estimator: the nominal model, the workpiece on the
    /// flange, its ICP target, the scanner's beams.
    pub fn cell(&self) -> Cell {
        Cell {
            nominal: self.nominal.clone(),
            flange: self.setup.flange,
            iso_e_o: self.setup.iso_e_o,
            target: self.target.clone(),
            profile_points: self.scenario.scanner.beams,
        }
    }

    /// The thesis's estimator with the scenario's `icp` and `filter` settings.
    pub fn filtering_estimator(&self) -> FilteringEstimator {
        let s = &self.scenario;
        let mut estimator =
            FilteringEstimator::new(self.target.clone(), s.icp, s.filter, s.scanner.beams);
        estimator.set_cost_model(s.estimator.cost);
        estimator
    }

    /// The calibrating estimator with the scenario's `icp` and `estimator` settings, from
    /// the calibration of `[estimator] start_from` if it names one.
    pub fn calibrating_estimator(&self) -> Result<CalibratingEstimator> {
        let s = &self.scenario;
        let start = self.calibration.as_ref();
        let mut estimator =
            CalibratingEstimator::new(&self.cell(), s.icp, s.estimator.calibration, start)?;
        estimator.set_budget(s.estimator.budget(&s.run))?;
        Ok(estimator)
    }
}

impl Scene {
    /// The scenario it was built from.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The controller's model (nominal, with the workpiece as payload).
    pub fn nominal(&self) -> &Model {
        &self.nominal
    }

    /// The plant's model (real: the nominal with the kinematic error when
    /// `[loop] model_error`). Simulation only: no estimator gets it.
    pub fn real(&self) -> &Model {
        &self.real
    }

    /// The workpiece mesh in O, scanned by the scanner and shared with the ICP target.
    pub fn mesh(&self) -> &Arc<Mesh> {
        &self.mesh
    }

    /// The ICP target of the workpiece (shared by the scenes of a [`Workpieces`] cache).
    pub fn target(&self) -> &Arc<Target> {
        &self.target
    }

    /// The course on the workpiece: its path, length, sections and stops.
    pub fn course(&self) -> &Course {
        &self.course
    }

    /// The course's path.
    pub fn path(&self) -> &Path {
        &self.course.path
    }

    /// The trajectory along the course: the scenario's, with the course's stops.
    pub fn trajectory(&self) -> Result<Trajectory> {
        let s = &self.scenario;
        Trajectory::with_stops(s.trajectory, self.path(), &self.course.stops)
            .map_err(SimError::part("the trajectory"))
    }

    /// Simulated duration: the trajectory's end (T_init, the course at its speed, the
    /// stops) and the settle time (s).
    pub fn duration(&self) -> f64 {
        let stops: f64 = self.course.stops.iter().map(|s| s.seconds).sum();
        self.scenario.trajectory.t_end() + stops + self.scenario.run.settle_time
    }

    /// Controller periods of a run: the duration in steps of `loop.controller_dt`.
    pub fn controller_steps(&self) -> usize {
        (self.duration() / self.scenario.run.controller_dt).round() as usize
    }

    /// Profiles a run with estimation takes.
    pub fn scans(&self) -> usize {
        self.controller_steps() / self.scenario.scan_every()
    }

    /// The poses of base and tool in W, the flange frame and the workpiece on it.
    pub fn setup(&self) -> &Setup {
        &self.setup
    }

    /// Pose of S in W.
    pub fn iso_w_s(&self) -> Isometry3<f64> {
        self.iso_w_s
    }

    /// Pose of the tool T in the robot base B.
    pub fn iso_b_t(&self) -> Isometry3<f64> {
        self.iso_b_t
    }

    /// The initial joint configuration (IK onto the path start).
    pub fn q0(&self) -> &[f64] {
        &self.q0
    }

    /// The calibration the calibrating estimator starts from (`[estimator] start_from`).
    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }
}

/// What running an estimator on recorded data needs of a scenario: the nominal model, the
/// workpiece and its ICP target, the poses of base and sensor, the calibration to start
/// from. No real model, no course: nothing is simulated.
pub struct CellModel {
    /// The scenario (its `[estimator]`, `[icp]`, `[scanner]` settings).
    pub scenario: Scenario,
    /// The arm's nominal model.
    pub nominal: Arc<Model>,
    /// The workpiece's ICP target.
    pub target: Arc<Target>,
    /// Base, tool and the workpiece on the flange.
    pub setup: Setup,
    /// Pose of the sensor S in W.
    pub iso_w_s: Isometry3<f64>,
    /// The calibration of `[estimator] start_from`.
    pub calibration: Option<Calibration>,
}

impl CellModel {
    /// The cell of `scenario`.
    pub fn new(scenario: &Scenario) -> Result<Self> {
        scenario.validate()?;
        let nominal = robot::load(scenario)?;
        let calibration = start_calibration(scenario, &nominal)?;
        let (_, target) = Workpieces::new().get(&scenario.workpiece)?;
        let setup = Setup {
            iso_w_b: scenario.poses.base.isometry("poses.base")?,
            iso_w_t: scenario.poses.tool.isometry("poses.tool")?,
            iso_e_o: Isometry3::identity(),
            flange: nominal.tip(),
        };
        Ok(Self {
            scenario: scenario.clone(),
            iso_w_s: scenario.poses.sensor.isometry("poses.sensor")?,
            nominal: Arc::new(nominal),
            target,
            setup,
            calibration,
        })
    }

    /// What the cell gives an estimator.
    pub fn cell(&self) -> Cell {
        Cell {
            nominal: self.nominal.clone(),
            flange: self.setup.flange,
            iso_e_o: self.setup.iso_e_o,
            target: self.target.clone(),
            profile_points: self.scenario.scanner.beams,
        }
    }
}

/// The calibration of `[estimator] start_from` (None if it names none), checked against
/// the arm `nominal`.
fn start_calibration(scenario: &Scenario, nominal: &Model) -> Result<Option<Calibration>> {
    match scenario.estimator.start_from.as_str() {
        "" => Ok(None),
        path => {
            let c = Calibration::load(path)?;
            let p = &scenario.estimator.calibration;
            c.check(
                nominal.nq() + 1,
                identified_compliances(p, nominal, nominal.tip()),
            )?;
            Ok(Some(c))
        }
    }
}
