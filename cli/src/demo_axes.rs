//! `spoolbench demo` with both spools of the paper's valve: the axes it runs (the HP spool on the
//! paper's case 3, the LP spool on case 2, a reference of its own), and each axis's `identical`
//! cell: its `/control` bit for bit against the offline simulation of that axis alone.

use analysis::RunSummary;
use can_protocol::codec::{decode_unchecked, Message};
use can_protocol::{CanFrame, CanId};
use controllers::ControllerKind;
use daemon::axes_settings::BenchAxis;
use daemon::scenario::ScenarioAxis;
use daemon::RunResult;
use mcap_log::{Direction, RunFile};
use reference::Case;
use sim::{SimConfig, SimOutcome, Simulation};

use crate::demo::{Row, DEMO_CONTROLLERS};
use crate::demo_table::{pct, Table};

/// One spool of the demo's valve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoAxis {
    /// The axis's name, as the bench TOML and the API name it.
    pub name: &'static str,
    pub case: Case,
    /// What the output says about it.
    pub what: &'static str,
}

/// The paper's valve, both spools, in the frames' slot order: the HP (inlet) core on the
/// paper's case 3, the case of Table 4 the one-axis demo runs; the LP (return) core on case 2,
/// the paper's triangle, so that the two spools move differently in the same cycles (the paper
/// gives the LP core no reference of its own: it controls one spool).
pub const DEMO_AXES: [DemoAxis; 2] = [
    DemoAxis {
        name: "hp",
        case: Case::Three,
        what: "the HP (inlet) spool on the paper's case 3 (0.006 sin(1.57 t) m)",
    },
    DemoAxis {
        name: "lp",
        case: Case::Two,
        what: "the LP (return) spool on a reference of its own, case 2 (the paper's triangle, \
               0-6 mm every 5 s)",
    },
];

/// The bench's `[[axes]]` for the demo's valve.
pub fn bench_axes() -> Vec<BenchAxis> {
    DEMO_AXES
        .iter()
        .enumerate()
        .map(|(slot, a)| BenchAxis {
            name: a.name.into(),
            slot,
        })
        .collect()
}

/// The run's axes: `kind` on every spool, each on its own case.
pub fn scenario_axes(kind: ControllerKind) -> Vec<ScenarioAxis> {
    DEMO_AXES
        .iter()
        .map(|a| ScenarioAxis {
            name: Some(a.name.into()),
            controller: Some(kind.name().into()),
            case: Some(a.case.number()),
            ..ScenarioAxis::default()
        })
        .collect()
}

/// The offline simulation of one axis alone, every cycle traced (for the bit-for-bit check).
pub fn offline_axis(cfg: &SimConfig) -> anyhow::Result<SimOutcome> {
    let controller = cfg
        .build_controller()
        .map_err(|e| anyhow::anyhow!("offline {}: {e}", cfg.controller))?;
    Ok(Simulation::new(cfg, controller, 1)
        .map_err(|e| anyhow::anyhow!("offline {}: {e}", cfg.controller))?
        .run())
}

/// The first cycle of the run whose commands were not computed from Feedback(k) on every axis
/// or did not reach the valve in time: a gap in `/control`, a stale, disabled or unmeasured
/// record on either axis (a miss, a hold, the safe state), or a PilotCommand2(k) sent after
/// Sync(k+1). From there on the bench's loop is not the offline loop's ideal timing.
pub fn first_disturbed_cycle(run: &RunFile, axes: usize) -> Option<u64> {
    let mut first: Option<u64> = None;
    let mut note = |k: u64| first = Some(first.map_or(k, |f: u64| f.min(k)));
    for axis in 0..axes as u8 {
        let mut expected = 0u64;
        for c in run.axis_cycles(axis) {
            if c.cycle != expected {
                note(expected);
            }
            if c.stale || !c.enabled || c.position_m.is_nan() {
                note(c.cycle);
            }
            expected = c.cycle + 1;
        }
    }
    let mut sync: Option<u64> = None;
    for f in run.frames.iter().filter(|f| f.direction == Direction::Tx) {
        let Some(frame) = u16::try_from(f.id)
            .ok()
            .and_then(|id| CanId::standard(id).ok())
            .and_then(|id| CanFrame::new_data(id, f.data()).ok())
        else {
            continue;
        };
        match decode_unchecked(&frame).ok().map(|(m, _)| m) {
            Some(Message::Sync(s)) => sync = Some(u64::from(s.cycle)),
            Some(Message::PilotCommand2(p)) if p.enable => {
                if let Some(s) = sync {
                    if can_protocol::unwrap_cycle64_mod8(s, p.cycle_mod8) < s {
                        note(can_protocol::unwrap_cycle64_mod8(s, p.cycle_mod8));
                    }
                }
            }
            _ => {}
        }
    }
    first
}

