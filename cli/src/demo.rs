//! `spoolbench demo`: the README's one command. Starts the plant emulator, the daemon and (per
//! run) the core as separate processes on the best transport present (vcan0 if it exists, else
//! UDP on loopback), runs C1, C2, C3 and the variants C1-pred and C1-qs on both spools of the
//! paper's valve (the HP spool on case 3, the LP spool on case 2: `demo_axes`; `--axes 1`: case 3
//! on one), and prints the bench's numbers beside the offline simulation's for the same case,
//! rate and delay, per axis, with the MCAP paths.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use analysis::RunSummary;
use anyhow::Context;
use controllers::ControllerKind;
use reference::Case;
use sim::{self, SimConfig, SimOutcome};

use can_protocol::profile::{DeviceProfile, Profile};
use daemon::config::EmulatorSettings;
use daemon::orchestrate::{
    check_bus_load, create_unique_dir, loopback_bench, run_budget, start_private, BenchProcesses,
};
use daemon::{RunResult, Scenario};

use crate::demo_axes::{self, DEMO_AXES};
use crate::demo_table::table_one;

/// The controllers the demo runs, in order: the paper's three, then our variants.
pub const DEMO_CONTROLLERS: [ControllerKind; 5] = ControllerKind::ALL;

/// ValvePressures every this many cycles when the demo runs both spools: their frames at 1 kHz
/// with the pressures every cycle need 52 % of a real 1 Mbit/s bus, every 2nd 45 %
/// (`spoolbench can budget --rate 1000 --axes 2 --pressures-every 2`), under the bench's 50 %.
pub const DEMO_PRESSURES_EVERY_BOTH: u32 = 2;

/// Arguments of `spoolbench demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Control rate, Hz. 1 kHz with one period of delay: our profile's frame set then loads a
    /// real 1 Mbit/s bus below the 50 % the bench accepts (`spoolbench can budget`: one axis up
    /// to about 1039 Hz, 2 kHz would be 96 %; both spools with ValvePressures every 2nd cycle
    /// 45 % at 1 kHz). The paper's C1 and C2 are unstable there offline too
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
    /// Spools of the paper's valve to run: 2 (the default, on every profile: our frames, a CiA
    /// 401 module's two channel pairs, two CiA 408 valves): the HP spool on the paper's case 3
    /// and the LP spool on case 2, both in one cycle; 1: the HP spool alone.
    #[arg(long)]
    pub axes: Option<usize>,
    /// ValvePressures every N cycles (our profile's `[device] pressures_every`) [default: 2
    /// with both spools, which keeps 1 kHz under 50 % of a real bus; 1 with one].
    #[arg(long)]
    pub pressures_every: Option<u32>,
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

/// One controller's outcome (on one axis) as the line under the table reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub kind: ControllerKind,
    /// The axis (None: a one-axis demo).
    pub axis: Option<&'static str>,
    /// The offline simulation's stability (None: it could not run).
    pub sim_stable: Option<bool>,
    /// The bench run's stability and max error, % (None: the run failed).
    pub bench: Option<(bool, f64)>,
}

