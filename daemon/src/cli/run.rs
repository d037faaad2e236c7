//! `spoolbench run`: one scenario (case, controller, rate, delay, duration) on the configured
//! bench, printed as the same JSON row as `spoolbench sim --format json`.
//!
//! With `--bench FILE` the bench is that configuration: if its daemon answers on the API
//! address the run goes there; otherwise the daemon (and the emulator, if the file has an
//! `[emulator]` section) are started for the run and stopped after it. Without `--bench`, a
//! private UDP-on-loopback bench with an emulator is started under `--log-dir`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;

use crate::bench::client::ApiClient;
use crate::bench::orchestrate::{check_bus_load, loopback_bench, BenchProcesses};
use crate::bench::{BenchConfig, RunResult, Scenario};

/// Arguments of `spoolbench run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Bench configuration (TOML); default: a private UDP-on-loopback bench with an emulator.
    #[arg(long)]
    pub bench: Option<PathBuf>,
    /// Test case 1-4.
    #[arg(long, default_value_t = 3)]
    pub case: u8,
    /// Controller: C1, C2, C3, C1-pred.
    #[arg(long, default_value = "C1-pred")]
    pub controller: String,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Actuation delay, periods in [0, 1].
    #[arg(long, default_value_t = 1.0)]
    pub delay: f64,
    /// Run length, s [default: the case's].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Run name (the MCAP file stem).
    #[arg(long)]
    pub name: Option<String>,
    /// Log directory when no `--bench` is given.
    #[arg(long, default_value = "runs")]
    pub log_dir: PathBuf,
    /// Run even if the planned bus load exceeds 50 % of a real bus.
    #[arg(long)]
    pub force: bool,
}

/// Runs one scenario on `cfg`, starting the bench's processes unless its daemon is already up.
pub fn run_on_bench(
    cfg: &BenchConfig,
    tag: &str,
    scenario: &Scenario,
) -> anyhow::Result<(RunResult, Option<serde_json::Value>)> {
    let existing = ApiClient::new(cfg.api);
    if existing.status().is_ok() {
        eprintln!("using the daemon already running at http://{}", cfg.api);
        let r = existing.run(scenario, Duration::from_secs(60))?;
        return Ok((r, None));
    }
    let bench = BenchProcesses::start(cfg, tag, scenario.rate_hz, scenario.delay_periods)?;
    let r = bench.api.run(scenario, Duration::from_secs(60));
    let emu = bench.stop();
    Ok((r?, emu))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let cfg = match &args.bench {
        Some(p) => BenchConfig::load(p)?.0,
        None => loopback_bench(&format!("run-{}", std::process::id()), &args.log_dir)?,
    };
    check_bus_load(&cfg.transport, args.rate, args.force)?;
    let scenario = Scenario {
        case: args.case,
        controller: args.controller.clone(),
        rate_hz: args.rate,
        delay_periods: args.delay,
        duration_s: args.duration,
        name: args.name.clone(),
    };
    // fail early, before any process starts, on a bad scenario
    scenario.validate(now_s)?;
    let (result, emu) =
        run_on_bench(&cfg, &format!("run-{now_s}"), &scenario).context("spoolbench run")?;
    println!("{}", serde_json::to_string_pretty(&[&result.summary])?);
    eprintln!(
        "run {}: {} (verdict {}), {} of {} cycles logged, {} late feedback, {} missed, {} overruns; log: {}",
        result.name,
        result.end_reason,
        result.verdict,
        result.cycles_logged,
        result.cycles_expected,
        result.late_feedback,
        result.missed_feedback,
        result.overruns,
        result.mcap.display()
    );
    if let Some(e) = emu {
        eprintln!("emulator: {e}");
    }
    Ok(match result.verdict.as_str() {
        "pass" | "inconclusive" => ExitCode::SUCCESS,
        _ => ExitCode::from(1),
    })
}
