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
    /// Control rate, Hz. 1 kHz with one period of delay: our profile's frame set then loads a
    /// real 1 Mbit/s bus below the 50 % the bench accepts (`spoolbench can budget`: up to about
    /// 1039 Hz; 2 kHz would be 96 %). The paper's C1 and C2 are unstable there offline too
    /// (`spoolbench sim --case 3 --rate 1000 --delay 1`); the line under the table says so.
    #[arg(long, default_value_t = 1000.0)]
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
    /// Device profile: spoolbench (our frames), cia408 or cia401 (the daemon as CANopen master
    /// of the emulator's CiA 408 valve or CiA 401 module; delta = T, so `--delay 1`), compared with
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

/// One controller's outcome as the line under the table reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub kind: ControllerKind,
    /// The offline simulation's stability (None: it could not run).
    pub sim_stable: Option<bool>,
    /// The bench run's stability and max error, % (None: the run failed).
    pub bench: Option<(bool, f64)>,
}

/// The one line under the demo's table: which controllers are the paper's and which ours, which
/// failed on the bench and why (the design, when the offline simulation of the same run fails
/// too; the bench's timing, when only the bench run failed), and which tracked best.
pub fn reading(rate_hz: f64, delay_periods: f64, rows: &[Row]) -> String {
    let names = |pick: &dyn Fn(&Row) -> bool| -> Vec<&str> {
        rows.iter()
            .filter(|r| pick(r))
            .map(|r| r.kind.name())
            .collect()
    };
    let paper = |r: &Row| ControllerKind::PAPER.contains(&r.kind);
    let failed = |r: &Row| !matches!(r.bench, Some((true, _)));
    let by_design = names(&|r| failed(r) && r.sim_stable == Some(false));
    let by_bench = names(&|r| failed(r) && r.sim_stable != Some(false));
    let mut line = format!(
        "reading: {} are the paper's controllers, {} ours;",
        names(&paper).join(", "),
        names(&|r| !paper(r)).join(", ")
    );
    if by_design.is_empty() && by_bench.is_empty() {
        line += &format!(" all stable at {rate_hz} Hz with a delay of {delay_periods} period(s);");
    }
    if !by_design.is_empty() {
        line += &format!(
            " {} {} at {rate_hz} Hz with a delay of {delay_periods} period(s) offline too: \
             the design, not the bench (the paper's law assumes the command acts at once; \
             C1-pred and C1-qs predict over the delay);",
            by_design.join(", "),
            if by_design.len() == 1 {
                "fails"
            } else {
                "fail"
            }
        );
    }
    if !by_bench.is_empty() {
        line += &format!(
            " {} failed on the bench only (stable offline): the run was disturbed, see late/missed/ovr;",
            by_bench.join(", ")
        );
    }
    let best = rows
        .iter()
        .filter_map(|r| match r.bench {
            Some((true, max)) if max.is_finite() => Some((r.kind.name(), max)),
            _ => None,
        })
        .min_by(|a, b| a.1.total_cmp(&b.1));
    match best {
        Some((name, max)) => line + &format!(" the smallest max error is {name}'s, {max:.3} %."),
        None => line + " no controller ran stable on the bench.",
    }
}

/// The `identical` cell of a bench run: "yes", or "no @k" with the cause for the note below
/// the table (`timing_from`: the offline closed loop with the run's recorded timing).
fn identical(r: &RunResult) -> (String, Option<String>) {
    let verdict = mcap_log::read_run(&r.mcap)
        .map_err(anyhow::Error::from)
        .and_then(|f| crate::timing_from::timing_from(&f));
    match verdict {
        Ok(out) => match out.first_difference {
            None => ("yes".to_owned(), None),
            Some(d) => (format!("no @{}", d.cycle), Some(d.to_string())),
        },
        Err(e) => ("?".to_owned(), Some(daemon::error_chain(&e))),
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
    check_bus_load(
        &cfg.transport,
        &cfg.device,
        cfg.axis_count(),
        args.rate,
        args.force,
    )?;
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
            axes: vec![],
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
    let mut causes = Vec::new();
    for ((kind, sim), res) in DEMO_CONTROLLERS.iter().zip(&sims).zip(&results) {
        let (smax, srms, sst) = match sim {
            Ok(s) => (pct(s.max_err_pct), pct(s.rms_err_pct), s.stable.to_string()),
            Err(_) => (pct(f64::NAN), pct(f64::NAN), "?".into()),
        };
        match res {
            Ok(r) => {
                let (identical, why) = identical(r);
                if let Some(why) = why {
                    causes.push(format!("{}: {why}", kind.name()));
                }
                println!(
                    "{:<8} | {} {} {:>6} | {} {} {:>6} | {:>9} | {:>5} {:>6} {:>5} | {:<12} | {}",
                    kind.name(),
                    smax,
                    srms,
                    sst,
                    pct(r.summary.max_err_pct),
                    pct(r.summary.rms_err_pct),
                    r.summary.stable,
                    identical,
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
    let rows: Vec<Row> = DEMO_CONTROLLERS
        .iter()
        .zip(&sims)
        .zip(&results)
        .map(|((&kind, sim), res)| Row {
            kind,
            sim_stable: sim.as_ref().ok().map(|s| s.stable),
            bench: res
                .as_ref()
                .ok()
                .map(|r| (r.summary.stable, r.summary.max_err_pct)),
        })
        .collect();
    println!("{}", reading(args.rate, args.delay, &rows));
    println!();
    for c in &causes {
        println!("  not identical: {c}");
    }
    println!("identical = every cycle of the bench's /control equals the offline closed loop run with the bench's recorded timing");
    println!("(`spoolbench sim --timing-from LOG`: its skipped cycles, missed or late feedback, commands late at the valve) bit for bit;");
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

#[cfg(test)]
mod tests {
    use super::*;

    fn row(kind: ControllerKind, sim_stable: bool, bench: Option<(bool, f64)>) -> Row {
        Row {
            kind,
            sim_stable: Some(sim_stable),
            bench,
        }
    }

    #[test]
    fn the_reading_names_the_failures_and_their_cause_from_the_results() {
        use ControllerKind::*;
        let rows = [
            row(C1, false, Some((false, 109.0))),
            row(C2, true, Some((false, 400.0))),
            row(C3, true, Some((true, 13.1))),
            row(C1Pred, true, None),
            row(C1Qs, true, Some((true, 0.1))),
        ];
        let line = reading(1000.0, 1.0, &rows);
        assert!(line.contains("C1, C2, C3 are the paper's"), "{line}");
        assert!(line.contains("C1-pred, C1-qs ours"), "{line}");
        assert!(line.contains(" C1 fails at 1000 Hz"), "{line}");
        assert!(
            line.contains("C2, C1-pred failed on the bench only"),
            "{line}"
        );
        assert!(line.contains("C1-qs's, 0.100 %"), "{line}");
        let all_ok: Vec<Row> = rows
            .iter()
            .map(|r| row(r.kind, true, Some((true, 1.0))))
            .collect();
        let line = reading(1000.0, 1.0, &all_ok);
        assert!(line.contains("all stable"), "{line}");
        assert!(!line.contains("fail"), "{line}");
    }
}
