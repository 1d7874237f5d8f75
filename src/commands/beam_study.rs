//! `scanservo beam-study`.

use std::path::PathBuf;

use clap::Args;
use scanservo::sim::Scenario;

use crate::console::write_json;

/// The arguments of `scanservo beam-study`.
#[derive(Args)]
pub(crate) struct BeamStudyArgs {
    /// Output directory for beam_study.json.
    #[arg(long, default_value = "out")]
    pub(crate) out: PathBuf,
    /// Preset the runs start from.
    #[arg(long, default_value = "estimation")]
    pub(crate) preset: String,
}

/// Runs `scanservo beam-study`.
pub(crate) fn run(args: BeamStudyArgs) -> anyhow::Result<()> {
    let BeamStudyArgs { out, preset } = args;
    let base = Scenario::preset(&preset)?;
    eprintln!(
        "beam study (thesis §5.6): four closed-loop runs of preset `{preset}` in parallel ..."
    );
    let rows = scanservo::sim::beam_study(&base, &[640, 320, 160, 80])?;
    println!(
        "{:>6} {:>8} {:>11} {:>10} {:>10} {:>14} {:>14}",
        "beams", "points", "latency ms", "iterations", "rejected", "max est. mm", "max est. deg"
    );
    for r in &rows {
        println!(
            "{:>6} {:>8.0} {:>11.3} {:>10.2} {:>6}/{:<3} {:>14.3} {:>14.3}",
            r.beams,
            r.mean_points,
            r.mean_latency_ms,
            r.mean_iterations,
            r.rejections,
            r.runs,
            r.max_pose_estimation_error_mm,
            r.max_pose_estimation_error_deg
        );
    }
    let path = write_json(&out, "beam_study.json", &rows)?;
    eprintln!("written {}", path.display());
    Ok(())
}
