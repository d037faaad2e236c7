//! The `spoolbench` command line itself: its subcommands, and how the process ends (exit codes,
//! a closed stdout). The binary is `main` and nothing else, so that tests can inspect every flag.

use clap::{Parser, Subcommand};
use controllers::ControllerKind;
use reference::Case;

#[derive(Parser, Debug)]
#[command(
    name = "spoolbench",
    version,
    about = "HIL test bench for dual-spool electro-hydraulic valves"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Offline closed-loop simulation of the paper's four cases, faster than real time.
    Sim(Box<crate::sim::Args>),
    /// CAN bus tools: bus-load budget per profile, DBC, dump, CANopen scan and SDO.
    Can(crate::can::Args),
    /// Report on a run log: metrics recomputed from the MCAP alone, frame statistics, summary.
    Report(crate::report::Args),
    /// Run a test plan (TOML): a verdict per step with its numbers, JUnit XML, exit 1 on a failure.
    Test(crate::test::Args),
    /// Run one scenario on the bench (emulator, daemon, core) and print the sim-shaped JSON row.
    Run(crate::run::Args),
    /// The one command: emulator + daemon + core, case 3 with every controller, bench beside offline.
    Demo(crate::demo::Args),
    /// Talk to a running daemon: status, stop, rearm (re-enable after a latched safe state).
    Ctl(crate::ctl::Args),
    /// Data-sheet tests of a controller: step and frequency response, hysteresis, threshold.
    Characterise(crate::characterise::Args),
    /// Replay a run's controller from its MCAP alone: every logged pilot command bit for bit.
    Replay(crate::replay::Args),
}

/// Restores the default action of SIGPIPE (the Rust runtime ignores it): a write to a closed
/// pipe (`spoolbench sim | head`) then ends the process as it ends `cat` or `grep`, silently
/// with the signal, instead of a panic on every `println!`. Sockets are unaffected (std sends
/// with MSG_NOSIGNAL), and the bench processes a command started get SIGTERM when it dies
/// (`daemon::orchestrate`), so none is left behind.
pub fn restore_sigpipe() {
    // SAFETY: setting a signal's disposition to its default, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// The whole program: parse, run the subcommand, map an error to exit status 2.
pub fn main() -> std::process::ExitCode {
    restore_sigpipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(args) => crate::sim::run(*args),
        Command::Can(args) => crate::can::run(args),
        Command::Report(args) => crate::report::run(args),
        Command::Test(args) => crate::test::run(args),
        Command::Run(args) => crate::run::run(args),
        Command::Demo(args) => crate::demo::run(args),
        Command::Ctl(args) => crate::ctl::run(args),
        Command::Characterise(args) => crate::characterise::run(args),
        Command::Replay(args) => crate::replay::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("spoolbench: error: {}", daemon::error_chain(&err));
            std::process::ExitCode::from(2)
        }
    }
}

/// The values of a `--controller` flag, from [`ControllerKind::ALL`] (and `all` if
/// `with_all`): clap checks them and lists them in the flag's help, so the help names exactly
/// what the code accepts.
pub fn controller_values(with_all: bool) -> clap::builder::PossibleValuesParser {
    let mut names: Vec<&'static str> = ControllerKind::ALL.iter().map(|k| k.name()).collect();
    if with_all {
        names.push("all");
    }
    clap::builder::PossibleValuesParser::new(names)
}

/// The values of a `--case` flag, from [`Case::ALL`] (and `all` if `with_all`).
pub fn case_values(with_all: bool) -> clap::builder::PossibleValuesParser {
    let mut values: Vec<clap::builder::PossibleValue> = Case::ALL
        .iter()
        // clap keeps value names as `&'static str`: four short strings, made once per process
        .map(|c| clap::builder::PossibleValue::new(&*c.number().to_string().leak()))
        .collect();
    if with_all {
        values.push(clap::builder::PossibleValue::new("all"));
    }
    clap::builder::PossibleValuesParser::new(values)
}

/// A single `--case` as its number (`spoolbench run`), checked against [`Case::ALL`].
pub fn case_number() -> impl clap::builder::TypedValueParser<Value = u8> {
    use clap::builder::TypedValueParser as _;
    case_values(false).try_map(|s| s.parse::<u8>())
}