/// The one line under the demo's table: which controllers are the paper's and which ours, which
/// failed on the bench and why (the design, when the offline simulation of the same run fails
/// too; the bench's timing, when only the bench run failed), and which tracked best.
pub fn reading(rate_hz: f64, delay_periods: f64, rows: &[Row]) -> String {
    // each controller once, with the axes it applies to where the demo has axes: "C1 (hp, lp)"
    let names = |pick: &dyn Fn(&Row) -> bool| -> Vec<String> {
        let mut out: Vec<(ControllerKind, Vec<&str>)> = vec![];
        for r in rows.iter().filter(|r| pick(r)) {
            match out.iter_mut().find(|(k, _)| *k == r.kind) {
                Some((_, axes)) => axes.extend(r.axis),
                None => out.push((r.kind, r.axis.into_iter().collect())),
            }
        }
        out.into_iter()
            .map(|(k, axes)| match axes.as_slice() {
                [] => k.name().to_owned(),
                _ => format!("{} ({})", k.name(), axes.join(", ")),
            })
            .collect()
    };
    let kinds = |pick: &dyn Fn(&Row) -> bool| -> Vec<&str> {
        let mut out: Vec<&str> = vec![];
        for r in rows.iter().filter(|r| pick(r)) {
            if !out.contains(&r.kind.name()) {
                out.push(r.kind.name());
            }
        }
        out
    };
    let paper = |r: &Row| ControllerKind::PAPER.contains(&r.kind);
    let failed = |r: &Row| !matches!(r.bench, Some((true, _)));
    let by_design = names(&|r| failed(r) && r.sim_stable == Some(false));
    let by_bench = names(&|r| failed(r) && r.sim_stable != Some(false));
    let mut line = format!(
        "reading: {} are the paper's controllers, {} ours;",
        kinds(&paper).join(", "),
        kinds(&|r| !paper(r)).join(", ")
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
    let best = |axis: Option<&str>| {
        rows.iter()
            .filter(|r| r.axis == axis)
            .filter_map(|r| match r.bench {
                Some((true, max)) if max.is_finite() => Some((r.kind.name(), max)),
                _ => None,
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    };
    let mut axes: Vec<Option<&str>> = vec![];
    for r in rows {
        if !axes.contains(&r.axis) {
            axes.push(r.axis);
        }
    }
    let parts: Vec<String> = axes
        .iter()
        .map(|&axis| {
            let on = axis.map_or(String::new(), |a| format!(" on {a}"));
            match best(axis) {
                Some((name, max)) => format!("the smallest max error{on} is {name}'s, {max:.3} %"),
                None => format!("no controller ran stable{on} on the bench"),
            }
        })
        .collect();
    line + " " + &parts.join("; ") + "."
}

/// The axes a demo runs: `--axes`, else both spools of the paper's valve (our frames carry
/// both, a CiA 401 module a channel pair each, CiA 408 a valve each).
fn axis_count(args: &Args) -> anyhow::Result<usize> {
    let axes = args.axes.unwrap_or(DEMO_AXES.len());
    if !(1..=DEMO_AXES.len()).contains(&axes) {
        anyhow::bail!(
            "--axes {axes}: the paper's valve has {} spools: 1 (the HP spool alone) or {}",
            DEMO_AXES.len(),
            DEMO_AXES.len()
        );
    }
    Ok(axes)
}

/// The offline simulation of `case` with `kind` at the demo's rate, delay and duration, with
/// `device`'s quantisation.
fn sim_config(args: &Args, case: Case, kind: ControllerKind, device: DeviceProfile) -> SimConfig {
    SimConfig {
        case,
        controller: kind,
        rate_hz: args.rate,
        delay_periods: args.delay,
        duration_s: Some(args.duration),
        device,
        ..SimConfig::default()
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let axes = axis_count(&args)?;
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
    cfg.device.pressures_every =
        args.pressures_every
            .unwrap_or(if axes > 1 && !args.profile.is_canopen() {
                DEMO_PRESSURES_EVERY_BOTH
            } else {
                1
            });
    if axes > 1 {
        cfg.axes = demo_axes::bench_axes();
    }
    cfg.device.validate().map_err(|e| {
        if e.field == "device.pressures_every" {
            anyhow::anyhow!("--pressures-every: {}", e.problem)
        } else {
            anyhow::anyhow!("--profile {}: {e}", args.profile)
        }
    })?;
    if args.profile.is_canopen() && args.delay != 1.0 {
        anyhow::bail!(
            "--profile {}: a CANopen valve applies each command at the next SYNC: use --delay 1",
            args.profile
        );
    }
    let device = cfg.device.scaling();
    check_bus_load(&cfg.transport, &cfg.device, axes, args.rate, args.force)?;
    let load = run_budget(&cfg.device, axes, args.rate)?.load;
    let case = Case::Three;
    if axes == 1 {
        println!(
            "spoolbench demo: case 3, {} Hz, delay {} period(s), {} s per controller, profile {}, transport: {}",
            args.rate, args.delay, args.duration, args.profile, transport_note
        );
    } else {
        println!(
            "spoolbench demo: both spools of the paper's valve, {} Hz, delay {} period(s), {} s per controller, profile {}, transport: {}",
            args.rate, args.delay, args.duration, args.profile, transport_note
        );
        for a in &DEMO_AXES {
            println!("  axis {}: {}", a.name, a.what);
        }
        println!(
            "  each run: one controller on both spools, stepped in the same cycle under one Sync"
        );
    }
    let pressures = match cfg.device.pressures_every {
        _ if args.profile.is_canopen() => String::new(),
        1 => ", ValvePressures every cycle".to_owned(),
        n => format!(", ValvePressures every {n} cycles"),
    };
    println!(
        "  bus: {:.1} % of a real 1 Mbit/s bus at {} Hz ({}{pressures}; the bench's limit {:.0} %)",
        load * 100.0,
        args.rate,
        if axes == 1 { "one axis" } else { "both spools" },
        can_protocol::budget::MAX_PLANNED_LOAD * 100.0
    );
    println!("  three processes: spoolbench-plant-emulator, spoolbench-daemon, spoolbench-core (one per run)");

    // the offline study runs meanwhile, on another thread: per controller, per axis
    let cases: Vec<Case> = if axes == 1 {
        vec![case]
    } else {
        DEMO_AXES.iter().map(|a| a.case).collect()
    };
    let sim_cfgs: Vec<Vec<SimConfig>> = DEMO_CONTROLLERS
        .iter()
        .map(|&k| {
            cases
                .iter()
                .map(|&c| sim_config(&args, c, k, device))
                .collect()
        })
        .collect();
    let sims = std::thread::spawn(move || {
        sim_cfgs
            .iter()
            .map(|per_axis| {
                per_axis
                    .iter()
                    .map(|c| {
                        // every cycle traced for the 2-axis bit-for-bit check
                        if axes > 1 {
                            demo_axes::offline_axis(c)
                        } else {
                            sim::run(c, 0)
                                .map_err(|e| anyhow::anyhow!("offline {}: {e}", c.controller))
                        }
                    })
                    .collect::<Vec<_>>()
            })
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
        let (name, scenario_axes) = if axes == 1 {
            (
                format!("demo-case3-{}-{}hz", kind.name(), args.rate),
                vec![],
            )
        } else {
            (
                format!("demo-2spools-{}-{}hz", kind.name(), args.rate),
                demo_axes::scenario_axes(kind),
            )
        };
        let sc = Scenario {
            case: case.number(),
            controller: kind.name().to_owned(),
            rate_hz: args.rate,
            delay_periods: args.delay,
            duration_s: Some(args.duration),
            name: Some(name),
            stimulus: None,
            axes: scenario_axes,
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
    let summary = |i: usize, o: &SimOutcome| {
        RunSummary::new(
            cases[i].number(),
            o.controller,
            args.rate,
            args.delay,
            &o.metrics,
        )
    };
    let sims: Vec<Vec<anyhow::Result<(RunSummary, SimOutcome)>>> = sims
        .into_iter()
        .map(|per_axis| {
            per_axis
                .into_iter()
                .enumerate()
                .map(|(i, o)| o.map(|o| (summary(i, &o), o)))
                .collect()
        })
        .collect();
    let table = if axes == 1 {
        let one: Vec<Option<RunSummary>> = sims
            .iter()
            .map(|s| s[0].as_ref().ok().map(|(r, _)| r.clone()))
            .collect();
        table_one(&one, &results)
    } else {
        demo_axes::table(&sims, &results)
    };
    println!("{}", reading(args.rate, args.delay, &table.rows));
    println!();
    for c in &table.causes {
        println!("  not identical: {c}");
    }
    if axes == 1 {
        println!("identical = every cycle of the bench's /control equals the offline closed loop run with the bench's recorded timing");
        println!("(`spoolbench sim --timing-from LOG`: its skipped cycles, missed or late feedback, commands late at the valve) bit for bit;");
    } else {
        demo_axes::print_notes();
    }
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
    match (emu, args.profile.is_canopen()) {
        (Some(e), false) => println!(
            "emulator: {} syncs, {} commands on time, {} late, {} watchdog faults",
            e["syncs"], e["commands_on_time"], e["commands_late"], e["watchdog_faults"]
        ),
        (Some(e), true) => {
            for n in e["nodes"].as_array().into_iter().flatten() {
                println!(
                    "emulator: node {}: {} SYNCs, {} cycles without an RPDO, {} RPDO timeouts, \
                     {} heartbeat losses, now {}",
                    n["node_id"],
                    n["syncs"],
                    n["cycles_without_rpdo"],
                    n["rpdo_timeouts"],
                    n["heartbeat_losses"],
                    n["final_nmt_state"]
                );
            }
        }
        (None, _) => {}
    }
    Ok(if table.failures == 0 {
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
            axis: None,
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

    #[test]
    fn with_both_spools_the_reading_names_the_axes_and_each_axis_best() {
        use ControllerKind::*;
        let on = |axis, r: Row| Row {
            axis: Some(axis),
            ..r
        };
        let rows = [
            on("hp", row(C1, false, Some((false, 109.0)))),
            on("lp", row(C1, false, Some((false, 90.0)))),
            on("hp", row(C3, true, Some((true, 13.1)))),
            on("lp", row(C3, true, Some((true, 0.2)))),
            on("hp", row(C1Qs, true, Some((true, 0.1)))),
            on("lp", row(C1Qs, true, None)),
        ];
        let line = reading(1000.0, 1.0, &rows);
        assert!(line.contains("C1, C3 are the paper's"), "{line}");
        assert!(line.contains("C1-qs ours"), "{line}");
        assert!(line.contains(" C1 (hp, lp) fails at 1000 Hz"), "{line}");
        assert!(
            line.contains("C1-qs (lp) failed on the bench only"),
            "{line}"
        );
        assert!(
            line.contains(
                "on hp is C1-qs's, 0.100 %; the smallest max error on lp is C3's, 0.200 %."
            ),
            "{line}"
        );
    }
}
