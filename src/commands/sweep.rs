//! `scanservo sweep`: many runs of one scenario (docs/sweeps.md), or one run's scenario.

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use anyhow::Context;
use clap::Args;

use crate::console::{ctrl_c_flag, default_jobs};
use crate::sweep;

/// The arguments of `scanservo sweep`.
#[derive(Args)]
pub(crate) struct SweepArgs {
    /// The sweep spec (TOML; examples/sweep.toml).
    pub(crate) spec: PathBuf,
    /// Output directory: rows/, results.parquet, distribution.png.
    #[arg(long, default_value = "out/sweep")]
    pub(crate) out: PathBuf,
    /// Runs at a time (default: the machine's cores).
    #[arg(short, long)]
    pub(crate) jobs: Option<usize>,
    /// No progress line and no table.
    #[arg(long)]
    pub(crate) quiet: bool,
    /// Print run INDEX's whole scenario as TOML instead (rerun it with `scanservo run
    /// --config`) and run nothing.
    #[arg(long, value_name = "INDEX")]
    pub(crate) scenario: Option<usize>,
}

/// Runs the sweep of `args`, or prints the scenario of its run `--scenario`.
pub(crate) fn run(args: SweepArgs) -> anyhow::Result<()> {
    let SweepArgs {
        spec,
        out,
        jobs,
        quiet,
        scenario,
    } = args;
    if let Some(index) = scenario {
        let sweep = scanservo::sim::SweepSpec::load(&spec)
            .with_context(|| format!("in {}", spec.display()))?;
        print!("{}", sweep.scenario(index)?.to_toml());
        return Ok(());
    }
    let options = sweep::Options {
        spec,
        out,
        jobs: default_jobs(jobs),
        quiet,
    };
    let interrupted = ctrl_c_flag()?;
    if let Err(e) = sweep::run(&options, &interrupted) {
        if interrupted.load(Ordering::Relaxed) {
            eprintln!("scanservo: {e:#}");
            std::process::exit(130);
        }
        return Err(e);
    }
    Ok(())
}
