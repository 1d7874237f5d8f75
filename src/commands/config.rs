//! `scanservo config`.

use clap::Args;
use scanservo::sim::Scenario;

/// The arguments of `scanservo config`.
#[derive(Args)]
pub(crate) struct ConfigArgs {
    /// Preset.
    #[arg(long, default_value = "estimation")]
    pub(crate) preset: String,
}

/// Prints the preset's whole scenario as TOML.
pub(crate) fn run(args: ConfigArgs) -> anyhow::Result<()> {
    print!("{}", Scenario::preset(&args.preset)?.to_toml());
    Ok(())
}
