//! One module per subcommand: its arguments and what it does.

pub(crate) mod beam_study;
pub(crate) mod config;
pub(crate) mod estimator_study;
pub(crate) mod icp_study;
pub(crate) mod placement_study;
pub(crate) mod replay;
pub(crate) mod run;
pub(crate) mod sweep;
