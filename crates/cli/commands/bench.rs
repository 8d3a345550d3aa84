//! `curbfuse bench` (not implemented yet).

/// Arguments of `curbfuse bench`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run the command.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`curbfuse bench` is not implemented yet")
}
