//! `scanservo estimator-study`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::console::write_json;

/// The arguments of `scanservo estimator-study`.
#[derive(Args)]
pub(crate) struct EstimatorStudyArgs {
    /// Output directory for estimator_study.json.
    #[arg(long, default_value = "out")]
    pub(crate) out: PathBuf,
    /// Scenarios with model errors drawn at random (±2 mm, ±1 deg per joint).
    #[arg(long, default_value_t = 3)]
    pub(crate) draws: usize,
    /// Seed of the draws.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Course length (m) instead of the thesis's 0.1 (0.02 for a quick look).
    #[arg(long)]
    pub(crate) length: Option<f64>,
}

/// Runs `scanservo estimator-study`.
pub(crate) fn run(args: EstimatorStudyArgs) -> anyhow::Result<()> {
    let EstimatorStudyArgs {
        out,
        draws,
        seed,
        length,
    } = args;
    let config = scanservo::sim::EstimatorStudyConfig {
        random_draws: draws,
        seed,
        course_length: length,
    };
    let runs = scanservo::sim::ESTIMATORS.len() * (4 + draws);
    eprintln!("estimator study: {runs} closed-loop runs in parallel ...");
    let started = Instant::now();
    let rows = scanservo::sim::estimator_study(&config, |done, total| {
        eprint!(
            "\r  {done}/{total} runs, {:.0} s",
            started.elapsed().as_secs_f64()
        );
    })?;
    eprintln!();
    print!("{}", scanservo::sim::estimator_study_table(&rows));
    let path = write_json(&out, "estimator_study.json", &rows)?;
    eprintln!("written {}", path.display());
    Ok(())
}
