//! The scanservo simulation layer: the [`Scenario`] (TOML), the closed loop of Fig. 5.1
//! ([`Scene`], [`simulate`]) with its metrics (§5.1.3) and the thesis's studies
//! ([`icp_study`]: §3.4, Tables 3.4 and 3.5).
#![warn(missing_docs)]

mod error;
mod mcap_out;
mod plot;
mod scenario;
mod sim;
pub mod study;

pub use error::{Result, SimError};
pub use scenario::{LoopConfig, PathConfig, PoseConfig, PosesConfig, RobotConfig, Scenario, WorkpieceConfig, PRESETS};
pub use mcap_out::{base64, McapRecorder, Transform};
pub use plot::{write_errors_plot, PLOT_SIZE};
pub use sim::{simulate, simulate_with, IcpRecord, Recording, RunResult, Scene, Summary};
pub use study::{beam_study, icp_study, sensor_poses, BeamStudyRow, IcpStudy, IcpStudyConfig, IcpStudyRow};