/// One axis's `identical` cell and, when it is not a plain "yes", why (for the note under
/// the table): "yes" (every cycle of the run equals the offline simulation of the axis alone),
/// "to @d" (equal up to cycle d, the first the bench's timing disturbed: from there the bench
/// follows its own timing, which the offline run with ideal timing does not have), or
/// "no @k" (cycle k differs although the timing was undisturbed).
pub fn identical_axis(
    run: &RunFile,
    axis: u8,
    disturbed: Option<u64>,
    offline: &SimOutcome,
) -> (String, Option<String>) {
    let until = disturbed.unwrap_or(u64::MAX);
    let mut compared = 0u64;
    let mut offline_ended = None;
    for c in run.axis_cycles(axis).filter(|c| c.cycle <= until) {
        let Some(s) = offline.trace.get(c.cycle as usize) else {
            offline_ended = Some(c.cycle);
            break;
        };
        let position_differs =
            !c.position_m.is_nan() && c.position_m.to_bits() != s.position_m.to_bits();
        let quantised = |v: f64| can_protocol::scale::quantise_pilot(v.clamp(-10.0, 10.0));
        let pilot_differs = c.cycle < until
            && quantised(c.pilot_command_v).to_bits() != quantised(s.pilot_v).to_bits();
        if position_differs || pilot_differs {
            return (
                format!("no @{}", c.cycle),
                Some(format!(
                    "cycle {}: bench y = {} m, u = {} V; offline y = {} m, u = {} V",
                    c.cycle, c.position_m, c.pilot_command_v, s.position_m, s.pilot_v
                )),
            );
        }
        compared += 1;
    }
    if let Some(k) = offline_ended {
        let why = offline
            .diverged
            .as_ref()
            .map_or("ended".to_owned(), |d| format!("diverged: {d}"));
        return (
            format!("to @{k}"),
            Some(format!(
                "equal for {compared} cycles, up to cycle {k}, where the offline simulation                  stopped ({why})"
            )),
        );
    }
    match disturbed {
        None if compared > 0 => ("yes".to_owned(), None),
        None => (
            "?".to_owned(),
            Some("no /control record to compare".to_owned()),
        ),
        Some(d) => (
            format!("to @{d}"),
            Some(format!(
                "equal for {compared} cycles, up to cycle {d}, the first the bench's timing \
                 disturbed (see below)"
            )),
        ),
    }
}

