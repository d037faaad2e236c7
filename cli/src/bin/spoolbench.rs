//! The `spoolbench` command line: offline simulation, bus tools, bench runs and reports.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "spoolbench",
    version,
    about = "HIL test bench for dual-spool electro-hydraulic valves"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Offline closed-loop simulation of the paper's four cases, faster than real time.
    Sim(cli::sim::Args),
    /// CAN bus tools (bus-load budget, ...).
    Can(cli::can::Args),
    /// Report on a run log: metrics recomputed from the MCAP alone, frame statistics, summary.
    Report(cli::report::Args),
    /// Run a test plan (TOML): a verdict per step with its numbers, JUnit XML, exit 1 on a failure.
    Test(cli::test::Args),
    /// Run one scenario on the bench (emulator, daemon, core) and print the sim-shaped JSON row.
    Run(cli::run::Args),
    /// The one command: emulator + daemon + core, case 3 with every controller, bench beside offline.
    Demo(cli::demo::Args),
    /// Talk to a running daemon: status, stop, rearm (re-enable after a latched safe state).
    Ctl(cli::ctl::Args),
    /// Data-sheet tests of a controller: step and frequency response, hysteresis, threshold.
    Characterise(cli::characterise::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(args) => cli::sim::run(args),
        Command::Can(args) => cli::can::run(args),
        Command::Report(args) => cli::report::run(args),
        Command::Test(args) => cli::test::run(args),
        Command::Run(args) => cli::run::run(args),
        Command::Demo(args) => cli::demo::run(args),
        Command::Ctl(args) => cli::ctl::run(args),
        Command::Characterise(args) => cli::characterise::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("spoolbench: error: {err:#}");
            std::process::ExitCode::from(2)
        }
    }
}
