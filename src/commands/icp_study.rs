//! `scanservo icp-study`.

use std::path::PathBuf;

use clap::Args;

use crate::console::write_json;

/// The arguments of `scanservo icp-study`.
#[derive(Args)]
pub(crate) struct IcpStudyArgs {
    /// Output directory for icp_study.json.
    #[arg(long, default_value = "out")]
    pub(crate) out: PathBuf,
    /// Triangles of the generated workpiece.
    #[arg(long, default_value_t = 100_000)]
    pub(crate) triangles: usize,
}

/// Runs `scanservo icp-study`.
pub(crate) fn run(args: IcpStudyArgs) -> anyhow::Result<()> {
    let IcpStudyArgs { out, triangles } = args;
    let mut config = scanservo::sim::IcpStudyConfig::default();
    config.workpiece.triangles = triangles;
    eprintln!(
        "ICP study (thesis §3.4): {} sensor poses, workpiece with ~{} triangles ...",
        config.poses, triangles
    );
    let study = scanservo::sim::icp_study(&config)?;
    print!("{}", study.table());
    let path = write_json(&out, "icp_study.json", &study)?;
    eprintln!("written {}", path.display());
    Ok(())
}