/// The table of a demo with both spools: one row per controller and axis, the offline
/// simulation of the axis alone beside the bench's `/control` of it; late, missed, ovr and
/// the verdict are the run's (both spools share its cycles).
pub fn table(
    sims: &[Vec<anyhow::Result<(RunSummary, SimOutcome)>>],
    results: &[anyhow::Result<RunResult>],
) -> Table {
    println!(
        "{:<8} | {:<4} | {:>8} {:>8} {:>6} | {:>8} {:>8} {:>6} | {:>9} | {:>5} {:>6} {:>5} | {:<12} | log",
        "ctrl",
        "axis",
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
    let mut out = AxesTable {
        rows: vec![],
        causes: vec![],
        failures: 0,
    };
    for ((&kind, per_axis), res) in DEMO_CONTROLLERS.iter().zip(sims).zip(results) {
        let file = res.as_ref().map_err(|e| format!("{e:#}")).and_then(|r| {
            mcap_log::read_run(&r.mcap).map_err(|e| format!("{}: {e}", r.mcap.display()))
        });
        let disturbed = file
            .as_ref()
            .ok()
            .and_then(|f| first_disturbed_cycle(f, DEMO_AXES.len()));
        if res.is_err() {
            out.failures += 1;
        }
        for (i, (axis, sim)) in DEMO_AXES.iter().zip(per_axis).enumerate() {
            let (smax, srms, sst) = match sim {
                Ok((s, _)) => (pct(s.max_err_pct), pct(s.rms_err_pct), s.stable.to_string()),
                Err(_) => (pct(f64::NAN), pct(f64::NAN), "?".into()),
            };
            let lead = format!(
                "{:<8} | {:<4} | {} {} {:>6} |",
                kind.name(),
                axis.name,
                smax,
                srms,
                sst
            );
            let (Ok(r), Ok(f)) = (res, &file) else {
                {
                    let e = file.as_ref().err().map_or("", String::as_str);
                    println!("{lead} bench run failed: {e}");
                    out.rows.push(Row {
                        kind,
                        axis: Some(axis.name),
                        sim_stable: sim.as_ref().ok().map(|(s, _)| s.stable),
                        bench: None,
                    });
                    continue;
                }
            };
            let m = f.axis_metrics(i as u8);
            let (identical, why) = match sim {
                Ok((_, o)) => identical_axis(f, i as u8, disturbed, o),
                Err(e) => ("?".to_owned(), Some(format!("{e:#}"))),
            };
            if let Some(why) = why {
                // the run's disturbed cycle is the same for both axes: one note for the run
                let text = format!("{identical}: {why}");
                match out.causes.last_mut() {
                    Some((k, axes, t)) if *k == kind && *t == text => axes.push(axis.name),
                    _ => out.causes.push((kind, vec![axis.name], text)),
                }
            }
            let none = m.samples == 0;
            let or_nan = |x: f64| if none { f64::NAN } else { x };
            println!(
                "{lead} {} {} {:>6} | {:>9} | {:>5} {:>6} {:>5} | {:<12} | {}",
                pct(or_nan(m.max_err_pct)),
                pct(or_nan(m.rms_err_pct)),
                m.stable,
                identical,
                r.late_feedback,
                r.missed_feedback,
                r.overruns,
                r.verdict,
                r.mcap.display()
            );
            out.rows.push(Row {
                kind,
                axis: Some(axis.name),
                sim_stable: sim.as_ref().ok().map(|(s, _)| s.stable),
                bench: Some((m.stable, or_nan(m.max_err_pct))),
            });
        }
    }
    Table {
        rows: out.rows,
        causes: out
            .causes
            .into_iter()
            .map(|(k, axes, text)| format!("{} ({}): {text}", k.name(), axes.join(", ")))
            .collect(),
        failures: out.failures,
    }
}

/// [`Table`] while it is filled: the causes by controller, with the axes they apply to.
struct AxesTable {
    rows: Vec<Row>,
    causes: Vec<(ControllerKind, Vec<&'static str>, String)>,
    failures: usize,
}

/// What `identical` means in a demo with both spools (printed under its table).
pub fn print_notes() {
    println!("identical (per axis) = every cycle of the axis's /control equals the offline simulation of that axis alone at the");
    println!("same rate and delay (`spoolbench sim --axis hp --axis lp:case=2 ...`) bit for bit; `to @d` = equal up to cycle d, the");
    println!("first the bench's timing disturbed (a miss, a hold, the safe state of the valve, a late command): `sim --timing-from`");
    println!("does not replay a 2-axis run yet, so the cycles after d are not compared; late, missed, ovr and verdict are the run's.");
}
