//! `spoolbench demo`: the README's one command. Starts the plant emulator, the daemon and (per
//! run) the core as separate processes on the best transport present (vcan0 if it exists, else
//! UDP on loopback), runs case 3 with C1, C2, C3 and the variants C1-pred and C1-qs, and prints the bench's numbers
//! beside the offline simulation's for the same case, rate and delay, with the MCAP paths.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use analysis::RunSummary;
use anyhow::Context;
use controllers::ControllerKind;
use reference::Case;
use sim::{self, SimConfig};

use can_protocol::profile::{DeviceProfile, Profile};
use daemon::config::EmulatorSettings;
use daemon::orchestrate::{
    check_bus_load, create_unique_dir, loopback_bench, start_private, BenchProcesses,
};
use daemon::{RunResult, Scenario};

/// The controllers the demo runs, in order: the paper's three, then our variants.
pub const DEMO_CONTROLLERS: [ControllerKind; 5] = ControllerKind::ALL;

/// Arguments of `spoolbench demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Control rate, Hz. 2 kHz with one period of delay: the offline study finds every
    /// controller stable on case 3 there (`spoolbench sim --case 3 --rate 2000 --delay 1`).
    #[arg(long, default_value_t = 2000.0)]
    pub rate: f64,
    /// Actuation delay, periods.
    #[arg(long, default_value_t = 1.0)]
    pub delay: f64,
    /// Seconds per controller.
    #[arg(long, default_value_t = 5.0)]
    pub duration: f64,
    /// Where the run logs go [default: runs/demo-<unix time>, a directory of its own].
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
    /// Use UDP on loopback even if vcan0 exists.
    #[arg(long)]
    pub udp: bool,
    /// Run even if the planned bus load exceeds 50 % of a real bus.
    #[arg(long)]
    pub force: bool,
    /// Device profile: spoolbench (our frames) or cia408 (the daemon as CANopen master of
    /// the emulator's CiA 408 valve; delta = T, so `--delay 1`), compared with
    /// `sim --profile` of the same.
    #[arg(long, default_value = "spoolbench")]
    pub profile: Profile,
}

/// The SocketCAN interface the demo prefers, when the kernel has it.
const VCAN: &str = "vcan0";

fn vcan_present() -> bool {
    Path::new("/sys/class/net").join(VCAN).exists()
}

