//! `spoolbench run`: one scenario (case, controller, rate, delay, duration) on the configured
//! bench, printed as the same JSON row as `spoolbench sim --format json`.
//!
//! With `--bench FILE` the bench is that configuration: if its daemon answers on the API
//! address the run goes there; otherwise the daemon (and the emulator, if the file has an
//! `[emulator]` section) are started for the run and stopped after it. Without `--bench`, a
//! private UDP-on-loopback bench with an emulator is started under `--log-dir`.
//!
//! `--faults FILE` (the emulator's `[faults]` schema) and `--mismatch field=factor,...` (true
//! plant = the emulator config's parameters, Table 2 by default, x factor) go to the emulator
//! the run starts, as an emulator config written next to the run's logs; both are validated
//! before anything starts.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context};
use plant_emulator::emulator::EmulatorConfig;
use plant_emulator::faults::FaultPlan;

use daemon::client::ApiClient;
use daemon::orchestrate::{check_bus_load, loopback_bench, start_private, BenchProcesses};
use daemon::{BenchConfig, RunResult, Scenario};

/// Arguments of `spoolbench run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Bench configuration (TOML); default: a private UDP-on-loopback bench with an emulator.
    #[arg(long)]
    pub bench: Option<PathBuf>,
    /// Test case.
    #[arg(long, default_value_t = 3, value_parser = crate::app::case_number())]
    pub case: u8,
    /// Controller.
    #[arg(long, default_value = "C1-pred", ignore_case = true,
          value_parser = crate::app::controller_values(false))]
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
    /// Run name (the MCAP file stem) [default: case, controller, rate, delay, the time and this
    /// process's id].
    #[arg(long)]
    pub name: Option<String>,
    /// Log directory when no `--bench` is given.
    #[arg(long, default_value = "runs")]
    pub log_dir: PathBuf,
    /// Run even if the planned bus load exceeds 50 % of a real bus.
    #[arg(long)]
    pub force: bool,
    /// Fault plan for the emulator the run starts (TOML, the fields of the emulator's
    /// `[faults]`; see docs/faults.md), replacing its config's `[faults]`.
    #[arg(long)]
    pub faults: Option<PathBuf>,
    /// Device profile the daemon drives the valve with (and the emulator the run starts
    /// speaks), replacing the bench's `[device] profile`: spoolbench, cia408 or cia401.
    #[arg(long)]
    pub profile: Option<can_protocol::profile::Profile>,
    /// Plant mismatch of the emulator the run starts: `field=factor,...` over `ValveParams`
    /// fields (true plant = its config's parameters, Table 2 by default, x factor).
    #[arg(long)]
    pub mismatch: Option<String>,
    /// One axis of the valve (repeat per axis, e.g. `--axis hp --axis lp:controller=C1,case=1`):
    /// its name (the bench's `[[axes]]`), controller and case, defaulting to `--controller` and
    /// `--case`; none: one axis.
    #[arg(long = "axis", value_parser = crate::axis_flag::parse_axis)]
    pub axes: Vec<daemon::scenario::ScenarioAxis>,
}

/// Reads and validates a `--faults` file with the emulator's own loader; errors name the file.
fn load_faults(path: &Path) -> anyhow::Result<FaultPlan> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--faults: cannot read fault plan {}", path.display()))?;
    FaultPlan::parse(&text, path).map_err(|e| match e {
        // the parse error names the file already; a range error names only the field
        e @ plant_emulator::faults::FaultPlanError::Parse { .. } => {
            anyhow::anyhow!("--faults: {e}")
        }
        e => anyhow::anyhow!("--faults: fault plan {}: {e}", path.display()),
    })
}

/// Gives the bench's emulator `faults` and/or `mismatch`: its config (or the defaults) with
/// them applied, validated, and written to `<log_dir>/<tag>-emulator.toml`.
fn configure_emulator(
    cfg: &mut BenchConfig,
    tag: &str,
    faults: Option<FaultPlan>,
    mismatch: Option<&std::collections::BTreeMap<String, f64>>,
) -> anyhow::Result<()> {
    let log_dir = cfg.log_dir.clone();
    let axes = cfg.axis_count();
    let Some(emu) = cfg.emulator.as_mut() else {
        bail!(
            "--faults/--mismatch need a bench that starts the plant emulator (an [emulator] \
             section, or no --bench)"
        );
    };
    let mut ec = match &emu.config {
        Some(p) => EmulatorConfig::read(p)?,
        None => EmulatorConfig::default(),
    };
    // the emulator gets the bench's axis count anyway (`--axes`): a fault on axis 1 is valid
    if axes > 1 {
        ec.axes = axes;
    }
    // and the profile the daemon drives (`--profile`, `--node-id`, as orchestrate passes
    // them): a CANopen device's faults are checked against a CANopen device
    if cfg.device.profile.is_canopen() {
        ec.device.profile = cfg.device.profile;
        ec.device.node_id = cfg.device.node_id;
    }
    if let Some(f) = faults {
        ec.faults = f;
    }
    if let Some(m) = mismatch {
        ec.plant.params = crate::testplan::apply_mismatch(ec.plant.params, m)
            .map_err(|e| anyhow::anyhow!("--mismatch: {e}"))?;
    }
    let path = log_dir.join(format!("{tag}-emulator.toml"));
    ec.validate(&path)?;
    std::fs::create_dir_all(&log_dir)
        .with_context(|| format!("cannot create {}", log_dir.display()))?;
    std::fs::write(&path, toml::to_string_pretty(&ec)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    emu.config = Some(std::path::absolute(&path)?);
    Ok(())
}

/// Where a run goes: the bench of a `--bench` file, or a private loopback bench of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchSource {
    /// `--bench FILE`: its daemon if one answers, else its processes, started for the run.
    File,
    /// No `--bench`: a private bench on free loopback ports, started again on new ones if a
    /// port was taken meanwhile.
    Private,
}

