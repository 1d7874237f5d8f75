//! The `scanservo` command line: `cargo run --release` runs the thesis's scenario
//! (`scanservo run`, preset `estimation`, §5.3).

use clap::{Parser, Subcommand};

mod commands;
mod console;
mod placement;
mod sweep;

#[derive(Parser)]
#[command(
    name = "scanservo",
    version,
    about = "Absolutely accurate path following with a 2D laser line scanner and model-based ICP"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run the closed loop (the default command).
    Run(commands::run::RunArgs),
    /// Many runs of one scenario with keys on a grid or drawn at random (docs/sweeps.md):
    /// a row per run in DIR/results.parquet; the same command resumes a stopped sweep.
    Sweep(commands::sweep::SweepArgs),
    /// The sensor-placement study (thesis §6, docs/sweeps.md): scanner poses drawn in the
    /// feasible region, rated by their worst observability along the course; then the
    /// closed loop of the best and of Appendix A.1's pose, as a sweep.
    PlacementStudy(commands::placement_study::PlacementStudyArgs),
    /// Print the full default scenario as TOML (of a preset).
    Config(commands::config::ConfigArgs),
    /// Thesis §5.6 / Table 5.2: the closed loop with 640, 320, 160 and 80 beams.
    BeamStudy(commands::beam_study::BeamStudyArgs),
    /// Every estimator on the scenarios of docs/estimation.md (the thesis's, noise only, 5x
    /// speed, the geodesic mesh, random model errors): max and RMS total error, time to
    /// lock, rejections, compute time per profile.
    EstimatorStudy(commands::estimator_study::EstimatorStudyArgs),
    /// The ICP comparison of thesis §3.4 (Tables 3.4 and 3.5).
    IcpStudy(commands::icp_study::IcpStudyArgs),
    /// An estimator on a recorded ROS 2 bag (docs/ros2.md): its profiles and joint states,
    /// the cell from --config; nothing simulated.
    Replay(commands::replay::ReplayArgs),
}

/// An error as the user reads it: what failed, then each cause on its own line, without
/// the backtrace that `anyhow` appends when `RUST_BACKTRACE` is set (a panic still has it).
fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let command = cli
        .command
        .unwrap_or_else(|| Command::Run(commands::run::RunArgs::defaults()));
    match command {
        Command::Run(args) => commands::run::run(args),
        Command::Sweep(args) => commands::sweep::run(args),
        Command::PlacementStudy(args) => commands::placement_study::run(args),
        Command::Config(args) => commands::config::run(args),
        Command::BeamStudy(args) => commands::beam_study::run(args),
        Command::EstimatorStudy(args) => commands::estimator_study::run(args),
        Command::IcpStudy(args) => commands::icp_study::run(args),
        Command::Replay(args) => commands::replay::run(args),
    }
}
