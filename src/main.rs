//! The `scanservo` command line.

use anyhow::Context;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "scanservo", version, about = "Absolutely accurate path following with a 2D laser line scanner and model-based ICP")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// The ICP comparison of thesis §3.4 (Tables 3.4 and 3.5); the default command.
    IcpStudy {
        /// Write the results as JSON to this file.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
        /// Triangles of the generated workpiece.
        #[arg(long, default_value_t = 100_000)]
        triangles: usize,
    },
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command.unwrap_or(Command::IcpStudy { json: None, triangles: 100_000 }) {
        Command::IcpStudy { json, triangles } => {
            let mut config = scanservo::sim::IcpStudyConfig::default();
            config.workpiece.triangles = triangles;
            eprintln!("ICP study (thesis §3.4): {} sensor poses, workpiece with ~{} triangles ...", config.poses, triangles);
            let study = scanservo::sim::icp_study(&config).map_err(anyhow::Error::msg)?;
            print!("{}", study.table());
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_string_pretty(&study)?).with_context(|| format!("writing {}", path.display()))?;
                eprintln!("written {}", path.display());
            }
        }
    }
    Ok(())
}