/// Runs one scenario on `cfg`, starting the bench's processes unless its daemon is already up.
/// `own_emulator`: refuse a daemon that is already running (its emulator would not have the
/// run's faults or mismatch).
pub fn run_on_bench(
    cfg: &mut BenchConfig,
    source: BenchSource,
    tag: &str,
    scenario: &Scenario,
    own_emulator: bool,
) -> anyhow::Result<(RunResult, Option<serde_json::Value>)> {
    if source == BenchSource::File {
        let existing = ApiClient::new(cfg.api);
        if existing.status().is_ok() {
            if own_emulator {
                bail!(
                    "a daemon already runs at http://{}: --faults/--mismatch need a bench this \
                     run starts (its emulator gets them)",
                    cfg.api
                );
            }
            eprintln!("using the daemon already running at http://{}", cfg.api);
            let r = existing.run(scenario, Duration::from_secs(60))?;
            return Ok((r, None));
        }
    }
    let (rate, delay) = (scenario.rate_hz, scenario.delay_periods);
    let mut bench = match source {
        BenchSource::File => BenchProcesses::start(cfg, tag, rate, delay)?,
        BenchSource::Private => start_private(cfg, tag, rate, delay, None)?,
    };
    let r = bench.run(scenario, Duration::from_secs(60));
    let emu = bench.stop();
    Ok((r?, emu))
}

/// A bench's `[[axes]]` for `axes` in their order (slot i for the i-th), named as asked or
/// `axis<i>` (the scenario's default name).
pub fn bench_axes(
    axes: &[daemon::scenario::ScenarioAxis],
) -> Vec<daemon::axes_settings::BenchAxis> {
    axes.iter()
        .enumerate()
        .map(|(slot, a)| daemon::axes_settings::BenchAxis {
            name: a.name.clone().unwrap_or_else(|| format!("axis{slot}")),
            slot,
        })
        .collect()
}

/// The run's name when `--name` is not given: the scenario, the time and this process's id, so
/// that runs started in the same second into one log directory never share a log.
pub fn default_run_name(sc: &Scenario, now_unix_s: u64, pid: u32) -> String {
    format!(
        "case{}-{}-{}hz-d{}-{now_unix_s}-{pid}",
        sc.case, sc.controller, sc.rate_hz, sc.delay_periods
    )
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let pid = std::process::id();
    // bad faults or mismatch fail here, before any process starts
    let faults = args.faults.as_deref().map(load_faults).transpose()?;
    let mismatch = args
        .mismatch
        .as_deref()
        .map(crate::testplan::parse_mismatch)
        .transpose()
        .map_err(|e| anyhow::anyhow!("--mismatch: {e}"))?;
    let (mut cfg, source) = match &args.bench {
        Some(p) => (BenchConfig::load(p)?.0, BenchSource::File),
        None => (
            loopback_bench(&format!("run-{pid}"), &args.log_dir)?,
            BenchSource::Private,
        ),
    };
    if matches!(source, BenchSource::Private) && args.axes.len() > 1 {
        // the bench this run starts has the axes the run asks for, in the order given
        cfg.axes = bench_axes(&args.axes);
    }
    if let Some(p) = args.profile {
        cfg.device.profile = p;
        cfg.device
            .validate()
            .map_err(|e| anyhow::anyhow!("--profile {p}: {e}"))?;
    }
    // the bench's own files (config, daemon and emulator logs) are claimed under this tag, or
    // under `<tag>-2`, ... when taken (`BenchProcesses::start`)
    let tag = format!("run-{now_s}-{pid}");
    let own_emulator = faults.is_some() || mismatch.is_some();
    if own_emulator {
        configure_emulator(&mut cfg, &tag, faults, mismatch.as_ref())?;
    }
    check_bus_load(
        &cfg.transport,
        &cfg.device,
        cfg.axis_count(),
        args.rate,
        args.force,
    )?;
    let mut scenario = Scenario {
        case: args.case,
        controller: args.controller.clone(),
        rate_hz: args.rate,
        delay_periods: args.delay,
        duration_s: args.duration,
        name: args.name.clone(),
        stimulus: None,
        axes: args.axes.clone(),
    };
    if let Some(first) = args.axes.first() {
        // the run is labelled with its first axis (the daemon does the same, in slot order)
        scenario.controller = first.controller.clone().unwrap_or(scenario.controller);
        scenario.case = first.case.unwrap_or(scenario.case);
    }
    if scenario.name.is_none() {
        scenario.name = Some(default_run_name(&scenario, now_s, pid));
    }
    // fail early, before any process starts, on a bad scenario
    scenario.validate(now_s)?;
    let (result, emu) =
        run_on_bench(&mut cfg, source, &tag, &scenario, own_emulator).context("spoolbench run")?;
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