fn offline(
    case: Case,
    kind: ControllerKind,
    rate_hz: f64,
    delay: f64,
    duration_s: f64,
    device: DeviceProfile,
) -> anyhow::Result<RunSummary> {
    let cfg = SimConfig {
        case,
        controller: kind,
        rate_hz,
        delay_periods: delay,
        duration_s: Some(duration_s),
        device,
        ..SimConfig::default()
    };
    let out = sim::run(&cfg, 0).map_err(|e| anyhow::anyhow!("offline {kind}: {e}"))?;
    Ok(RunSummary::new(
        case.number(),
        kind.name(),
        rate_hz,
        delay,
        &out.metrics,
    ))
}

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{x:8.3}")
    } else {
        format!("{:>8}", "-")
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // a directory of its own: two demos started in the same second never share one
    let log_dir = match &args.log_dir {
        Some(d) => d.clone(),
        None => create_unique_dir(&PathBuf::from(format!("runs/demo-{now_s}")))?,
    };
    let mut cfg = loopback_bench(&format!("demo-{}", std::process::id()), &log_dir)?;
    let transport_note = if !args.udp && vcan_present() {
        cfg.transport = format!("socketcan:{VCAN}");
        cfg.emulator = Some(EmulatorSettings {
            transport: format!("socketcan:{VCAN}"),
            ..Default::default()
        });
        format!("SocketCAN {VCAN}")
    } else if args.udp {
        "UDP on loopback (--udp), cannelloni format".to_owned()
    } else {
        format!("UDP on loopback, cannelloni format ({VCAN} not present)")
    };
    cfg.device.profile = args.profile;
    cfg.device
        .validate()
        .map_err(|e| anyhow::anyhow!("--profile {}: {e}", args.profile))?;
    if args.profile.is_canopen() && args.delay != 1.0 {
        anyhow::bail!(
            "--profile {}: a CANopen valve applies each command at the next SYNC: use --delay 1",
            args.profile
        );
    }
    let device = cfg.device.scaling();
    check_bus_load(&cfg.transport, args.rate, args.force)?;
    let case = Case::Three;
    println!(
        "spoolbench demo: case 3, {} Hz, delay {} period(s), {} s per controller, profile {}, transport: {}",
        args.rate, args.delay, args.duration, args.profile, transport_note
    );
    println!("  three processes: spoolbench-plant-emulator, spoolbench-daemon, spoolbench-core (one per run)");

    // the offline study runs meanwhile, on another thread
    let (rate, delay, duration) = (args.rate, args.delay, args.duration);
    let sims = std::thread::spawn(move || {
        DEMO_CONTROLLERS
            .iter()
            .map(|&k| offline(case, k, rate, delay, duration, device))
            .collect::<Vec<_>>()
    });

    let mut bench = if cfg
        .emulator
        .as_ref()
        .is_some_and(|e| e.transport.starts_with("udp"))
    {
        start_private(&mut cfg, "demo", args.rate, args.delay, None)
    } else {
        BenchProcesses::start(&cfg, "demo", args.rate, args.delay)
    }
    .context("cannot start the bench")?;
    let mut results: Vec<anyhow::Result<RunResult>> = Vec::new();
    for kind in DEMO_CONTROLLERS {
        let sc = Scenario {
            case: case.number(),
            controller: kind.name().to_owned(),
            rate_hz: args.rate,
            delay_periods: args.delay,
            duration_s: Some(args.duration),
            name: Some(format!("demo-case3-{}-{}hz", kind.name(), args.rate)),
            stimulus: None,
        };
        println!("  running {} ...", kind.name());
        results.push(bench.run(&sc, Duration::from_secs(60)));
    }
    let daemon_log = bench.daemon_log.clone();
    let emu = bench.stop();
    let sims = sims
        .join()
        .map_err(|_| anyhow::anyhow!("the offline simulation thread panicked"))?;

    println!();
    println!(
        "{:<8} | {:>8} {:>8} {:>6} | {:>8} {:>8} {:>6} | {:>9} | {:>5} {:>6} {:>5} | {:<12} | log",
        "ctrl",
        "sim max%",
        "sim rms%",
        "stable",
        "hil max%",
        "hil rms%",
        "stable",
        "identical",
        "late",
        "missed",
        "ovr",
        "verdict"
    );
    let mut failures = 0;
    for ((kind, sim), res) in DEMO_CONTROLLERS.iter().zip(&sims).zip(&results) {
        let (smax, srms, sst) = match sim {
            Ok(s) => (pct(s.max_err_pct), pct(s.rms_err_pct), s.stable.to_string()),
            Err(_) => (pct(f64::NAN), pct(f64::NAN), "?".into()),
        };
        match res {
            Ok(r) => {
                let same = sim.as_ref().is_ok_and(|s| {
                    s.max_err_pct.to_bits() == r.summary.max_err_pct.to_bits()
                        && s.rms_err_pct.to_bits() == r.summary.rms_err_pct.to_bits()
                });
                println!(
                    "{:<8} | {} {} {:>6} | {} {} {:>6} | {:>9} | {:>5} {:>6} {:>5} | {:<12} | {}",
                    kind.name(),
                    smax,
                    srms,
                    sst,
                    pct(r.summary.max_err_pct),
                    pct(r.summary.rms_err_pct),
                    r.summary.stable,
                    if same { "bit-exact" } else { "no" },
                    r.late_feedback,
                    r.missed_feedback,
                    r.overruns,
                    r.verdict,
                    r.mcap.display()
                );
            }
            Err(e) => {
                failures += 1;
                println!(
                    "{:<8} | {} {} {:>6} | bench run failed: {e:#}",
                    kind.name(),
                    smax,
                    srms,
                    sst
                );
            }
        }
    }
    println!();
    println!("identical = the bench's tracking error equals the offline simulation's bit for bit (it does when no frame was late or missed);");
    println!("late = ValveFeedback after the next Sync, missed = cycles the core ran without feedback (then it holds the last command),");
    println!("ovr = overruns: control cycles that missed their deadline (the grid points skipped are counted, never caught up).");
    println!("verdict (the daemon's): pass = stable and every cycle had its feedback and was logged; inconclusive = stable, but");
    println!("some cycles ran without feedback or were not logged (a loaded host), so the numbers are not the loop's alone;");
    println!("fail = unstable; error = the core was lost or the run could not complete.");
    println!(
        "run logs (MCAP, open in Foxglove/Lichtblick/PlotJuggler, or `spoolbench report FILE`): {}",
        std::path::absolute(&log_dir)?.display()
    );
    println!("daemon log: {}", daemon_log.display());
    if let Some(e) = emu {
        println!(
            "emulator: {} syncs, {} commands on time, {} late, {} watchdog faults",
            e["syncs"], e["commands_on_time"], e["commands_late"], e["watchdog_faults"]
        );
    }
    Ok(if failures == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
