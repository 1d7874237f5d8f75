//! `scanservo placement-study`.

use std::path::PathBuf;

use clap::Args;

use crate::console::{ctrl_c_flag, default_jobs};
use crate::placement;

/// The arguments of `scanservo placement-study`.
#[derive(Args)]
pub(crate) struct PlacementStudyArgs {
    /// Output directory: placement.json, closed_loop.toml, closed_loop/, placement.png.
    #[arg(long, default_value = "out/placement")]
    pub(crate) out: PathBuf,
    /// Poses drawn.
    #[arg(long, default_value_t = 600)]
    pub(crate) candidates: usize,
    /// The best poses whose closed loop runs (besides A.1's).
    #[arg(long, default_value_t = 5)]
    pub(crate) closed_loop: usize,
    /// Random model errors per pose in the closed loop.
    #[arg(long, default_value_t = 5)]
    pub(crate) scenarios: usize,
    /// Seed of the poses and the model errors.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Closed-loop runs at a time (default: the machine's cores).
    #[arg(short, long)]
    pub(crate) jobs: Option<usize>,
}

/// Runs `scanservo placement-study`.
pub(crate) fn run(args: PlacementStudyArgs) -> anyhow::Result<()> {
    let PlacementStudyArgs {
        out,
        candidates,
        closed_loop,
        scenarios,
        seed,
        jobs,
    } = args;
    let config = scanservo::sim::PlacementConfig {
        candidates,
        closed_loop,
        seed,
        ..Default::default()
    };
    let interrupted = ctrl_c_flag()?;
    placement::run(&config, scenarios, &out, default_jobs(jobs), &interrupted)?;
    Ok(())
}
