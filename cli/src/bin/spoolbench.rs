//! The `spoolbench` command line: offline simulation, bus tools, bench runs and reports.

fn main() -> std::process::ExitCode {
    cli::app::main()
}
