//! `spoolbench sim`.

/// Arguments of `spoolbench sim`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `spoolbench sim`.
pub fn run(_args: Args) -> anyhow::Result<std::process::ExitCode> {
    anyhow::bail!("not implemented yet")
}
