//! `spoolbench can`.

/// Arguments of `spoolbench can`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `spoolbench can`.
pub fn run(_args: Args) -> anyhow::Result<std::process::ExitCode> {
    anyhow::bail!("not implemented yet")
}
