//! The scanservo simulation layer: the [`Scenario`] (TOML), the closed loop of Fig. 5.1
//! ([`Scene`], [`simulate`]) with its metrics (§5.1.3) and the thesis's studies
//! ([`icp_study`]: §3.4, Tables 3.4 and 3.5) and the estimator comparison
//! ([`estimator_study`]).
#![warn(missing_docs)]

mod closed_loop;
mod elastic;
mod error;
mod estimator_study;
mod evaluation;
mod faults;
mod foxglove_msgs;
mod foxglove_out;
mod loop_config;
mod metrics;
mod placement;
mod plant;
mod plot;
mod recorder;
mod replay;
mod ros2_out;
mod scenario;
mod scene;
mod scheduler;
mod sim;
pub mod study;
mod summary;
mod sweep;
mod visuals;

pub use elastic::{ElasticConfig, ElasticJoints, ProcessForceConfig};
pub use error::{Result, SimError};
pub use estimator_study::{
    ESTIMATORS, EstimatorStudyConfig, EstimatorStudyRow, estimator_study, estimator_study_table,
    study_scenarios,
};
pub use faults::{
    DropoutConfig, DropoutReport, Event, EventKind, FaultReport, FaultsConfig, LossReport,
    OcclusionConfig, OutlierConfig, PoseError, SLIP_RECOVERY, SlipConfig, SlipReport, TimingConfig,
};
pub use foxglove_out::{ELLIPSOID_MAGNIFICATION, FoxgloveRecorder, LiveOptions};
pub use metrics::Errors;
pub use placement::{Candidate, PlacementConfig, PlacementSearch, placement_search};
pub use plant::{Plant, Sensed};
pub use plot::{
    DistributionPanel, PLOT_SIZE, PlacedPose, write_course_plot, write_distribution_plot,
    write_errors_plot, write_placement_plot,
};
pub use recorder::{JointReading, Recorder, Recorders, Recording, Sample};
pub use replay::{FrameCheck, ReplayResult, ReplaySummary, ReplayTopics, replay};
pub use ros2_out::{Ros2BagRecorder, write_estimates};
pub use scenario::{
    CourseKind, EstimatorConfig, EstimatorKind, HeadingRule, LoopConfig, MAX_IN_FLIGHT, PRESETS,
    PathConfig, PoseConfig, PosesConfig, RobotConfig, Scenario, WorkpieceConfig,
};
pub use scene::{CellModel, Course, Scene, Section, Workpieces};
pub use sim::{RunResult, run, run_halves, simulate, simulate_with};
pub use study::{
    BeamStudyRow, IcpStudy, IcpStudyConfig, IcpStudyRow, beam_study, icp_study, sensor_poses,
};
pub use summary::{
    CalibrationReport, ComputeReport, ModeCompute, SectionSummary, StopReport, Summary,
};
pub use sweep::{MACHINE_DEPENDENT, SweepRow, SweepSpec, sweep_run};
